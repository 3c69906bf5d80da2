"""Budgets on the size of the work, checked before any of it starts (exit 2 with the estimate).

A command that would build more states than a dense eigenvalue problem can take, sweep more grid
points, draw more Monte Carlo samples or store more simulated values than the budget is refused at
once, with the estimate and the environment variable that raises the budget, instead of running
for an hour or past the machine's memory. Every budget is an environment variable (README "Input
limits"):

==========================  =========  ==================================================================
variable                    default    what it bounds
==========================  =========  ==================================================================
``LVMG_MAX_STATES``         6000       states of the dense eigenvalue problem of the chosen model path
``LVMG_MAX_GRID_POINTS``    10000      ``sweep --steps``
``LVMG_MAX_SAMPLES``        1000000    ``study --samples``
``LVMG_MAX_SIM_VALUES``     50000000   ``simulate``: output points (t_end/dt + 1) x states
``LVMG_MAX_SECONDS``        900        estimated seconds of a ``study`` on the per-sample path
                                       (secondary loops, voltage-dependent loads; :func:`study_seconds`)
``LVMG_MAX_SPEC_BYTES``     16 MiB     size of the spec file (:mod:`lvmg_design.yamlload`)
``LVMG_MAX_YAML_NODES``     2000000    YAML nodes after alias expansion (:mod:`lvmg_design.yamlload`)
==========================  =========  ==================================================================

A dense 6000-state matrix is 0.3 GB, each set of its complex eigenvectors (participation factors)
0.6 GB, and its LAPACK eigenvalues take minutes on one core (O(N³)); 1000 heterogeneous DGs (2999
states, README "Fleets at scale") stay inside the budget. The simplified model of a fleet with
classes is served by the structured path (:mod:`lvmg_design.aggregate`), whose size is three states
per class, not per unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import SpecError
from .yamlload import env_int

DEFAULTS = {
    "LVMG_MAX_STATES": 6000,
    "LVMG_MAX_GRID_POINTS": 10_000,
    "LVMG_MAX_SAMPLES": 1_000_000,
    "LVMG_MAX_SIM_VALUES": 50_000_000,
    "LVMG_MAX_SECONDS": 900,
    "LVMG_MAX_DESIGN_MB": 4096,
    "LVMG_MAX_FACTOR_SECONDS": 120,
    "LVMG_MAX_REPORT_ROWS": 200_000,
}

#: sustained rate of a dense eigen-decomposition on one core (flop/s), measured on the 2-core test
#: machine under load: ``scipy.linalg.eig`` with left and right vectors of a 600-state matrix, 25·n³ flop,
#: 1.1 s, i.e. 4.9e9 flop/s; 3e9 keeps the estimate on the safe side of it (and of a slower laptop)
EIG_FLOPS = 3e9
#: flop of one analysed scenario of n states: the modal analysis (left and right eigenvectors, 25·n³)
#: and the accuracy estimate of :mod:`lvmg_design.accuracy` (another 25·n³ on the balanced matrix)
EIG_WORK = 50.0
#: seconds per analysed scenario besides the eigenvalues (operating point, model build, bookkeeping;
#: measured ~10 ms on the paper microgrid)
SCENARIO_OVERHEAD = 0.01
#: bytes of a per-DG design per (state of the design model)²: the issue's measurement, per-DG min-Z of
#: 2000 DGs (6000 states) peaking at 6.4 GB, i.e. ~180 bytes per state² (a dozen dense n×n complex arrays:
#: eigenvectors, their inverse, Jacobian rows); the estimate scales it quadratically
DESIGN_BYTES_PER_STATE2 = 180.0
#: seconds of one sample and scenario of the per-sample study path besides the eigenvalues: the sample's
#: spec, the model build, the operating point (Newton), the margins. Measured on the paper microgrid
#: (2 DGs, 50 % constant power, secondary loops) on the loaded 2-core machine
#: (``benchmarks/study_per_sample_rate.py``): 0.014-0.045 s per sample in simplified (16 states),
#: 0.066-0.078 s in network-dynamic (28 states); ``PER_SAMPLE_BASE + PER_SAMPLE_PER_STATE·n`` gives
#: 0.072 s and 0.096 s, on the safe side
PER_SAMPLE_BASE = 0.04
PER_SAMPLE_PER_STATE = 2e-3

# states per unit of each model path (an estimate where the model adds branch states)
# (paper microgrid, 2 DGs, 2 loads, 1 line: network-dynamic 14 states, estimated 16; detailed 30, estimated 32)
_PER_UNIT = {"simplified": 3, "network-static": 3, "network-dynamic": 5, "detailed": 13}
_PER_UNIT_UNKNOWN = 15      # a model added later (inner loops, filters): a generous estimate


@dataclass(frozen=True)
class Limits:
    """The budgets in force (environment variables over :data:`DEFAULTS`)."""

    states: int
    grid_points: int
    samples: int
    sim_values: int
    seconds: int = DEFAULTS["LVMG_MAX_SECONDS"]
    design_mb: int = DEFAULTS["LVMG_MAX_DESIGN_MB"]
    factor_seconds: int = DEFAULTS["LVMG_MAX_FACTOR_SECONDS"]
    report_rows: int = DEFAULTS["LVMG_MAX_REPORT_ROWS"]

    @classmethod
    def from_env(cls) -> Limits:
        get = {k: env_int(k, v) for k, v in DEFAULTS.items()}
        return cls(states=get["LVMG_MAX_STATES"], grid_points=get["LVMG_MAX_GRID_POINTS"],
                   samples=get["LVMG_MAX_SAMPLES"], sim_values=get["LVMG_MAX_SIM_VALUES"],
                   seconds=get["LVMG_MAX_SECONDS"], design_mb=get["LVMG_MAX_DESIGN_MB"],
                   factor_seconds=get["LVMG_MAX_FACTOR_SECONDS"], report_rows=get["LVMG_MAX_REPORT_ROWS"])


def scenario_seconds(states: int) -> float:
    """Estimated seconds to analyse one scenario of ``states`` states (:data:`EIG_WORK`, :data:`EIG_FLOPS`)."""
    return EIG_WORK * float(states) ** 3 / EIG_FLOPS + SCENARIO_OVERHEAD


def per_sample_seconds(states: int) -> float:
    """Estimated seconds of one sample and scenario on the per-sample study path (``states`` states)."""
    return PER_SAMPLE_BASE + PER_SAMPLE_PER_STATE * states + EIG_WORK * float(states) ** 3 / EIG_FLOPS


def study_seconds(spec: Any, samples: int, model: str | None = None) -> float | None:
    """Estimated seconds of a ``study`` of ``samples`` samples on the per-sample path, ``None`` when the
    batched models serve ``spec`` (:func:`lvmg_design.study.needs_per_sample`)."""
    from .study import needs_per_sample

    if not needs_per_sample(spec, model or spec.analysis.model):
        return None
    return samples * len(spec.scenarios) * per_sample_seconds(estimate_states(spec, model))


#: commands whose work is one analysis per scenario (times the grid points for sweep)
_ANALYSIS_COMMANDS = {"analyze", "check", "sweep"}
_DESIGN_COMMANDS = {"min-Z", "max-droop", "tradeoff"}


def estimate_states(spec: Any, model: str | None = None, expanded: bool = False) -> int:
    """States of the largest dense matrix the chosen model path builds for ``spec`` (an estimate).

    Simplified model: 3 per unit, or 3 per class where the structured fleet path serves it (grid-following
    units are constant injections there: no states); network-dynamic and detailed: also the currents of
    the line and load branches (2 states each); network models: 3 per grid-following unit (more in detailed).
    The network models of a fleet with classes count one unit per class
    (:mod:`lvmg_design.models.network_fleet`) unless ``expanded`` (``simulate``: every unit).
    """
    name = model or spec.analysis.model
    units = sum(d.count for d in spec.dgs)
    # secondary loops: at most two integrators and two lags per unit (docs/loads.md)
    secondary = 4 * units + 2 if getattr(spec, "secondary", None) is not None else 0
    per_unit_path = secondary > 0 or any(not ld.is_impedance for ld in spec.loads)
    if name == "simplified":
        from .aggregate import uses_fleet_path

        # simulate (``expanded``) integrates every unit of a class, whatever path the analysis takes
        return 3 * (len(spec.dgs) if uses_fleet_path(spec, name) and not expanded else units) + secondary
    gfls = list(getattr(spec, "gfls", []) or [])
    gfl_units = sum(g.count for g in gfls)
    if (not expanded and not per_unit_path and name in ("network-static", "network-dynamic")
            and any(u.count > 1 for u in [*spec.dgs, *gfls])):
        units, gfl_units = len(spec.dgs), len(gfls)
    per = _PER_UNIT.get(name, _PER_UNIT_UNKNOWN)
    # network-dynamic, detailed: line and load currents, and one voltage lag per non-impedance load
    extra = (2 * (len(spec.lines) + len(spec.loads)) + sum(not ld.is_impedance for ld in spec.loads)
             if name != "network-static" else 0)
    # a GFL unit: PLL angle and integrator, voltage filter (docs/gfl.md); detailed adds its current loop
    extra += gfl_units * (3 + (4 if name == "detailed" else 0))
    return per * units + extra + secondary


def _refuse(option: str, what: str, estimate: float, budget: int, env: str, unit: str = "") -> SpecError:
    return SpecError([(option, f"{what} {estimate:.4g}{unit} exceeds the limit of {budget}{unit} ({env}); "
                               "refused before any work -- reduce it, or raise the limit if the machine can take it")])


def check_budgets(spec: Any, params: dict[str, Any], limits: Limits | None = None, command: str | None = None) -> None:
    """``SpecError`` (exit 2) naming the option when the work would exceed a budget.

    ``params`` maps flags to values as typed (``--model``, ``--steps``, ``--samples``, ``--t-end``,
    ``--dt``); absent flags are not checked. ``command`` (the CLI command's name) adds the budgets of
    its kind of work: the estimated seconds of analyze/check/sweep (scenarios × grid points × one
    analysis, :func:`scenario_seconds`), and for a design the states of the verification model and the
    memory of a per-DG design.
    """
    lim = limits or Limits.from_env()
    model = params.get("--model")
    states = estimate_states(spec, model, expanded=params.get("--t-end") is not None)
    if states > lim.states:
        raise _refuse("--model" if model else "dgs", f"the {model or spec.analysis.model} model would have "
                      "about", states, lim.states, "LVMG_MAX_STATES", " states")
    if command in _ANALYSIS_COMMANDS:
        points = int(params.get("--steps") or 1) if command == "sweep" else 1
        scenarios = 1 if command == "sweep" else len(spec.scenarios)
        seconds = points * scenarios * scenario_seconds(states)
        if seconds > lim.seconds:
            what = (f"{points} grid points" if command == "sweep" else f"{scenarios} scenarios") + \
                f" x {states} states: about"
            raise _refuse("--steps" if command == "sweep" else "scenarios", what, seconds, lim.seconds,
                          "LVMG_MAX_SECONDS", " s")
    if command in _DESIGN_COMMANDS:
        vm = spec.design.verify_model
        v_states = estimate_states(spec, vm)
        if v_states > lim.states:
            raise _refuse("design.verify_model", f"the verification model {vm} would have about", v_states,
                          lim.states, "LVMG_MAX_STATES", " states")
        per_dg = (command == "tradeoff" and params.get("--per-dg")) or (
            command == "min-Z" and not spec.design.min_Z.common_scale) or (
            command == "max-droop" and not spec.design.max_droop.proportional)
        if per_dg:
            n = max(estimate_states(spec, model), v_states)
            mb = DESIGN_BYTES_PER_STATE2 * n * n / 2**20
            if mb > lim.design_mb:
                raise _refuse("design", f"a per-DG design of {len(spec.dgs)} DGs ({n} states) would need about",
                              mb, lim.design_mb, "LVMG_MAX_DESIGN_MB", " MB")
    if command == "study" and params.get("--report") and (params.get("--samples") or 0) > lim.report_rows:
        raise _refuse("--report", "a per-sample report table of", params["--samples"], lim.report_rows,
                      "LVMG_MAX_REPORT_ROWS", " rows")
    steps = params.get("--steps")
    if steps is not None and steps > lim.grid_points:
        raise _refuse("--steps", "a grid of", steps, lim.grid_points, "LVMG_MAX_GRID_POINTS")
    samples = params.get("--samples")
    if samples is not None and samples > lim.samples:
        raise _refuse("--samples", "a study of", samples, lim.samples, "LVMG_MAX_SAMPLES")
    if samples is not None and samples > 0:
        seconds = study_seconds(spec, int(samples), model)
        if seconds is not None and seconds > lim.seconds:
            raise _refuse("--samples", f"a study of {samples} samples x {len(spec.scenarios)} scenarios on the "
                          "per-sample path (secondary loops, voltage-dependent loads or GFL units: each sample "
                          "built and analysed as check does) would take about", seconds, lim.seconds,
                          "LVMG_MAX_SECONDS", " s")
    t_end, dt = params.get("--t-end"), params.get("--dt")
    if t_end is not None and dt is not None and t_end > 0 and dt > 0 and math.isfinite(t_end / dt):
        values = (t_end / dt + 1.0) * states
        if values > lim.sim_values:
            raise _refuse("--t-end/--dt", f"t_end/dt + 1 = {t_end / dt + 1:.4g} output points x {states} "
                          "states =", values, lim.sim_values, "LVMG_MAX_SIM_VALUES")


def params_from_click() -> tuple[dict[str, Any], Any]:
    """The current click command's options as ``{flag: value}`` (longest ``--`` spelling)."""
    import click

    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return {}, None
    out: dict[str, Any] = {}
    for param in ctx.command.params:
        flags = [o for o in getattr(param, "opts", []) if o.startswith("--")]
        if flags and param.name in ctx.params:
            out[max(flags, key=len) if "--report" not in flags else "--report"] = ctx.params[param.name]
    return out, ctx


def check_flags() -> None:
    """The option-range part of :func:`before_work`, for commands without a spec (import-pandapower)."""
    from .safety import check_options

    params, ctx = params_from_click()
    if ctx is not None:
        check_options(params)
        if params.get("--out"):
            from .safety import check_report_target

            check_report_target(Path(params["--out"]), "--out")


def before_work(spec: Any) -> None:
    """Every check the CLI makes before computing: option ranges, budgets, output paths.

    Called from :func:`lvmg_design.cli.load` (one hook) with the click context of the running
    command; does nothing outside a click command (library use).
    """
    from .safety import check_options, check_report_target

    params, ctx = params_from_click()
    if ctx is None:
        return
    check_options(params)
    check_budgets(spec, params, command=ctx.info_name)
    report = params.get("--report")
    if report is not None:
        from .errors import SpecError
        from .report import resolve

        try:
            target = resolve(report, spec.name)
        except SpecError as exc:            # the report layer names its parameter ``path``
            raise exc.with_flags({"path": "--report"}) from None
        check_report_target(target.path / "_" if target.kind == "folder" else target.path)
    for flag in ("--plot", "--out", "--write-spec"):
        if params.get(flag):
            check_report_target(Path(params[flag]), flag)
