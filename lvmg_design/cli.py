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

MODEL_CHOICES = ["simplified", "network-static", "network-dynamic", "detailed"]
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


REPORT_HELP = ("Also write a report: X.xlsx, X.md (+ PNGs), X.csv (a folder of CSV files), a folder, or "
               "'default' (reports/<spec name>/ with all three forms).")


def _fmt(x: float, w: int = 10, d: int = 4) -> str:
    return f"{x:{w}.{d}g}"


def _num(x: float) -> str:
    """Fixed-point for table columns, scientific where a fast mode would overflow the column."""
    return f"{x:.4f}" if abs(x) < 1e6 else f"{x:.4e}"


def print_analysis(result) -> None:
    """Human-readable tables of the equilibrium and modes of every scenario (:mod:`.report.text`)."""
    from .report.text import analysis_lines

    for line in analysis_lines(result):
        click.echo(line)


# -- the commands ----------------------------------------------------------------------------


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lvmg-design")
def cli() -> None:
    """Parameter design of islanded droop-controlled low-voltage microgrids."""


@cli.command()
@spec_argument
@model_options
@output_options
@click.option("--report", default=None, metavar="PATH", help=REPORT_HELP)
def analyze(spec: str, model: str | None, equilibrium: str | None, as_json: bool,
            report: str | None = None) -> None:
    """Equilibrium, eigenvalues, modes and the critical mode of every scenario."""
    from .analysis import analyze as run

    s = load(spec)
    _report_target(report, s)
    result = run(s, model=model, equilibrium=equilibrium)
    if as_json:
        emit_json(result.to_dict())
    else:
        print_analysis(result)
    _write_report(report, s, result, as_json)


# -- reports, check, sweep -------------------------------------------------------------------


def report_option(f: Callable) -> Callable:
    return click.option("--report", default=None, metavar="PATH", help=REPORT_HELP)(f)


def _report_target(report: str | None, spec) -> None:
    """Validate ``--report`` before any computation (a bad suffix exits 2 at once)."""
    if report is not None:
        from .report import resolve

        resolve(report, spec.name)


def _command_line() -> str:
    """The command as typed (reconstructed from the click context), for the report's Meta."""
    import shlex

    ctx = click.get_current_context()
    parts = [ctx.command_path]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if isinstance(param, click.Argument):
            parts.append(shlex.quote(str(value)))
        elif value is None or value is False or value == param.default:
            continue
        elif param.is_flag:
            parts.append(param.opts[0])
        else:
            parts += [param.opts[0], shlex.quote(str(value))]
    return " ".join(parts)


def _write_report(report: str | None, spec, result, as_json: bool, meta: dict | None = None) -> None:
    if report is None:
        return
    from .report import write_report

    written = write_report(report, spec, result, _command_line(), meta)
    if not as_json:
        shown = sorted({str(p) for p in written if not str(p).endswith(".png")})
        click.echo(f"report: {', '.join(shown)}")


def _override(spec, option: str, path: str, value: Any):
    """``spec`` with ``path`` set from a command-line option; errors name the option."""
    if value is None:
        return spec
    try:
        return spec.replace(path, value)
    except SpecError as exc:
        raise SpecError([(option, "; ".join(m for _, m in exc.problems))]) from None


