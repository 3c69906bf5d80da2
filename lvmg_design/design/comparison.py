"""The per-DG answers compared with their one-parameter special cases (points 6 and 7 of issue 10).

Per-DG min-Z is never worse than the common scale, per-DG max-droop never worse than proportional droop:
both special cases are bracketed (seconds, :func:`lvmg_design.design.stages.one_parameter_stage`) and,
where the per-DG answer is worse or there is none, the verified special case is returned (``feasible``,
with a warning). The comparison is recorded in the JSON ``optimality`` block
(``common_scale_comparison``, ``proportional_comparison``).
"""

from __future__ import annotations

from dataclasses import replace as dc_replace

import numpy as np

from ..errors import SpecError
from ..spec import Spec
from . import nlp
from .continuation import design
from .evidence import critical
from .modal import common_scale_margin, common_scale_rows
from .outcome import Evidence, decide_status
from .parametrisation import (
    dg_rows,
    droop_profile,
    max_droop_parametrisation,
    min_z_parametrisation,
    varied_names,
)
from .result import DesignResult
from .search import boundary
from .stages import TARGET_MARGIN, Problem, one_parameter_stage

#: per-DG min-Z counts as worse than the common scale only beyond this relative difference: the LMI
#: certificate keeps its answer ~1e-5 relative inside the boundary, the bracketing ~1e-6
COMMON_SCALE_SLACK = 1e-4
#: the bracket step of the exact common-scale search from the rows' own boundary: the rows differ from the
#: exact measure by ≤ ~1e-3 relative near a coalescence (modal.EXACT_BAND is five times that), so the exact
#: boundary lies within a step of 1 % of it
ROWS_STEP = 1.01

#: the per-DG max-droop NLP starts from the proportional answer times this (strictly inside the feasible set:
#: from the boundary point itself IPOPT's first steps leave the set; measured on the 5-DG bus fleet in
#: network-dynamic: the spectral rows stopped with Infeasible_Problem_Detected from it)
PROPORTIONAL_START = 0.95


def proportional_max_droop(spec: Spec, model, equilibrium, sdp, measure=None) -> DesignResult | None:
    """Proportional max-droop of ``spec`` by bracketing (None: no common factor fits the bounds); ``measure``:
    ``(model, margin([k]))`` on the per-DG design's modal evaluator
    (:func:`lvmg_design.design.modal.proportional_margin`)."""
    try:
        prop_spec = spec.edited(lambda data: data["design"]["max_droop"].update(proportional=True))
        par = max_droop_parametrisation(prop_spec)
    except SpecError:
        return None
    return design(prop_spec, "max-droop", par, model, equilibrium, sdp, None, "auto", measure=measure)


def proportional_start(prop: DesignResult | None, par: nlp.Parametrisation, design_model: str) -> np.ndarray | None:
    """The proportional factor ``k`` as per-DG variables (every ``x_i = k``), from its verified stage in the
    design model (the per-DG factors share the base gains of :func:`droop_profile`)."""
    if prop is None:
        return None
    for st in prop.continuation or ():
        if st.get("model") == design_model and st.get("verified") and st.get("x"):
            x = np.full(par.lbx.size, PROPORTIONAL_START * float(st["x"][0]))
            return np.clip(x, par.lbx, par.ubx)
    return None


def _mean_factor(spec: Spec, dgs) -> float:
    """Per-DG max-droop objective ``mean(m_i/m_i⁰)`` (and/or ``n``) of the design rows ``dgs``."""
    m0, n0 = droop_profile(spec)
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    base = {"m": m0, "n": n0}
    vals = [row[g] / base[g][i] for g in which for i, row in enumerate(dgs)]
    return float(np.mean(vals))


def not_worse_than_proportional(spec: Spec, result: DesignResult, prop: DesignResult | None) -> DesignResult:
    """Per-DG max-droop is never worse than proportional max-droop on the same spec (points 6, 7 of issue 10).

    Proportional droop (every factor ``k``) is a special case of the per-DG problem, with objective
    ``mean(k_i) = k``. Where the per-DG answer is worse (a local optimum, a stopped solver) or there is
    none (``infeasible``, ``optimistic``), the verified proportional design is returned with status
    ``feasible`` and a warning saying so.
    """
    if prop is None:
        return result
    k = prop.scale if prop.ok else None
    per = _mean_factor(spec, result.dgs) if result.ok else None
    compare = {"proportional": k, "per_dg": per, "proportional_status": prop.status.value}
    opt = dict(result.optimality or {})
    opt["proportional_comparison"] = compare
    if k is not None and (per is None or k > per * (1 + COMMON_SCALE_SLACK)):
        why = (f"the per-DG answer (mean factor {per:.6g}) is worse than the proportional factor {k:.6g}"
               if per is not None else
               f"the per-DG design found none ({result.status}: {result.reason or 'no verified design'})")
        sp = None
        if prop.spec is not None:                  # the designed spec, with the per-DG problem it answers
            sp = prop.spec.edited(lambda data: data["design"]["max_droop"].update(proportional=False))
        return dc_replace(
            prop, status=decide_status(Evidence(verified=True)), spec=sp, scale=None,
            optimality={**(prop.optimality or {}), **opt},
            solver={**prop.solver, "replaced": result.solver, "replaced_by": "proportional bracketing"},
            warnings=(*result.warnings, f"{why}; returning the proportional design (bracketing in "
                      f"{prop.verify_model}), verified, not proven optimal among per-DG designs"),
            continuation=tuple(result.continuation or ()) + tuple(
                {**c, "source": f"proportional {c.get('source', '')}"} for c in prop.continuation or ()),
            dgs=dg_rows(sp, set(spec.dg_names)) if sp is not None else prop.dgs)
    return dc_replace(result, optimality=opt)



