"""``lvmg-design min-Z`` and ``lvmg-design max-droop`` (exit 1 when infeasible)."""

from __future__ import annotations

import click

from ..errors import InfeasibleOperatingPoint, SolverFailure
from .common import (
    Failed,
    check_report_target,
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
    write_requested_report,
)


def robust_options(f):
    """``--robust`` and ``--certificate-samples`` of the design commands (issue 15)."""
    f = click.option("--certificate-samples", type=int, default=None, metavar="N",
                     help="Samples of the Monte Carlo certificate of a robust design (design.certificate_samples).")(f)
    return click.option("--robust", is_flag=True, default=False,
                        help="Meet the constraints at every point of the tolerances box (design.robust).")(f)


def write_spec_option(f):
    """``--write-spec PATH``: the designed spec as YAML, ready for check, study and simulate."""
    return click.option("--write-spec", "write_spec", default=None, metavar="PATH",
                        help="Also write the designed spec (the input with the designed values written in) "
                             "to PATH (.yaml/.yml), ready for check, study and simulate; only for a "
                             "verified design (solved or feasible).")(f)


def _check_spec_target(path: str | None) -> None:
    """A ``--write-spec`` path must name a YAML file (the folder is checked by ``before_work``)."""
    from pathlib import Path

    from ..errors import SpecError
    from ..report.spec_file import SPEC_SUFFIXES

    if path is None:
        return
    p = Path(path)
    from ..safety import check_name_lengths

    check_name_lengths(p, "--write-spec")   # before p.is_dir(): a name too long raises OSError there
    if p.suffix.lower() not in SPEC_SUFFIXES:
        raise SpecError([("--write-spec", f"give a .yaml or .yml file, got {path!r}")])
    if p.is_dir():
        raise SpecError([("--write-spec", f"{path} is a folder")])


def _write_designed_spec(path: str | None, which: str, result, as_json: bool, like=None) -> tuple[str, bool] | None:
    """Write the designed spec of a verified design to ``path`` (atomic), keeping the couplings in the form
    ``like`` gave them; return the line saying so, or why not, and whether it goes to stderr."""
    if path is None:
        return None
    if not result.ok or result.spec is None:
        return (f"designed spec not written to {path}: status {result.status} (only a verified design "
                "is written)", True)
    import datetime

    from ..errors import SpecError
    from ..report.spec_file import spec_yaml, write_spec_file
    from .common import command_line

    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = [f"Designed by: {command_line()}  ({when})",
              f"{which}: status {result.status}, verified in {result.verify_model or result.model}; "
              "values in SI (ohm, H, rad/s per W, V per var), couplings in the input's form, angles in degrees",
              f"Check it: lvmg-design check THIS_FILE --model {result.verify_model or result.model}"]
    try:
        written = write_spec_file(path, spec_yaml(result.spec, header, like=like))
    except OSError as exc:            # disk full, permissions changed since the check before work
        raise SpecError([("--write-spec", f"cannot write {path} ({exc.strerror or exc})")]) from None
    return None if as_json else (f"designed spec: {written}", False)


def _run_design(which: str, spec: str, model, equilibrium, min_damping, min_decay, as_json: bool,
                report: str | None = None, robust: bool = False, certificate_samples: int | None = None,
                write_spec: str | None = None) -> None:
    from ..design import max_droop, min_z

    _check_spec_target(write_spec)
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
    check_report_target(report, sp)
    fn = min_z if which == "min-Z" else max_droop
    try:
        result = fn(sp, model=model, equilibrium=equilibrium)
    except (SolverFailure, InfeasibleOperatingPoint) as exc:
        if not as_json:
            raise
        # --json always prints the document, with status and reason (issue 10, point 6)
        from ..design.fidelity import default_verify_model

        vm = default_verify_model(sp)
        from ..design.outcome import Evidence, decide_status

        emit_json({"command": which, "status": decide_status(Evidence(error=True)).value,
                   "reason": " ".join(str(exc).split()),
                   "model": model or sp.analysis.model, "verify_model": vm.model, "verify_model_reason": vm.reason})
        raise Failed() from None
    # the files first, the claim last: an interrupt before the status line leaves neither a claim nor a
    # half-written file (the writers are atomic and stop at an interrupt, lvmg_design._signals)
    report_line = write_requested_report(report, sp, result, as_json, meta={"solver": result.solver}, announce=False)
    spec_line = _write_designed_spec(write_spec, which, result, as_json, like=sp)
    show(result, as_json, sp)
    if report_line:
        click.echo(report_line)
    if spec_line:
        click.echo(spec_line[0], err=spec_line[1])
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
    @write_spec_option
    def command(spec: str, model, equilibrium, min_damping, min_decay, as_json: bool, report: str | None,
                robust: bool, certificate_samples: int | None, write_spec: str | None) -> None:
        _run_design(which, spec, model, equilibrium, min_damping, min_decay, as_json, report, robust,
                    certificate_samples, write_spec)

    return command


min_z_command = _design_command(
    "min-Z", "Smallest coupling impedances meeting the constraints in every scenario (design.min_Z).")
max_droop_command = _design_command(
    "max-droop", "Largest droop gains meeting the constraints in every scenario (design.max_droop).")