def print_check(result) -> None:
    a = result.analysis
    c = result.constraints
    floors = [f"Re λ <= -{c['min_decay_rate']:g} 1/s" if c["min_decay_rate"] > 0 else "Re λ < 0",
              f"ζ >= {c['min_damping_ratio']:g}"]
    if c.get("max_frequency_deviation") is not None:
        floors.append(f"|w_e - w_s| <= {c['max_frequency_deviation']:g} rad/s")
    if c.get("max_voltage_deviation") is not None:
        floors.append(f"|E - E_s| <= {c['max_voltage_deviation']:g} V")
    click.echo(f"{a.name}: model {a.model}, equilibrium {a.equilibrium_method}; constraints {', '.join(floors)}")
    if c.get("min_damping_ratio", 0) > 0 and any(s.check.exempt for s in result.scenarios):
        from .constraints import damping_rule_text

        click.echo(f"  {damping_rule_text(c.get('damping_modes', 'droop'))}")
    for w in a.warnings:
        click.echo(f"warning: {w}")
    for s in result.scenarios:
        chk = s.check
        cr = chk.critical
        verdict = "pass" if s.passed else "FAIL (" + ", ".join(chk.violations) + ")"
        click.echo("")
        click.echo(f"scenario {s.name}: {verdict}; binding {chk.binding}, mode "
                   f"{cr['re']:.4f} ± {abs(cr['im']):.4f}j (ζ = {cr['damping_ratio']:.4f})"
                   + (f", dominant states {', '.join(s.binding_states)}" if s.binding_states else ""))
        for k, v in chk.margins.items():
            click.echo(f"  margin {k:<20}{v:>12.4f}")
        if chk.exempt and c.get("min_damping_ratio", 0) > 0:
            click.echo("  exempt from the damping floor (network current modes): " + ", ".join(
                f"{m['re']:.4g} ± {abs(m['im']):.4g}j (dq ζ = {m['damping_ratio']:.3f})" for m in chk.exempt))
        for k, f in s.factors.items():
            what = {"Z": "every coupling Z", "m": "every droop m"}[k[0]]
            if f.value is None:
                click.echo(f"  {k:<27}{'-':>12}  {f.note}")
            else:
                click.echo(f"  {k:<27}{f.value:>12.4f}  {what} x {f.value:.4g}: {f.binding} binds"
                           + (f" ({f.note})" if f.note else ""))
    click.echo("")
    click.echo("PASS" if result.passed else "FAIL")


@cli.command()
@spec_argument
@model_options
@click.option("--min-damping", type=float, default=None, metavar="ZETA",
              help="Minimum damping ratio (overrides constraints.min_damping_ratio).")
@click.option("--min-decay", type=float, default=None, metavar="SIGMA",
              help="Minimum decay rate in 1/s: Re λ <= -SIGMA (overrides constraints.min_decay_rate).")
@output_options
@report_option
def check(spec: str, model: str | None, equilibrium: str | None, min_damping: float | None,
          min_decay: float | None, as_json: bool, report: str | None) -> None:
    """Pass/fail of the fleet against the constraints, every scenario, with margins (exit 1: fail).

    Margins: decay (1/s) and damping ratio beyond their floors, and the common factors on every
    coupling impedance (Z factor) and every droop gain m (m factor) at which a constraint binds.
    """
    from .check import check as run

    s = load(spec)
    s = _override(s, "--min-damping", "constraints.min_damping_ratio", min_damping)
    s = _override(s, "--min-decay", "constraints.min_decay_rate", min_decay)
    _report_target(report, s)
    result = run(s, model=model, equilibrium=equilibrium)
    if as_json:
        emit_json(result.to_dict())
    else:
        print_check(result)
    _write_report(report, s, result, as_json)
    if not result.passed:
        raise Failed


def print_sweep(result) -> None:
    click.echo(f"{result.name}: sweep of {result.param_label} ({result.grid} grid, {len(result.points)} "
               f"points), model {result.model}, scenario {result.scenario}")
    for w in result.warnings:
        click.echo(f"warning: {w}")
    head = result.param_label
    w = max(24, len(head))
    click.echo(f"  {head:>{w}}{'max Re λ (1/s)':>16}{'Im λ (rad/s)':>14}{'min ζ (-)':>11}  verdict")
    for p in result.points:
        if not p.feasible:
            click.echo(f"  {p.value:>{w}.6g}{'':>41}  no operating point")
            continue
        c = p.critical
        click.echo(f"  {p.value:>{w}.6g}{c.real:>16.4f}{abs(c.imag):>14.4f}{p.min_damping:>11.4f}  "
                   f"{'stable' if p.stable else 'UNSTABLE'}")
    if not result.crossings:
        click.echo("no crossing in the range")
    for c in result.crossings:
        what = c.constraint or "stability"
        click.echo(f"crossing ({what}) at {result.quantity} = {c.value:.7g} {result.unit}: {c.from_} -> {c.to}")


