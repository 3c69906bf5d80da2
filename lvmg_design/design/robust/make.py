"""The robust design from a nominal one (:func:`make_robust`) and the robust ``min_z`` / ``max_droop``.

:func:`make_robust` runs the steps of :mod:`.robust` in order: the scenario loop along the ray of
the nominal design (:func:`.box.robust_ray`), the per-DG robust NLP where the problem has several
variables (:func:`.per_dg.run_per_dg`), the certificates (:mod:`.certificate`), the verification of
the chosen design and of its worst point, then the typed ``robust`` block
(:class:`.block.RobustBlock`) and the status (:func:`..outcome.decide_status`).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ...errors import InfeasibleOperatingPoint, SolverFailure
from ...spec import Spec
from ..outcome import Evidence, Status, decide_status
from ..records import Message, status_message
from .block import NlpBlock, NominalRecord, RobustBlock, WorstPoint
from .box import Box, RobustSearch, apply_factor, make_box, ray_bounds, robust_ray
from .certificate import certify, check_robust
from .per_dg import NlpSearch, robust_optimality, run_per_dg

#: the ray's method sentence (``robust.method``), and what the per-DG NLP adds to it
METHOD = ("scenario approach with adversarial worst-case search (vertices, study draw, L-BFGS-B over the box; "
          "exact eigenvalues)")
METHOD_NLP = "; per-DG robust NLP over the worst points as parameter scenarios"


def objective_value(result, command: str) -> float:
    """ΣZ of the varied DGs (min-Z, ohm) or the mean droop gain ``m`` over every DG (max-droop, rad/s per W).

    ``robust.cost`` is the ratio of this value between the robust and the nominal design. Along a ray (one
    factor ``k`` on every designed field) that ratio is ``k`` itself; for a per-DG answer it is the ratio of
    the plain means of ``m`` (not of the droop factors the NLP maximises, which differ where the DGs' gains
    differ). With ``max_droop.vary: n`` the gain ``m`` is not designed and the ratio is 1.
    """
    rows = [d for d in result.dgs if d["varied"]]
    if command == "min-Z":
        return float(sum(d["Z"] for d in rows))
    return float(np.mean([d["m"] for d in rows]))


@dataclasses.dataclass(frozen=True)
class _Problem:
    """The robust problem of one design command (what every step reads)."""

    spec: Spec
    command: str
    vm: str                          # the verification model (the box is searched in it)
    method: str | None
    base: Spec                       # the nominal design (or the spec where there is none)
    one_parameter: bool              # the ray is the problem (common scale, proportional droop, one DG)
    per_dg_problem: bool             # the spec's problem has several variables
    requested: int                   # design.certificate_samples


def _problem(spec: Spec, nominal, equilibrium: str | None) -> _Problem:
    from ..parametrisation import resolve_equilibrium

    command = nominal.command
    vm = nominal.verify_model or nominal.model
    if command == "min-Z":
        cfg = spec.design.min_Z
        names = cfg.vary if cfg.vary is not None else spec.dg_names
        # one parameter: the spec asks for it, or the per-DG answer was replaced by the common scale (scale set)
        one = cfg.common_scale or nominal.scale is not None or cfg.vary is not None and len(cfg.vary) == 1
        # several variables (the per-DG robust NLP runs, also where the nominal per-DG answer was replaced by
        # the common scale)
        per_dg = not cfg.common_scale and len(names) > 1
    else:
        one = spec.design.max_droop.proportional or nominal.scale is not None
        per_dg = not spec.design.max_droop.proportional
    return _Problem(spec, command, vm, resolve_equilibrium(spec, vm, equilibrium),
                    nominal.spec if nominal.ok else spec, bool(one), bool(per_dg), spec.design.certificate_samples)


#: measured on the CIGRE feeder (4 DGs, network-dynamic): where the nominal per-DG NLP lost to the common scale,
#: the robust one (9 scenarios) stopped in restoration after 55 s, worse than the ray again
NOT_TRIED = ("the nominal per-DG answer was worse than the common scale (replaced by it), so the per-DG robust NLP "
             "is not tried: the robust common scale")


def _certified_ray(pb: _Problem, box: Box, bounds, better_down: bool,
                   search: RobustSearch) -> tuple[RobustSearch, dict | None, str]:
    """The certificate of the ray answer; a failing certificate sample joins the scenarios once."""
    cert, note = None, ""
    for _ in range(2):
        cert, st, note = certify(apply_factor(pb.base, pb.command, search.k), pb.vm, pb.requested, pb.method)
        if cert["failed"] == 0:
            break
        u_bad = (st.factors[st.worst] - 1.0) / np.where(box.tol > 0, box.tol, 1.0)
        search = robust_ray(box, bounds, better_down, initial=np.vstack([search.scenarios[1:], u_bad]))
        if search.k is None or not search.robust:
            break
    return search, cert, note


def _ray_label(pb: _Problem) -> str:
    if pb.one_parameter:
        return "common scale" if pb.command == "min-Z" else "proportional droop"
    return "the nominal per-DG design's ray"


def _block(pb: _Problem, nominal, box: Box, search: RobustSearch, nlp_search: NlpSearch | None,
           nlp_block: NlpBlock | None, cert: dict | None, cert_note: str, cert_nominal: dict | None,
           seconds: float) -> RobustBlock:
    use_nlp = nlp_block is not None and nlp_block.accepted
    final = nlp_search if use_nlp else search
    return RobustBlock(
        robust=False, method=METHOD + (METHOD_NLP if use_nlp else ""), model=pb.vm, ray=_ray_label(pb),
        design="nlp" if use_nlp else "ray", factor=search.k,
        iterations=search.iterations + (nlp_search.iterations if use_nlp else 0),
        history=search.history,          # the ray's loop (the NLP's: nlp.history)
        scenarios=[box.point(row) for row in final.scenarios],
        worst=WorstPoint(box.point(final.worst_u),
                         final.worst_margin if math.isfinite(final.worst_margin) else None),
        evaluations=box.evaluations + (nlp_search.evaluations if nlp_search else 0), seconds=seconds,
        rate=box.rate if math.isfinite(box.rate) else None,
        nominal=NominalRecord(nominal.status.value, objective_value(nominal, pb.command) if nominal.ok else None,
                              nominal.scale, cert_nominal),
        certificate=cert, certificate_note=cert_note, tolerances=dict(pb.spec.tolerances), nlp=nlp_block)


def _worst_point_critical(pb: _Problem, designed: Spec, worst: WorstPoint, critical):
    """The binding mode at the worst point of the box (exact eigenvalues); marks ``worst.passed``."""
    from ...certify import verify
    from ..evidence import critical as critical_of

    at_worst = designed
    for p, f in worst.factors.items():
        at_worst = at_worst.scale(p, f)
    try:
        ver_w = verify(at_worst, pb.vm, pb.method, sdp=False)
        critical = {**critical_of(ver_w, pb.spec.constraints, at_worst), "at": "worst point of the tolerances box"}
        worst.passed = bool(ver_w.passed)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        worst.passed = False
        worst.note = str(exc)
    return critical


def _nominal_evidence(nominal) -> Evidence:
    """The evidence of the nominal design, robust: a robust answer along a one-parameter ray is the nominal
    problem's answer at a tighter boundary (bracketed as it was), so it keeps the nominal verdict."""
    st = nominal.status
    if st is Status.SOLVED:
        return Evidence(verified=True, optimal=True, optimality_holds=True, robust=True)
    if st is Status.FEASIBLE:
        return Evidence(verified=True, robust=True)
    return Evidence(lower_only=st is Status.OPTIMISTIC, error=st is Status.FAILED)


