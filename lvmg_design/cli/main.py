"""The ``lvmg-design`` group and the entry point: exceptions -> exit codes, never a traceback."""

from __future__ import annotations

import os
import sys

import click

from ..errors import IllConditioned, InfeasibleOperatingPoint, SolverFailure, SpecError
from .analyze import analyze
from .check import check
from .common import Failed
from .design import max_droop_command, min_z_command
from .pandapower import import_pandapower
from .screen import screen
from .simulate import simulate
from .study import study
from .sweep import sweep
from .tradeoff import tradeoff


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lvmg-design")
def cli() -> None:
    """Parameter design of islanded droop-controlled low-voltage microgrids."""


for _command in (analyze, check, sweep, simulate, import_pandapower, study, min_z_command, max_droop_command,
                 tradeoff, screen):
    cli.add_command(_command)


def _error(code: int, message: str) -> int:
    from .. import _signals

    if _signals.pending() is not None:      # a failure caused by an interrupt: the interrupt is the answer
        return _signals.exit_code()
    click.echo(f"lvmg-design: {' '.join(message.split())}", err=True)
    return code


#: environment variables by which the user sets the BLAS/OpenMP threads himself (then left alone)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def limit_blas_threads() -> None:
    """The BLAS threads of a command: ``LVMG_BLAS_THREADS`` (default 1) unless the user set his own.

    The matrices of this tool are small (tens to a few thousand states): one BLAS thread is as fast as
    many on a quiet machine and much faster on a shared one, where threaded LAPACK waits for cores it
    cannot get (measured on 2 shared cores: min-Z of a 5-DG bus with one PV unit 16.6 s with the default
    threads, 4.7 s with one; a 10×10 ``lu_solve`` took 10-16 ms threaded).
    """
    from ..yamlload import env_int

    if "LVMG_BLAS_THREADS" not in os.environ and any(os.environ.get(k) for k in BLAS_THREAD_VARIABLES):
        return
    n = env_int("LVMG_BLAS_THREADS", 1)
    import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS: loaded first, or the limit would not reach it)
    from threadpoolctl import threadpool_limits

    threadpool_limits(n)


def run(argv: list[str] | None = None) -> int:
    """Run the CLI and return the exit code (tests call this)."""
    try:
        limit_blas_threads()
        cli.main(args=argv, prog_name="lvmg-design", standalone_mode=False)
        from .. import _signals

        return _signals.exit_code() or 0       # an interrupt some solver swallowed still ends with 130/143
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:          # Ctrl-C in-process (the console script exits via _signals)
        return _error(130, "interrupted")
    except click.UsageError as exc:
        return _error(2, f"{exc.format_message()} (see lvmg-design {exc.ctx.info_name if exc.ctx else ''} --help)")
    except click.ClickException as exc:
        return _error(2, exc.format_message())
    except SpecError as exc:
        return _error(2, exc.one_line())
    except InfeasibleOperatingPoint as exc:
        return _error(1, f"infeasible operating point: {exc}")
    except IllConditioned as exc:          # an input the arithmetic cannot judge: refused, naming the field
        return _error(2, f"{exc.field}: {exc}")
    except SolverFailure as exc:
        return _error(1, f"solver failure: {exc}")
    except Failed:
        from .. import _signals

        return _signals.exit_code() or 1
    except BrokenPipeError:
        return 0
    except Exception as exc:  # noqa: BLE001 - the CLI never shows a traceback
        if os.environ.get("LVMG_DEBUG"):
            raise
        return _error(1, f"internal error ({type(exc).__name__}: {exc}); "
                         "rerun with LVMG_DEBUG=1 for the traceback and report it")


def main() -> None:
    from .._signals import install

    install()           # SIGINT/SIGTERM: one line, exit 130/143, staging folders cleaned (finally blocks)
    sys.exit(run(sys.argv[1:]))