@cli.command()
@spec_argument
@click.option("--param", default=None, metavar="PATH",
              help="Spec path of a numeric field: dgs.DG1.m, dgs.*.coupling.Z, system.nominal_voltage; "
                   "quote names with spaces or dots: loads[\"Load R18\"].P.")
@click.option("--scale", "scale_path", default=None, metavar="PATH",
              help="Instead of --param: the grid values are a common factor multiplying every value at PATH "
                   "(dgs.*.coupling.Z keeps each DG's own Z and angle).")
@click.option("--from", "start", type=float, required=True, help="First grid value (SI).")
@click.option("--to", "stop", type=float, required=True, help="Last grid value (SI).")
@click.option("--steps", type=int, default=41, show_default=True, help="Grid points (>= 2).")
@click.option("--log", is_flag=True, help="Geometric grid (positive bounds).")
@click.option("--scenario", default=None, help="Scenario to sweep (default: the spec's first).")
@model_options
@output_options
@report_option
def sweep(spec: str, param: str | None, scale_path: str | None, start: float, stop: float, steps: int, log: bool,
          scenario: str | None, model: str | None, equilibrium: str | None, as_json: bool,
          report: str | None) -> None:
    """Eigenvalue trajectories as one parameter varies, with the stability crossings located.

    Every field matched by --param is set to each grid value (a coupling's Z keeps its angle); with
    --scale PATH every value at PATH is multiplied by the grid value instead (different values keep
    their ratios).
    Crossings of the spectral abscissa through zero (and through the constraint floors, when set)
    are located by bracketing to 1e-6 relative between the grid points.
    """
    from .sweep import sweep as run

    if (param is None) == (scale_path is None):
        raise SpecError([("--param", "give exactly one of --param PATH (set) or --scale PATH (common factor)")])
    option, param = ("--param", param) if scale_path is None else ("--scale", scale_path)
    s = load(spec)
    try:
        s.get(param)
    except SpecError as exc:
        raise SpecError([(f"{option} {param}", "; ".join(m for _, m in exc.problems))]) from None
    _report_target(report, s)
    bar = None
    if not as_json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=steps, desc="sweep", unit="point", file=sys.stderr, leave=False)
    try:
        result = run(s, param, start, stop, steps, log=log, model=model, equilibrium=equilibrium,
                     scenario=scenario, progress=bar.update if bar is not None else None,
                     scale=scale_path is not None)
    finally:
        if bar is not None:
            bar.close()
    if as_json:
        emit_json(result.to_dict())
    else:
        print_sweep(result)
    _write_report(report, s, result, as_json)


@cli.command()
@spec_argument
@click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
              help="Model fidelity (overrides analysis.model).")
@click.option("--scenario", default=None, help="Scenario to start from (default: the first).")
@click.option("--t-end", "t_end", type=float, default=1.0, show_default=True, help="End time (s).")
@click.option("--event", "events", multiple=True, metavar='"t=T KEY=VALUE ..."',
              help="Event, repeatable: t=0.5 with load_scale=1.2, a spec path (dgs.DG1.m=0.006, "
                   "dgs.DG2.coupling.L=2mH, loads.load1.R=30) or trip=DG2.")
@click.option("--dt", type=float, default=1e-3, show_default=True, help="Output step (s).")
@click.option("--rtol", type=float, default=1e-10, show_default=True, help="CVODES relative tolerance.")
@click.option("--atol", type=float, default=1e-10, show_default=True, help="CVODES absolute tolerance.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write the frequency and active power of every DG versus time to this PNG.")
@click.option("--plot-units", type=click.Choice(["pu", "si"]), default="pu", show_default=True,
              help="P in the plots: per unit of each DG's rating (watts where a DG has none) or SI (W).")