def _nlp_solver(nominal, nlp_search: NlpSearch, nlp_block: NlpBlock) -> dict:
    o = nlp_search.outcome
    return {"name": "ipopt", "formulation": nlp_search.formulation, "return_status": status_message(o),
            "iterations": o.iterations, "seconds": o.seconds, "build_seconds": o.build_seconds,
            "variables": o.variables, "constraints": o.constraints,
            "start": f"robust NLP over {len(nlp_search.scenarios)} parameter scenarios, from the "
                     + ("robust ray answer" if nlp_block.start == "ray" else "nominal design"),
            "equilibrium": nominal.solver.get("equilibrium"), "nominal": dict(nominal.solver)}


def _robust_status(pb: _Problem, nominal, res, nlp_search: NlpSearch | None, nlp_block: NlpBlock | None):
    """The status of a robust, verified and certified design (and the warnings that explain it)."""
    warnings = list(nominal.warnings)
    if nlp_block is not None and nlp_block.accepted:
        opt = robust_optimality(pb.spec, pb.command, nlp_search, pb.vm, pb.method)
        res = dataclasses.replace(res, solver=_nlp_solver(nominal, nlp_search, nlp_block), optimality=opt)
        solved = nlp_search.converged and nlp_search.scenario_margin is not None and nlp_search.scenario_margin >= 0
        status = decide_status(Evidence(verified=True, optimal=solved, optimality_holds=bool(opt["holds"]),
                                        robust=True))
        if not solved:
            warnings.append(Message("per-DG robust NLP: IPOPT stopped (", nlp_block["return_status"], ") in the "
                                    f"last of {nlp_search.iterations} NLPs; its answer is robust and certified, "
                                    "not proven optimal"))
        elif not opt["holds"]:
            loose = [st["dg"] for st in opt["steps"] if st["breaks"] is False]
            warnings.append(f"per-DG robust NLP: a {opt['step']:.0%} step on {', '.join(loose)} alone still meets "
                            "the constraints over the box: robust and certified, not proven optimal")
    elif not pb.one_parameter:
        status = decide_status(Evidence(verified=True, robust=True))      # along the ray: not a per-DG optimum
        why = Message(" (the per-DG robust NLP: ", nlp_block.reason, ")") if nlp_block is not None else ""
        warnings.append(Message("robust along the ray of the nominal per-DG design (a common factor on it): "
                                "robust and verified, not a per-DG robust optimum", why))
    else:
        status = decide_status(_nominal_evidence(nominal))
    return dataclasses.replace(res, status=status, warnings=tuple(warnings))


