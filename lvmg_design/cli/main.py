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


def run(argv: list[str] | None = None) -> int:
    """Run the CLI and return the exit code (tests call this)."""
    try:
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


