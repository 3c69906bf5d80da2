"""``lvmg-design sweep``."""

from __future__ import annotations

import click

from ..errors import SpecError
from .common import (
    check_report_target,
    flags,
    load,
    model_options,
    output_options,
    progress_bar,
    report_option,
    show,
    spec_argument,
    write_requested_report,
)

#: the library's parameter names -> this command's flags (errors name the flags)
SWEEP_FLAGS = {"start": "--from", "stop": "--to", "steps": "--steps", "log": "--log", "scenario": "--scenario",
               "scale": "--scale"}


@click.command()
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
    from ..sweep import sweep as run

    if (param is None) == (scale_path is None):
        raise SpecError([("--param", "give exactly one of --param PATH (set) or --scale PATH (common factor)")])
    option, param = ("--param", param) if scale_path is None else ("--scale", scale_path)
    s = load(spec)
    try:
        s.get(param)
    except SpecError as exc:
        raise SpecError([(f"{option} {param}", "; ".join(m for _, m in exc.problems))]) from None
    check_report_target(report, s)
    with progress_bar(as_json, total=steps, desc="sweep", unit="point", leave=False) as bar, \
            flags(**SWEEP_FLAGS, param=option):
        result = run(s, param, start, stop, steps, log=log, model=model, equilibrium=equilibrium,
                     scenario=scenario, progress=bar.update if bar is not None else None,
                     scale=scale_path is not None)
    show(result, as_json, s)
    write_requested_report(report, s, result, as_json)