def not_worse_than_common_scale(spec: Spec, result: DesignResult, model, equilibrium, sdp) -> DesignResult:
    """Per-DG min-Z is never worse than common-scale min-Z on the same spec (point 7 of issue 10).

    The common scale (every varied coupling × s) is a special case of the per-DG problem; its
    answer (by bracketing, in the verification model) is compared with the per-DG objective
    ``Σ Z_i / Σ Z_i⁰``, which equals ``s`` for it. Where the per-DG answer is worse (a local
    minimum, or a stopped solver), the common-scale design is returned with a warning. The common scale is
    verified (retreat and certificate) only where it could be returned: where its bracketed value, the best it
    can be, does not beat the per-DG answer, the comparison reports that value (the feasible end of the bracket
    on the verification model's measure) with ``common_scale_verified: false``.
    """
    try:
        common_spec = spec.edited(lambda data: data["design"]["min_Z"].update(common_scale=True))
        par = min_z_parametrisation(common_spec)
    except SpecError:
        return result                 # no common scale fits the bounds: nothing to compare
    vm = result.verify_model or result.model
    cs = common_scale_margin(spec, vm)     # after a modal design: on its evaluator's operating points
    start, step = float(par.starts[0][1][0]), None
    rows = common_scale_rows(spec, vm)
    if rows is not None:
        # the boundary located on the rows first (a design point each), then bracketed on the exact measure from
        # there in steps of ROWS_STEP: measured at 50 DGs, 9 brentq evaluations within the exact band from the
        # spec's scale (0.4-0.6 s each), against ~5 from the rows' boundary
        _name, lo, hi, above = par.one_parameter
        b = boundary(rows, start, lo, hi, better_down=above, target=TARGET_MARGIN, rtol=1e-6)
        if b.value is not None and not b.at_bound:
            start, step = b.value, ROWS_STEP
    w_n = spec.system.nominal_frequency
    names = varied_names(spec, "min-Z")
    Z0 = sum(abs(d.coupling.impedance(w_n)) for d in spec.dgs if d.name in names)
    Z_per = sum(d["Z"] for d in result.dgs if d["name"] in names)
    obj_per = Z_per / Z0 if result.ok else None      # no verified per-DG design: the common scale is the answer

    def needed(s: float) -> bool:
        # the retreat only moves the bracketed scale up (worse): a bracketed scale that does not beat the per-DG
        # answer cannot replace it retreated either, and its verification (~7 s at 100 DGs, 2-4 tries of the
        # Lyapunov certificate on the boundary) decides nothing
        return obj_per is None or s < obj_per * (1 - COMMON_SCALE_SLACK)

    st = one_parameter_stage(Problem(common_spec, "min-Z", par, equilibrium, sdp, None, "auto",
                                     measure=None if cs is None else (lambda x: cs(x[0]))), vm, start, step,
                             needed=needed)
    bracketed = st.x is not None and st.converged and not st.verified and not needed(float(st.x[0]))
    compare = {"common_scale": float(st.x[0]) if st.verified or bracketed else None, "per_dg": obj_per,
               "seconds": st.solver.seconds, "common_scale_verified": bool(st.verified)}
    opt = dict(result.optimality or {})
    opt["common_scale_comparison"] = compare
    if st.verified and needed(float(st.x[0])):
        why = (f"the per-DG answer (Σ Z/Σ Z⁰ = {obj_per:.6g}) is worse than the common scale {float(st.x[0]):.6g}"
               if obj_per is not None else f"the per-DG design found none ({result.status}: {result.reason})")
        common = DesignResult(
            command="min-Z", status=decide_status(Evidence(verified=True)), model=vm,
            equilibrium_method=result.equilibrium_method,
            dgs=dg_rows(st.spec, names), scale=float(st.x[0]),
            critical=critical(st.verification, spec.constraints, st.spec),
            verification=st.verification, solver={**result.solver, "replaced_by": "common-scale bracketing"},
            constraints=result.constraints, spec=st.spec,
            warnings=(*result.warnings, f"{why} (bracketing in {vm}); returning the common-scale design"),
            design_model=result.design_model, verify_model=vm, verify_model_reason=result.verify_model_reason,
            continuation=result.continuation,
            optimality=opt,
        )
        return common
    return dc_replace(result, optimality=opt)