def make_robust(spec: Spec, nominal, model: str | None, equilibrium: str | None, sdp: bool,
                formulation: str | None = None, ipopt: dict | None = None):
    """The robust design of ``spec`` from its nominal design result ``nominal`` (a :class:`DesignResult`).

    Returns a new :class:`DesignResult` with a ``robust`` block (:class:`.block.RobustBlock`): ``robust``
    (bool), ``factor`` (robust design factor along the nominal design's ray), ``cost`` (robust ΣZ / nominal
    ΣZ for min-Z, robust droop / nominal droop for max-droop), ``nominal`` (status, objective, probability),
    ``worst`` (the worst point found: factor per toleranced field, relative margin), ``scenarios``,
    ``iterations``, ``history``, ``certificate`` (study of the robust design), ``method``, ``model``,
    ``design`` (``nlp``: the per-DG robust NLP's answer, ``ray``: the ray's) and ``nlp`` (the per-DG
    robust NLP: status, objective against the ray answer's, scenario count, iterations, history).
    Status ``not-robust`` (exit 1) when the worst-case search or the certificate finds a violation.

    Per DG, the ray answer is the start of :func:`.per_dg.robust_nlp`; its answer replaces the ray answer
    when it is robust (worst-case search), certified (1.0) and better than the ray answer
    (:data:`.per_dg.BETTER_THAN_RAY`); else the ray answer is returned and ``nlp.reason`` says why.
    """
    check_robust(spec)
    pb = _problem(spec, nominal, equilibrium)
    t0 = time.perf_counter()
    box = make_box(pb.base, pb.command, pb.vm, pb.method)
    bounds, better_down = ray_bounds(pb.base, pb.command)
    search = robust_ray(box, bounds, better_down)
    cert, cert_note, nlp_block, nlp_search = None, "", None, None
    if pb.per_dg_problem and not pb.one_parameter and (nominal.ok or search.k is not None):
        nlp_search, nlp_block, cert, cert_note = run_per_dg(spec, pb.base, pb.command, pb.vm, pb.method, search,
                                                            pb.requested, formulation, ipopt)
        if not nlp_block.accepted:
            cert = None
    elif pb.per_dg_problem and nominal.scale is not None:
        nlp_block = NlpBlock(reason=NOT_TRIED)
    if cert is None and search.k is not None and search.robust:
        search, cert, cert_note = _certified_ray(pb, box, bounds, better_down, search)
    use_nlp = nlp_block is not None and nlp_block.accepted
    cert_nominal = certify(nominal.spec, pb.vm, pb.requested, pb.method)[0] if nominal.ok else None
    block = _block(pb, nominal, box, search, nlp_search, nlp_block, cert, cert_note, cert_nominal,
                   time.perf_counter() - t0)
    if search.k is None and not use_nlp:
        return dataclasses.replace(nominal, status=decide_status(Evidence(robust=False)), robust=block,
                                   reason=f"robust design: {search.note}")
    return _verified(pb, nominal, block, search, nlp_search, nlp_block, sdp)


