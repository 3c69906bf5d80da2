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


# -- design commands (min-Z, max-droop) --------------------------------------------------------


def design_options(f: Callable) -> Callable:
    f = click.option("--min-decay", type=float, default=None,
                     help="sigma_min in 1/s (overrides constraints.min_decay_rate).")(f)
    f = click.option("--min-damping", type=float, default=None,
                     help="zeta_min (overrides constraints.min_damping_ratio).")(f)
    return f


def print_design(result) -> None:
    """Human-readable summary of a design result."""
    click.echo(f"{result.command}: {result.status} (model {result.model}, "
               f"equilibrium {result.equilibrium_method})")
    c = result.constraints
    click.echo(f"  constraints: Re λ <= -{c['min_decay_rate']:g} 1/s, ζ >= {c['min_damping_ratio']:g}"
               + (f", |Δw| <= {c['max_frequency_deviation']:g} rad/s" if c["max_frequency_deviation"] else "")
               + (f", |ΔE| <= {c['max_voltage_deviation']:g} V" if c["max_voltage_deviation"] else ""))
    if result.reason:
        click.echo(f"  reason: {result.reason}")
        return
    click.echo(f"  {'DG':<10}{'Z (ohm)':>11}{'theta (deg)':>13}{'R (ohm)':>11}{'L (mH)':>10}"
               f"{'m (rad/s/W)':>14}{'n (V/var)':>12}")
    for d in result.dgs:
        mark = "*" if d["varied"] else " "
        click.echo(f"  {d['name'] + mark:<10}{d['Z']:>11.5g}{math.degrees(d['theta']):>13.4g}{d['R']:>11.5g}"
                   f"{d['L'] * 1e3:>10.5g}{d['m']:>14.5g}{d['n']:>12.5g}")
    if result.scale is not None:
        click.echo(f"  common factor: {result.scale:.6g}")
    cr = result.critical
    click.echo(f"  binding: {cr['binding']} in scenario {cr['scenario']!r}: mode {cr['re']:.4f} ± "
               f"{abs(cr['im']):.4f}j (ζ = {cr['damping_ratio']:.4f})")
    v = result.verification
    sdp = {True: "passed", False: "FAILED", None: "skipped"}[v.sdp]
    click.echo(f"  verification: eigenvalues {'passed' if v.eigenvalues else 'FAILED'}, Lyapunov certificate "
               f"{'passed' if v.certificate else 'FAILED'}, SDP certificate {sdp}")
    if v.bracket is not None:
        b = v.bracket
        if b.root is not None:
            click.echo(f"  bracketing (brentq): boundary at {b.root:.6g}, NLP answer {b.answer:.6g} "
                       f"(relative difference {b.relative_difference:.1e})")
        else:
            click.echo(f"  bracketing: {b.note}")
    s = result.solver
    click.echo(f"  IPOPT: {s['return_status']}, {s['iterations']} iterations, {s['seconds']:.2f} s "
               f"({s['variables']} variables, {s['constraints']} constraints; start: {s['start']})")


def _run_design(which: str, spec: str, model, equilibrium, min_damping, min_decay, as_json: bool) -> None:
    from .design import max_droop, min_z

    sp = load(spec, {"constraints.min_damping_ratio": min_damping, "constraints.min_decay_rate": min_decay})
    fn = min_z if which == "min-Z" else max_droop
    result = fn(sp, model=model, equilibrium=equilibrium)
    if as_json:
        emit_json(result.to_dict())
    else:
        print_design(result)
    if not result.solved:
        raise Failed()


@cli.command("min-Z")
@spec_argument
@model_options
@design_options
@output_options
def min_z_command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool) -> None:
    """Smallest coupling impedances meeting the constraints in every scenario (design.min_Z)."""
    _run_design("min-Z", spec, model, equilibrium, min_damping, min_decay, as_json)


@cli.command("max-droop")
@spec_argument
@model_options
@design_options
@output_options
def max_droop_command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool) -> None:
    """Largest droop gains meeting the constraints in every scenario (design.max_droop)."""
    _run_design("max-droop", spec, model, equilibrium, min_damping, min_decay, as_json)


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


