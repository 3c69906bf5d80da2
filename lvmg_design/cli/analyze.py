"""``lvmg-design analyze``."""

from __future__ import annotations

import click

from .common import (
    check_report_target,
    load,
    model_options,
    output_options,
    report_option,
    show,
    spec_argument,
    write_requested_report,
)


@click.command()
@spec_argument
@model_options
@output_options
@report_option
def analyze(spec: str, model: str | None, equilibrium: str | None, as_json: bool,
            report: str | None = None) -> None:
    """Equilibrium, eigenvalues, modes and the critical mode of every scenario."""
    from ..analysis import analyze as run

    s = load(spec)
    check_report_target(report, s)
    result = run(s, model=model, equilibrium=equilibrium)
    show(result, as_json, s)
    write_requested_report(report, s, result, as_json)