def _verified(pb: _Problem, nominal, block: RobustBlock, search: RobustSearch, nlp_search: NlpSearch | None,
              nlp_block: NlpBlock | None, sdp: bool):
    """The chosen design verified, priced and given its status."""
    from ...certify import verify
    from ..evidence import critical as critical_of
    from ..parametrisation import dg_rows, varied_names

    use_nlp = block.design == "nlp"
    final = nlp_search if use_nlp else search
    cert = block.certificate
    designed = nlp_search.spec if use_nlp else apply_factor(pb.base, pb.command, search.k)
    ver = verify(designed, pb.vm, pb.method, sdp=sdp)
    block.robust = robust = bool(final.robust and ver.passed and cert is not None and cert["failed"] == 0)
    varied = varied_names(pb.spec, pb.command)
    critical = critical_of(ver, pb.spec.constraints, designed) if ver.passed else nominal.critical
    critical = _worst_point_critical(pb, designed, block.worst, critical)
    scale = (nominal.scale * search.k) if nominal.scale is not None and not use_nlp else None
    res = dataclasses.replace(nominal, dgs=dg_rows(designed, varied), spec=designed, scale=scale,
                              verification=ver, critical=critical, robust=block)
    block.objective = objective_value(res, pb.command)
    block.cost = block.objective / block.nominal.objective if block.nominal.objective else None
    block.priced = True
    if nlp_block is not None and search.k is not None and search.robust:
        ray_res = dataclasses.replace(nominal, dgs=dg_rows(apply_factor(pb.base, pb.command, search.k), varied))
        nlp_block.ray_objective_value = objective_value(ray_res, pb.command)
    if not robust:
        why = final.note or ("the nominal point fails the verification" if not ver.passed else
                             f"the certificate fails {cert['failed']} of {cert['samples']} samples"
                             if cert else "no certificate")
        return dataclasses.replace(res, status=decide_status(Evidence(verified=True, robust=False)),
                                   reason=Message("robust design: ", why))
    return _robust_status(pb, nominal, res, nlp_search, nlp_block)


#: the parameters of the robust ``min_z`` / ``max_droop`` (numpydoc, shared by both docstrings)
PARAMETERS = """
    Parameters
    ----------
    spec
        The starting fleet; ``spec.design`` and ``spec.constraints`` define the problem,
        ``spec.design.robust`` asks for the robust design over ``spec.tolerances``.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    sdp
        Also confirm the answer by the SDP certificate (cvxpy/Clarabel) besides the Lyapunov one.
    ipopt
        Extra CasADi/IPOPT options (e.g. ``{"ipopt.max_wall_time": 60}``).
    formulation
        ``auto`` | ``lmi`` | ``spectral`` | ``ssa`` (overrides ``design.formulation``).
    """


def min_z(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
          ipopt: dict | None = None, formulation: str | None = None):
    from .. import problems

    result = problems.min_z(spec, model, equilibrium, sdp, ipopt, formulation)
    return _robust_result(spec, result, model, equilibrium, sdp, formulation, ipopt)


def max_droop(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
              ipopt: dict | None = None, formulation: str | None = None):
    from .. import problems

    result = problems.max_droop(spec, model, equilibrium, sdp, ipopt, formulation)
    return _robust_result(spec, result, model, equilibrium, sdp, formulation, ipopt)


min_z.__doc__ = """:func:`lvmg_design.design.problems.min_z`, made robust over the tolerances box with
    ``design.robust``.

    With ``spec.design.robust`` the nominal answer is passed to :func:`make_robust` (the result
    carries a ``robust`` block, status ``not-robust`` where the box is not met).
    """ + PARAMETERS
max_droop.__doc__ = """:func:`lvmg_design.design.problems.max_droop`, made robust over the tolerances box with
    ``design.robust``.

    With ``spec.design.robust`` the nominal answer is passed to :func:`make_robust`.
    """ + PARAMETERS


def _robust_result(spec: Spec, result, model, equilibrium, sdp, formulation=None, ipopt=None):
    if not spec.design.robust:
        return result
    from ..crosscheck import recheck, unrejected

    # from the design its verification model accepts; a more faithful model's verdict is re-done on the robust one
    robust = make_robust(spec, unrejected(result), model, equilibrium, sdp, formulation, ipopt)
    # the network-dynamic / detailed re-check of a simplified design: of the robust design now (once each)
    return recheck(spec, robust) if robust.cross_check else robust
