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


@cli.command("import-pandapower")
@click.argument("source")
@click.option("--dg", "dg", multiple=True, required=True,
              help="BUS:RATING, e.g. 'Bus R11:50 kVA' (repeat for every DG; BUS is a bus name or index).")
@click.option("--name", default="pandapower-feeder", show_default=True, help="Spec name.")
@click.option("--m-pu", type=float, default=0.01, show_default=True,
              help="Frequency droop: per-unit drop of w_n at rated power.")
@click.option("--n-pu", type=float, default=0.05, show_default=True,
              help="Voltage droop: per-unit drop of V_n at rated reactive power.")
@click.option("--coupling-pu", default="0.02,0.1", show_default=True,
              help="Coupling r,x in per unit of each DG's base impedance p·V_n²/S.")
@click.option("--scenario", "scenario", multiple=True,
              help="NAME=LOAD_SCALE operating scenario (repeat; default one nominal scenario).")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write the spec YAML here (default: print it).")
@output_options
def import_pandapower(source: str, dg: tuple[str, ...], name: str, m_pu: float, n_pu: float,
                      coupling_pu: str, scenario: tuple[str, ...], out: str | None, as_json: bool) -> None:
    """Turn a pandapower net (JSON file, or networks:FUNCTION) into a spec with DGs at named buses."""
    import yaml

    from .importers.pandapower import DGPlacement, load_net, spec_from_pandapower
    from .spec import parse_spec
    from .units import to_si

    placements = []
    for i, item in enumerate(dg):
        bus, sep, rating = item.rpartition(":")
        if not sep or not bus:
            raise SpecError([(f"--dg[{i}]", f"expected BUS:RATING, got {item!r}")])
        try:
            S = to_si(rating.strip(), "apparent_power")
        except (ValueError, TypeError) as exc:
            raise SpecError([(f"--dg[{i}]", f"rating {rating!r}: {exc}")]) from None
        placements.append(DGPlacement(bus=bus.strip(), rating=S))
    try:
        r_pu, x_pu = (float(v) for v in coupling_pu.split(","))
    except ValueError:
        raise SpecError([("--coupling-pu", f"expected r,x (two numbers), got {coupling_pu!r}")]) from None
    scenarios = []
    for i, item in enumerate(scenario):
        label, sep, value = item.partition("=")
        try:
            scenarios.append({"name": label.strip(), "load_scale": float(value)})
        except ValueError:
            raise SpecError([(f"--scenario[{i}]", f"expected NAME=LOAD_SCALE, got {item!r}")]) from None
        if not sep or not label.strip():
            raise SpecError([(f"--scenario[{i}]", f"expected NAME=LOAD_SCALE, got {item!r}")])
    net = load_net(source)
    data, notes = spec_from_pandapower(net, placements, name=name, m_pu=m_pu, n_pu=n_pu,
                                       coupling_pu=(r_pu, x_pu))
    if scenarios:
        data["scenarios"] = scenarios
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    parse_spec(text, source="imported spec")          # the result must be a valid spec
    import shlex

    argv = ["lvmg-design", "import-pandapower", source, *[a for d in dg for a in ("--dg", d)],
            "--name", name, "--m-pu", str(m_pu), "--n-pu", str(n_pu), "--coupling-pu", coupling_pu,
            *[a for sc in scenario for a in ("--scenario", sc)]]
    header = "".join(f"# note: {n}\n" for n in notes)
    header = f"# imported from pandapower by: {shlex.join(argv)}\n" + header
    if out:
        try:
            with open(out, "w", encoding="utf-8") as fh:
                fh.write(header + text)
        except OSError as exc:
            raise SpecError([("--out", f"cannot write {out} ({exc.strerror})")]) from None
    if as_json:
        emit_json({"spec": data, "notes": notes, "written": out})
    elif out:
        click.echo(f"wrote {out}: {len(data['dgs'])} DGs, {len(data['loads'])} loads, {len(data['lines'])} lines")
        for n in notes:
            click.echo(f"note: {n}")
    else:
        click.echo(header + text, nl=False)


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


