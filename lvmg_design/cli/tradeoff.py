"""``lvmg-design tradeoff``: the Pareto front between coupling impedance and droop gain."""

from __future__ import annotations

import click

from .common import (
    check_report_target,
    flags,
    load,
    model_options,
    output_options,
    report_option,
    show,
    spec_argument,
    write_requested_report,
)

#: the library's parameter names -> this command's flags (errors name the flags)
TRADEOFF_FLAGS = {"start": "--from", "stop": "--to", "steps": "--steps", "min_damping": "--min-damping"}


@click.command()
@spec_argument
@click.option("--from", "start", type=float, default=0.5, show_default=True,
              help="First droop factor (multiplies the droop gains of design.max_droop.vary).")
@click.option("--to", "stop", type=float, default=2.0, show_default=True, help="Last droop factor.")
@click.option("--steps", type=int, default=7, show_default=True, help="Droop factors on the grid (>= 2).")
@click.option("--log", is_flag=True, help="Geometric grid of droop factors.")
@click.option("--min-damping", type=float, multiple=True, metavar="ZETA",
              help="Damping floor of one curve (repeat for several; default constraints.min_damping_ratio).")
@click.option("--per-dg", is_flag=True, help="Per-DG min-Z (IPOPT) instead of the common coupling scale.")
@model_options
@output_options
@report_option
def tradeoff(spec: str, start: float, stop: float, steps: int, log: bool, min_damping: tuple[float, ...],
             per_dg: bool, model: str | None, equilibrium: str | None, as_json: bool, report: str | None) -> None:
    """Min-Z design at every droop factor of a grid: how much droop a coupling impedance affords."""
    from ..tradeoff import tradeoff as run

    s = load(spec)
    check_report_target(report, s)
    with flags(**TRADEOFF_FLAGS):
        result = run(s, start, stop, steps, min_damping=list(min_damping) or None, per_dg=per_dg, model=model,
                     equilibrium=equilibrium, log=log)
    show(result, as_json, s)
    write_requested_report(report, s, result, as_json)
