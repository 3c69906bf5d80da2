"""Command line: ``lvmg-design COMMAND SPEC [options]``.

The only place (with :mod:`lvmg_design.report`) that touches the terminal and
the disk. Exceptions map to exit codes here: a bad spec, file or option -> 2
with one line on stderr naming the field; an infeasible operating point,
an infeasible design or a failed check -> 1; never a traceback (set
``LVMG_DEBUG=1`` to see one for an internal error).
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from typing import Any

import click

from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError

MODEL_CHOICES = ["simplified", "network-static", "network-dynamic"]
EQUILIBRIUM_CHOICES = ["auto", "analytic", "exact"]


class Failed(Exception):
    """A command finished with a negative answer (exit 1) after printing it."""


# -- shared helpers --------------------------------------------------------------------------


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    return obj


def emit_json(doc: dict) -> None:
    """One JSON document on stdout, nothing else there."""
    click.echo(json.dumps(_jsonable(doc), indent=2, allow_nan=False))


def load(spec_path: str, overrides: dict[str, Any] | None = None):
    """Load the spec and apply CLI overrides (``--min-damping`` and the like)."""
    from .spec import load_spec

    spec = load_spec(spec_path)
    for path, value in (overrides or {}).items():
        if value is not None:
            try:
                spec = spec.replace(path, value)
            except SpecError as exc:
                raise SpecError(exc.problems, source="option") from None
    return spec


def spec_argument(f: Callable) -> Callable:
    return click.argument("spec", type=click.Path(dir_okay=False))(f)


def model_options(f: Callable) -> Callable:
    f = click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
                     help="Equilibrium of the simplified model (overrides analysis.equilibrium).")(f)
    f = click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
                     help="Model fidelity (overrides analysis.model).")(f)
    return f


def output_options(f: Callable) -> Callable:
    f = click.option("--json", "as_json", is_flag=True,
                     help="Print one JSON document on stdout and nothing else.")(f)
    return f


def _fmt(x: float, w: int = 10, d: int = 4) -> str:
    return f"{x:{w}.{d}g}"


def print_analysis(result) -> None:
    """Human-readable tables of the equilibrium and modes of every scenario."""
    click.echo(f"{result.name}: model {result.model}, equilibrium {result.equilibrium_method}")
    for w in result.warnings:
        click.echo(f"warning: {w}")
    for s in result.scenarios:
        op = s.op
        click.echo("")
        click.echo(f"scenario {s.name} ({op.method} equilibrium): "
                   f"w_e = {op.w_e:.4f} rad/s ({op.w_e / (2 * math.pi):.4f} Hz), "
                   f"V_L = {op.V_L:.3f} V, P_L = {op.P_L:.1f} W, Q_L = {op.Q_L:.1f} var")
        click.echo(f"  {'DG':<12}{'P (W)':>12}{'Q (var)':>12}{'E (V)':>10}{'E droop (V)':>13}"
                   f"{'delta (deg)':>13}")
        for i, name in enumerate(op.names):
            click.echo(f"  {name:<12}{op.P[i]:>12.2f}{op.Q[i]:>12.2f}{op.E[i]:>10.3f}"
                       f"{op.E_droop[i]:>13.3f}{math.degrees(op.delta[i]):>13.4f}")
        click.echo(f"  {'Re λ (1/s)':>12}{'Im λ (rad/s)':>14}{'ζ (-)':>9}{'f (Hz)':>9}"
                   f"  dominant states")
        for m in s.modal.eigenvalues:
            if m.im < 0:
                continue
            dom = "structural zero (angle reference)" if m.structural else ", ".join(m.dominant())
            zeta = "" if m.structural else f"{m.damping_ratio:.4f}"
            mult = f" (x{m.multiplicity})" if m.multiplicity != 1 else ""
            pm = "±" if m.im > 0 else " "
            click.echo(f"  {m.re:>12.4f}{pm}{abs(m.im):>13.4f}{zeta:>9}{m.frequency_hz:>9.3f}"
                       f"  {dom}{mult}")
        c = s.modal.critical
        verdict = "stable" if s.stable else "UNSTABLE"
        click.echo(f"  critical mode {c.re:.4f} ± {abs(c.im):.4f}j (ζ = {c.damping_ratio:.4f}): "
                   f"{verdict}")


# -- the commands ----------------------------------------------------------------------------


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lvmg-design")
def cli() -> None:
    """Parameter design of islanded droop-controlled low-voltage microgrids."""


@cli.command()
@spec_argument
@model_options
@output_options
def analyze(spec: str, model: str | None, equilibrium: str | None, as_json: bool) -> None:
    """Equilibrium, eigenvalues, modes and the critical mode of every scenario."""
    from .analysis import analyze as run

    result = run(load(spec), model=model, equilibrium=equilibrium)
    if as_json:
        emit_json(result.to_dict())
    else:
        print_analysis(result)


@cli.command()
@spec_argument
@click.option("--samples", type=click.IntRange(min=1), required=True, help="Number of Monte Carlo samples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the draw (fixed seed, same numbers).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:8786); default: batches on this machine.")
@click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
              help="Equilibrium of the simplified model (overrides analysis.equilibrium).")
@click.option("--report", "report_path", default=None, metavar="PATH", help="Write a report (.xlsx, .md, csv folder).")
@output_options
def study(spec: str, samples: int, seed: int, scheduler: str | None, equilibrium: str | None,
          report_path: str | None, as_json: bool) -> None:
    """Monte Carlo over the spec's tolerances: probability of meeting the constraints, worst case."""
    from .study import run_study

    sp = load(spec)
    bar = None
    if not as_json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=samples, unit="sample", desc="study", file=sys.stderr)
    try:
        result = run_study(sp, samples, seed=seed, scheduler=scheduler, equilibrium=equilibrium,
                           progress=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    if report_path:
        try:
            from .report import write_report
        except ImportError:
            raise SpecError([("--report", "the report writer is not available in this version")],
                            source="option") from None
        write_report(report_path, sp, result, "study", {"samples": samples, "seed": seed})
    if as_json:
        emit_json(result.to_dict())
        return
    d = result.to_dict(per_sample=False)
    lo, hi = d["probability_ci95"]
    click.echo(f"{d['name']}: {samples} samples (seed {seed}), tolerances "
               + ", ".join(f"{k} ±{100 * v:g} %" for k, v in d["tolerances"].items()))
    click.echo(f"  probability of meeting the constraints: {d['probability']:.4f} "
               f"(95 % interval {lo:.4f} .. {hi:.4f}); {d['passed']} passed, {d['failed']} failed, "
               f"{d['infeasible']} with an infeasible operating point")
    w = d["worst"]
    click.echo(f"  worst case: sample {w['sample']} (relative margin {w['relative_margin']:.4g})")
    for k, v in w["factors"].items():
        click.echo(f"    {k:<32} x {v:.4f}")
    for sc in w["scenarios"]:
        if not sc["feasible"]:
            click.echo(f"    scenario {sc['name']}: infeasible operating point")
            continue
        c = sc["critical"]
        margins = ", ".join(f"{k} {v:.4g}" for k, v in sc["margins"].items())
        click.echo(f"    scenario {sc['name']}: critical {c['re']:.4f} ± {c['im']:.4f}j, "
                   f"min ζ {sc['min_damping_ratio']:.4f}; margins {margins}")
    for note in d["notes"]:
        click.echo(f"  note: {note}")


# -- entry point -----------------------------------------------------------------------------


def _error(code: int, message: str) -> int:
    click.echo(f"lvmg-design: {' '.join(message.split())}", err=True)
    return code


def run(argv: list[str] | None = None) -> int:
    """Run the CLI and return the exit code (tests call this)."""
    try:
        cli.main(args=argv, prog_name="lvmg-design", standalone_mode=False)
        return 0
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        return _error(1, "aborted")
    except click.UsageError as exc:
        return _error(2, f"{exc.format_message()} (see lvmg-design {exc.ctx.info_name if exc.ctx else ''} --help)")
    except click.ClickException as exc:
        return _error(2, exc.format_message())
    except SpecError as exc:
        return _error(2, exc.one_line())
    except InfeasibleOperatingPoint as exc:
        return _error(1, f"infeasible operating point: {exc}")
    except SolverFailure as exc:
        return _error(1, f"solver failure: {exc}")
    except Failed:
        return 1
    except BrokenPipeError:
        return 0
    except Exception as exc:  # noqa: BLE001 - the CLI never shows a traceback
        if os.environ.get("LVMG_DEBUG"):
            raise
        return _error(1, f"internal error ({type(exc).__name__}: {exc}); "
                         "rerun with LVMG_DEBUG=1 for the traceback and report it")


def main() -> None:
    sys.exit(run(sys.argv[1:]))