@output_options
@report_option
def simulate(spec: str, model: str | None, scenario: str | None, t_end: float, events: tuple[str, ...],
             dt: float, rtol: float, atol: float, plot_path: str | None, plot_units: str, as_json: bool,
             report: str | None) -> None:
    """Nonlinear time-domain response from the equilibrium, with events; fitted mode vs eigenvalue."""
    from .simulate import simulate as run

    if plot_path is not None and not plot_path.lower().endswith(".png"):
        raise SpecError([("--plot", f"expected a .png file, got {plot_path!r}")])
    bar = None
    if not as_json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=t_end, unit="s", desc="simulate", file=sys.stderr, leave=False,
                   bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s")

    def progress(t: float) -> None:
        if bar is not None:
            bar.update(t - bar.n)

    s = load(spec)
    _report_target(report, s)
    try:
        result = run(s, model=model, scenario=scenario, events=events, t_end=t_end, dt=dt,
                     rtol=rtol, atol=atol, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if plot_path is not None:
        from .report.simulation_plots import plot_simulation

        try:
            plot_simulation(result, plot_path, per_unit=plot_units == "pu")
        except OSError as exc:
            raise SpecError([("--plot", f"cannot write {plot_path!r}: {exc.strerror or exc}")]) from None
    if as_json:
        emit_json(result.to_dict())
    else:
        print_simulation(result)
    _write_report(report, s, result, as_json, meta={"plot_units": plot_units})


def print_simulation(result) -> None:
    """Human-readable summary of a simulation."""
    d = result.to_dict()
    click.echo(f"{result.name}: nonlinear response, model {result.model}, scenario {result.scenario}, "
               f"t_end = {result.t_end:g} s ({d['status']}: {d['message']})")
    s = d["solver"]
    click.echo(f"  solver {s['integrator']}, rtol {s['rtol']:g}, atol {s['atol']:g}, "
               f"output step {s['output_step']:g} s")
    for note in d["notes"]:
        click.echo(f"  note: {note}")
    for w in d["warnings"]:
        click.echo(f"  warning: {w}")
    click.echo(f"  equilibrium before: w_e = {result.w_e:.4f} rad/s ({result.w_e / (2 * math.pi):.4f} Hz)")
    for e in result.events:
        click.echo(f"  event at t = {e.t:g} s: {e.describe()}")
    nad = d["frequency_nadir"]
    if nad:
        click.echo(f"  frequency nadir {nad['frequency']:.4f} rad/s ({nad['frequency_hz']:.4f} Hz) at "
                   f"t = {nad['time']:.4f} s ({nad['dg']}), {nad['drop']:.4g} rad/s below w_e")
    st = d["settling_time"]
    if result.events:
        click.echo(f"  settling time (2 % band) {'not settled by t_end' if st is None else f'{st:.4f} s'}"
                   f" after the last event; largest power excursion {100 * d['max_power_excursion']:.2f} %")
    click.echo(f"  {'DG':<12}{'f (rad/s)':>12}{'E (V)':>10}{'P (W)':>11}{'Q (var)':>11}"
               f"{'P eq. (W)':>12}{'Q eq. (var)':>13}")
    for r in d["final"]["dgs"]:
        eq = r.get("equilibrium")
        tail = f"{eq['P']:>12.2f}{eq['Q']:>13.2f}" if eq else f"{'offline' if not r['online'] else '':>12}"
        click.echo(f"  {r['name']:<12}{r['frequency']:>12.4f}{r['E']:>10.3f}{r['P']:>11.2f}{r['Q']:>11.2f}{tail}")
    if d["equilibrium_after_error"]:
        click.echo(f"  no equilibrium after the events: {d['equilibrium_after_error']}")
    ag = d["agreement"]
    if ag:
        f, e = ag["fitted"], ag["eigenvalue"]
        click.echo(f"  fitted mode (matrix pencil) {f['re']:.4f} ± {abs(f['im']):.4f}j (ζ = {f['damping_ratio']:.4f}), "
                   f"critical eigenvalue {e['re']:.4f} ± {abs(e['im']):.4f}j (ζ = {e['damping_ratio']:.4f}): "
                   f"{100 * ag['relative_error']:.2f} % apart")
        click.echo(f"  {ag['regime']}")
    elif result.events:
        click.echo("  no oscillation to fit after the last event")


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

    from .importers.pandapower import DGPlacement, load_net, rating_warnings, spec_from_pandapower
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
    warnings = rating_warnings(data)
    for w in warnings:
        click.echo(f"lvmg-design: warning: {w}", err=True)
    header = "".join(f"# warning: {w}\n" for w in warnings) + "".join(f"# note: {n}\n" for n in notes)
    header = f"# imported from pandapower by: {shlex.join(argv)}\n" + header
    if out:
        try:
            with open(out, "w", encoding="utf-8") as fh:
                fh.write(header + text)
        except OSError as exc:
            raise SpecError([("--out", f"cannot write {out} ({exc.strerror})")]) from None
    if as_json:
        emit_json({"spec": data, "notes": notes, "warnings": warnings, "written": out})
    elif out:
        click.echo(f"wrote {out}: {len(data['dgs'])} DGs, {len(data['loads'])} loads, {len(data['lines'])} lines")
        for n in notes:
            click.echo(f"note: {n}")
    else:
        click.echo(header + text, nl=False)


@cli.command()
@spec_argument
@click.option("--samples", type=click.IntRange(min=1), required=True, help="Number of Monte Carlo samples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the draw (fixed seed, same numbers).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:8786); default: batches on this machine.")
@click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
              help="Equilibrium of the simplified model (overrides analysis.equilibrium).")
