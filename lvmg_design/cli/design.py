"""``lvmg-design min-Z`` and ``lvmg-design max-droop`` (exit 1 when infeasible)."""

from __future__ import annotations

import click

from ..errors import InfeasibleOperatingPoint, SolverFailure
from .common import (
    Failed,
    _report_target,
    _write_report,
    constraint_options,
    emit_json,
    flags,
    load,
    model_options,
    output_options,
    report_option,
    show,
    spec_argument,
    with_constraints,
)


def robust_options(f):
    """``--robust`` and ``--certificate-samples`` of the design commands (issue 15)."""
    f = click.option("--certificate-samples", type=int, default=None, metavar="N",
                     help="Samples of the Monte Carlo certificate of a robust design (design.certificate_samples).")(f)
    return click.option("--robust", is_flag=True, default=False,
                        help="Meet the constraints at every point of the tolerances box (design.robust).")(f)


def _run_design(which: str, spec: str, model, equilibrium, min_damping, min_decay, as_json: bool,
                report: str | None = None, robust: bool = False, certificate_samples: int | None = None) -> None:
    from ..design import max_droop, min_z

    sp = with_constraints(load(spec), min_damping, min_decay)
    if robust:
        sp = sp.model_copy(update={"design": sp.design.model_copy(update={"robust": True})})
    if certificate_samples is not None:
        with flags(**{"design.certificate_samples": "--certificate-samples"}):
            sp = sp.replace("design.certificate_samples", certificate_samples)
    if sp.design.robust:
        from ..design.robust import check_robust

        with flags(**{"design.certificate_samples": "--certificate-samples"} if certificate_samples else {}):
            check_robust(sp)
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
    show(result, as_json)
    _write_report(report, sp, result, as_json, meta={"solver": result.solver})
    if not result.ok:
        raise Failed()


def _design_command(which: str, doc: str):
    """The click command of one design problem: every option shared, only the name and help differ."""

    @click.command(which, help=doc)
    @spec_argument
    @model_options
    @constraint_options
    @output_options
    @report_option
    @robust_options
    def command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool, report: str | None,
                robust: bool, certificate_samples: int | None) -> None:
        _run_design(which, spec, model, equilibrium, min_damping, min_decay, as_json, report, robust,
                    certificate_samples)

    return command


min_z_command = _design_command(
    "min-Z", "Smallest coupling impedances meeting the constraints in every scenario (design.min_Z).")
max_droop_command = _design_command(
    "max-droop", "Largest droop gains meeting the constraints in every scenario (design.max_droop).")
