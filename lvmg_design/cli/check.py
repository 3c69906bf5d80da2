"""``lvmg-design check`` (exit 1 when the fleet fails)."""

from __future__ import annotations

import click

from .common import (
    Failed,
    check_report_target,
    constraint_options,
    load,
    model_options,
    output_options,
    report_option,
    show,
    spec_argument,
    with_constraints,
    write_requested_report,
)


@click.command()
@spec_argument
@model_options
@constraint_options
@output_options
@report_option
def check(spec: str, model: str | None, equilibrium: str | None, min_damping: float | None,
          min_decay: float | None, as_json: bool, report: str | None) -> None:
    """Pass/fail of the fleet against the constraints, every scenario, with margins (exit 1: fail).

    Margins: decay (1/s) and damping ratio beyond their floors, and the common factors on every
    coupling impedance (Z factor) and every droop gain m (m factor) at which a constraint binds.
    """
    from ..check import check as run

    s = with_constraints(load(spec), min_damping, min_decay)
    check_report_target(report, s)
    result = run(s, model=model, equilibrium=equilibrium)
    show(result, as_json, s)
    write_requested_report(report, s, result, as_json)
    if not result.passed:
        raise Failed