@click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
              help="Model fidelity (overrides analysis.model); network models are evaluated per sample.")
@click.option("--report", "report_path", default=None, metavar="PATH", help="Write a report (.xlsx, .md, csv folder).")
@output_options
def study(spec: str, samples: int, seed: int, scheduler: str | None, equilibrium: str | None,
          model: str | None, report_path: str | None, as_json: bool) -> None:
    """Monte Carlo over the spec's tolerances: probability of meeting the constraints, worst case."""
    from .study import run_study

    sp = load(spec)
    bar = None
    if not as_json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=samples, unit="sample", desc="study", file=sys.stderr)
    try:
        result = run_study(sp, samples, seed=seed, scheduler=scheduler, equilibrium=equilibrium,
                           progress=bar.update if bar else None, model=model)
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
    click.echo(f"{d['name']}: {samples} samples (seed {seed}), model {d['model']}, tolerances "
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


# -- design commands (min-Z, max-droop) --------------------------------------------------------


def design_options(f: Callable) -> Callable:
    f = click.option("--min-decay", type=float, default=None,
                     help="sigma_min in 1/s (overrides constraints.min_decay_rate).")(f)
    f = click.option("--min-damping", type=float, default=None,
                     help="zeta_min (overrides constraints.min_damping_ratio).")(f)
    return f


def print_design(result) -> None:
    """Human-readable summary of a design result (:func:`.report.text.design_lines`)."""
    from .report.text import design_lines

    for line in design_lines(result):
        click.echo(line)


def _run_design(which: str, spec: str, model, equilibrium, min_damping, min_decay, as_json: bool,
                report: str | None = None) -> None:
    from .design import max_droop, min_z

    sp = load(spec, {"constraints.min_damping_ratio": min_damping, "constraints.min_decay_rate": min_decay})
    _report_target(report, sp)
    fn = min_z if which == "min-Z" else max_droop
    try:
        result = fn(sp, model=model, equilibrium=equilibrium)
    except (SolverFailure, InfeasibleOperatingPoint) as exc:
        if not as_json:
            raise
        # --json always prints the document, with status and reason (issue 10, point 6)
        emit_json({"command": which, "status": "failed", "reason": " ".join(str(exc).split()),
                   "model": model or sp.analysis.model, "verify_model": sp.design.verify_model})
        raise Failed() from None
    if as_json:
        emit_json(result.to_dict())
    else:
        print_design(result)
    _write_report(report, sp, result, as_json, meta={"solver": result.solver})
    if not result.ok:
        raise Failed()


@cli.command("min-Z")
@spec_argument
@model_options
@design_options
@output_options
@report_option
def min_z_command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool, report: str | None) -> None:
    """Smallest coupling impedances meeting the constraints in every scenario (design.min_Z)."""
    _run_design("min-Z", spec, model, equilibrium, min_damping, min_decay, as_json, report)


@cli.command("max-droop")
@spec_argument
@model_options
@design_options
@output_options
@report_option
def max_droop_command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool, report: str | None) -> None:
    """Largest droop gains meeting the constraints in every scenario (design.max_droop)."""
    _run_design("max-droop", spec, model, equilibrium, min_damping, min_decay, as_json, report)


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


