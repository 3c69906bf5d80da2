"""The continuation over the models and the status of its answer: the driver of min-Z and max-droop.

:func:`design` (point 3 of issue 10) in typed steps:

1. :func:`run_stages`: solve in the design model (brentq bracketing for one parameter, IPOPT otherwise,
   :mod:`.stages`); where the verification model (:func:`lvmg_design.design.fidelity.verification_model`)
   is of higher fidelity, solve again in it, warm-started from the previous answer (for IPOPT: that
   answer moved along its ray until it meets the constraints there, :func:`continued_stage`);
2. :func:`candidates`: the designs verified in the verification model (the final answer, its repaired
   start, the feasible starts), and one second opinion of the exact rows where a converged ``ssa``
   answer lost to another candidate (:func:`second_opinion`);
3. the evidence of the best candidate (:func:`lvmg_design.design.evidence.optimality`, after a polish
   where it does not hold), and the status from it (:func:`lvmg_design.design.outcome.decide_status`):
   ``solved`` (verified, optimal, the 1 % steps break a constraint), ``feasible`` (verified, not proven
   optimal: a warning says why), ``optimistic`` (meets the constraints only in a lower-fidelity model),
   ``infeasible`` (nothing verified: :func:`infeasible_reason` names the constraint).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from dataclasses import replace as dc_replace

import numpy as np

from ..errors import InfeasibleOperatingPoint, SolverFailure
from ..models import network_fleet
from . import modal, stages
from .evaluator import SpecEvaluator
from .evidence import VmCheck, critical, optimality, stage_summary
from .fidelity import continuation_models, verification_model
from .outcome import Evidence, Status, decide_status
from .parametrisation import bound_field, dg_rows, objective_of, varied_names
from .records import Message, SolveRecord, status_message
from .result import DesignResult
from .search import STEP, retreat
from .stages import Problem, Stage

#: class fleets: above this many expanded units the NLP is not run again in a verification model without
#: class aggregation (``detailed``; network-static and network-dynamic aggregate classes exactly,
#: :mod:`lvmg_design.models.network_fleet`, so their NLP is per class at any count: measured before that, on
#: 4 classes of 25 units the expanded network-dynamic NLP did not finish in 400 s); the class design is then
#: moved along its ray until the verification model confirms it
NETWORK_NLP_MAX_UNITS = 20


def _ray_stage(p: Problem, prev: Stage, mname: str, x_start, repaired: Stage | None, ev: SpecEvaluator,
               warnings: list) -> Stage:
    """A class design of many units confirmed in a model without class aggregation, not re-optimised."""
    units = sum(d.count for d in p.spec.dgs)
    warnings.append(f"{units} units in classes: the {mname} model has no class aggregation, so the "
                    f"NLP is not re-run in it (over {NETWORK_NLP_MAX_UNITS} expanded units); the "
                    f"{prev.model} class design moved along its ray is what {mname} verifies")
    st2 = repaired if repaired is not None else Stage(
        mname, ev.method, x_start, ev.spec_at(x_start), False, False,
        SolveRecord(f"{prev.model} answer, confirmed in {mname} as it is"), source=f"{prev.model} answer")
    # the ray point sits on the boundary (relative margin ~1e-6), where the Lyapunov certificate
    # can still fail: retreat along the ray into the feasible side, at most 0.1 %
    t0 = time.perf_counter()
    r = retreat(lambda t: ev.clipped(x_start * (1.0 + t if p.par.better_down else 1.0 - t)), ev.verify)
    st2.x, st2.spec, st2.verification, st2.verified = r.x, ev.spec_at(r.x), r.verification, r.passed
    st2.solver = SolveRecord(name="bracketing", return_status=st2.solver.return_status,
                             method=f"the {prev.model} class design along its ray, boundary in {mname} by brentq",
                             evaluations=r.tries, seconds=time.perf_counter() - t0, formulation="bracketing",
                             states=None, variables=len(x_start), constraints=0, always=("states",))
    return st2


def continued_stage(p: Problem, prev: Stage, mname: str, warnings: list, polish: bool = True) -> Stage:
    """The NLP stage in ``mname`` warm-started from the previous stage's answer (point 3 of issue 10).

    The start is the previous answer where it meets the constraints in ``mname``, else that answer moved
    along its ray until it does (:func:`lvmg_design.design.stages.repair`, recorded as ``repaired``). A
    class fleet of more than :data:`NETWORK_NLP_MAX_UNITS` expanded units in a model without class
    aggregation (``detailed``) is not re-optimised: the previous class design moved along its ray is what
    ``mname`` verifies.
    """
    ev = p.evaluator(mname)
    x_from = prev.x
    x_start = None
    if x_from is not None:
        x_start = x_from if ev.feasible(x_from) else stages.repair(ev, x_from)
    repaired = None
    if x_start is not None and x_start is not x_from:
        repaired = Stage(mname, ev.method, x_start, ev.spec_at(x_start), False, False,
                         SolveRecord("moved along the ray of the previous answer"),
                         source=f"{prev.model} answer moved along its ray")
    start = (f"continued from {prev.model}", x_start) if x_start is not None else None
    units = sum(d.count for d in p.spec.dgs)
    if (x_start is not None and mname != "simplified" and units > NETWORK_NLP_MAX_UNITS
            and any(d.count > 1 for d in p.spec.dgs) and not network_fleet.applies(p.spec, mname)):
        return _ray_stage(p, prev, mname, x_start, repaired, ev, warnings)
    st2 = stages.nlp_stage(p, mname, start=start, polish=polish)
    if repaired is not None:
        repaired.verification = ev.verify(repaired.x)
        repaired.verified = repaired.verification.passed
        st2.repaired = repaired
    return st2


def run_stages(p: Problem, design_model: str, models: list[str], vm: str, warnings: list) -> list[Stage]:
    """Step 1: one stage per model of the continuation."""
    out: list[Stage] = []
    # one parameter: bracketing (seconds at any size); an explicit lmi/spectral request keeps the NLP
    if p.par.one_parameter is not None and p.auto:
        start = float(p.par.starts[0][1][0])
        for mname in models:
            st = stages.one_parameter_stage(p, mname, start)
            out.append(st)
            if st.x is not None and st.converged:
                start = float(st.x[0])
        return out
    # the exact polish of an ssa answer: in the final model
    out.append(stages.nlp_stage(p, design_model, polish=vm == design_model))
    for mname in models[1:]:
        out.append(continued_stage(p, out[-1], mname, warnings, polish=mname == vm))
    return out


def candidates(final: Stage, ev: SpecEvaluator) -> list[Stage]:
    """Step 2: the designs verified in the verification model: the answer, its repaired start, the starts."""
    out = [st for st in (final, final.repaired) if st is not None and st.verified]
    objective = objective_of(ev.par)
    best = min((objective(st.x) for st in out if st.x is not None), default=math.inf)
    for lbl, x0 in final.feasible_starts:
        if objective(x0) >= best:
            continue        # never chosen over a verified design at least as good (9.4 s a verification at 100 DGs)
        v0 = ev.verify(x0)
        if v0.passed:
            out.append(Stage(ev.model, ev.method, np.asarray(x0, float), ev.spec_at(x0), False, True,
                             SolveRecord("start"), verification=v0, source=f"start ({lbl})"))
    return out


def second_opinion(p: Problem, final: Stage, cands: list[Stage], vm: str) -> Stage | None:
    """A converged ``ssa`` answer that lost to a verified candidate (its conservative bound kept it off the
    exact boundary, into a worse local optimum) gets one try of the exact per-mode rows from the best one.

    Measured on 100 units in 10 classes (bus, network-dynamic): ssa 1.12005 against the simplified answer
    moved along its ray 1.09592; the exact rows from there 1.02167. Returns the better stage, or None.
    """
    objective = objective_of(p.par)
    if not (cands and p.par.one_parameter is None and p.auto and final.model == vm
            and final.solver.formulation == "ssa" and final.converged and final.x is not None):
        return None
    best0 = min(cands, key=lambda s: objective(s.x))
    if best0 is final or best0.x is None:
        return None
    # a second opinion, not a second stage: at most as long as the ssa stage took (10 s at least)
    wall = (p.ipopt or {}).get("ipopt.max_wall_time") or min(
        stages.NETWORK_NLP_WALL_SECONDS, max(10.0, float(final.solver.wall_seconds or 0.0)))
    try:
        st3 = stages.nlp_stage(dc_replace(p, ipopt={**(p.ipopt or {}), "ipopt.max_wall_time": wall},
                                          formulation="spectral"),
                               vm, start=(f"the best verified design ({best0.source})", best0.x))
    except (SolverFailure, InfeasibleOperatingPoint):
        return None
    if st3.verified and objective(st3.x) < objective(best0.x):
        st3.source = "IPOPT, exact rows from the best verified design"
        return st3
    return None


def vm_checks(rows: list[Stage], ev: SpecEvaluator) -> dict[int, VmCheck]:
    """The stages of lower-fidelity models re-checked in the verification model (by ``id`` of the stage)."""
    out = {}
    for st in rows:
        if st.x is not None and st.model != ev.model:
            w = ev.worst(st.x)
            out[id(st)] = VmCheck(ev.model, w.margin >= 0, w.margin if math.isfinite(w.margin) else None,
                                  w.field, w.scenario)
    return out


def _constraints(c) -> dict:
    """The constraints block of the JSON (CONTRACT ``constraints``)."""
    return {"min_decay_rate": c.min_decay_rate, "min_damping_ratio": c.min_damping_ratio,
            "max_frequency_deviation": c.max_frequency_deviation,
            "max_voltage_deviation": c.max_voltage_deviation, "damping_modes": c.damping_modes,
            "node_voltage": c.node_voltage, "max_loading": c.max_loading,
            "frequency_band": c.frequency_band, "min_load_served": c.min_load_served}


@dataclass
class _Run:
    """The state of one :func:`design` run that the result is written from."""

    p: Problem
    design_model: str
    vm: str
    vm_reason: str
    warnings: list
    stages: list
    continuation: list
    checks: dict

    @property
    def final(self) -> Stage:
        return self.stages[-1]

    def statuses(self) -> list[str]:
        """The JSON ``solver.stages``: every stage's return status."""
        return [s.solver.return_status for s in self.stages]

    def result(self, status: Status, st: Stage | None, reason=None, opt=None, extra_warnings=()) -> DesignResult:
        """The :class:`DesignResult` of the design ``st`` (None: the spec as given)."""
        p, final = self.p, self.final
        sp = st.spec if st is not None and st.spec is not None else p.spec
        solver = final.solver.to_dict()
        solver["stages"] = self.statuses()
        if st is not None and st is not final and st.solver.polish is not None:
            solver["polish"] = st.solver.polish.to_dict()          # the returned design's own polish
        if st is not None and st is not final and st.solver.coordinate_polish is not None:
            solver["coordinate_polish"] = st.solver.coordinate_polish.to_dict()
        crit = None
        if st is not None and st.verification is not None and status in ("solved", "feasible", "optimistic"):
            crit = self._critical(st, sp, opt)
        eq = solver.get("equilibrium") or (
            "power-flow" if (st.model if st else self.vm) != "simplified" else (st.method if st else "") or "")
        scale = float(st.x[0]) if (st is not None and st.x is not None and p.par.one_parameter) else None
        return DesignResult(
            command=p.command, status=status, model=st.model if st is not None else self.vm,
            equilibrium_method=eq, dgs=dg_rows(sp, varied_names(p.spec, p.command)), scale=scale, critical=crit,
            verification=st.verification if st is not None else None, reason=reason, solver=solver,
            constraints=_constraints(p.spec.constraints), spec=sp,
            warnings=tuple(self.warnings + list(extra_warnings)), design_model=self.design_model,
            verify_model=self.vm, verify_model_reason=self.vm_reason, continuation=tuple(self.continuation),
            optimality=opt.to_dict() if opt is not None else None)

    def _critical(self, st: Stage, sp, opt) -> dict:
        crit = critical(st.verification, self.p.spec.constraints, sp)
        bound = bound_field(self.p.command, self.p.par)
        if (st.boundary is not None and st.boundary.at_bound) or (opt is not None and opt.all_at_bound):
            crit["binding"] = bound      # on its bound (every varied DG on its bound): the bound decides
        if crit["binding"] == bound:
            crit["binding_limit"] = {"constraint": crit["binding"], "kind": "design bound",
                                     "nearest_constraint": crit["binding_limit"]}
        return crit


def _feasible_why(run: _Run, best: Stage, opt) -> list[str]:
    """Why a verified design is ``feasible`` and not ``solved``, in words (the IPOPT statuses typed,
    :class:`lvmg_design.design.records.Message`)."""
    final, vm, objective = run.final, run.vm, objective_of(run.p.par)
    status = status_message(final.solver)
    why = []
    if best is not final and final.converged and final.verified and final.x is not None:
        # IPOPT converged, to a local optimum worse than a verified candidate (e.g. the conservative ssa
        # bound pushed it off the exact boundary): the better design is returned, without a KKT proof
        why.append(Message(f"{final.source} in {vm} converged (", status, ") to a worse "
                           f"design (objective {objective(final.x):.6g}) than {best.source} "
                           f"({objective(best.x):.6g}); returning the better one"))
    elif best is not final:
        why.append(Message(f"{final.source} in {vm} stopped (", status, ") without a "
                           f"verified optimum; returning the best verified design: {best.source}"))
    elif not final.converged and final.solver.name == "bracketing" and len(final.x) > 1:
        why.append(f"the design is the {run.design_model} answer moved along its ray, not re-optimised in {vm}")
    elif not final.converged:
        why.append(Message("IPOPT stopped (", status, "); its last iterate is verified"))
    if not opt.holds:
        why.append(f"a {opt.step:.0%} step on {', '.join(opt.loose())} alone still meets the constraints: "
                   "not proven optimal")
    return why


def _verified(run: _Run, cands: list[Stage], ev: SpecEvaluator) -> DesignResult:
    """Step 3 with a verified candidate: the best one, its evidence (polished where it does not hold)."""
    p, final = run.p, run.final
    objective = objective_of(p.par)
    best = min(cands, key=lambda s: objective(s.x))
    opt = optimality(ev, best)
    if (not opt.holds and p.par.one_parameter is None and best.x is not None
            and best.solver.name != "bracketing"):      # not the class design along its ray
        # not proven optimal (an ssa answer inside the exact set, a start, a stopped iterate): moved onto
        # the exact boundary one DG at a time (:mod:`.polish`), then the same evidence again
        x_old = x_start = best.x
        pol = best.solver.polish
        if pol is None or pol.budget_exhausted:      # polished in its stage: the same polish again gains nothing
            best.x, best.spec, best.verification = stages.polish_stage(
                ev, best.x, best.spec, best.verification, best.solver, float(best.solver.seconds or 0.0))
        if best.x is not x_old:
            best.source = f"{best.source}, polished onto the exact boundary"
            opt = optimality(ev, best)
        if not opt.holds:
            # a DG whose 1 % step still meets the constraints: moved alone onto its own boundary, in rounds
            # (the ray polish above moves every DG together and retreats along the ray, which can leave one
            # DG's slack: measured on the 20-DG feeder, DG17's 1 % step met with margin +7.4e-4)
            x_old = best.x
            opt = stages.coordinate_stage(ev, best, opt, max(stages.POLISH_MIN_SECONDS,
                                                             float(best.solver.seconds or 0.0)))
            if best.x is not x_old:
                best.source = f"{best.source}, per-DG polish"
        if best is final and best.x is not x_start:
            run.continuation[-1] = stage_summary(final, run.vm, None, objective)
    status = decide_status(Evidence(verified=True, optimal=best is final and final.converged,
                                    optimality_holds=opt.holds))
    if status is Status.SOLVED:
        return run.result(status, best, opt=opt)
    return run.result(status, best, opt=opt, extra_warnings=[
        Message(f"status feasible (verified in {run.vm}, not proven optimal): ",
                Message.joined("; ", _feasible_why(run, best, opt)))])


def _optimistic(run: _Run, st: Stage) -> DesignResult:
    """Nothing verified in the verification model, but a lower-fidelity stage met the constraints."""
    chk = run.checks.get(id(st))
    margin = chk.margin if chk is not None and chk.margin is not None else float("nan")
    reason = Message(f"the design meets the constraints only in {st.model}; {run.vm} finds "
                     f"{chk.binding if chk else '?'} violated in scenario {chk.scenario if chk else '?'!r} (relative "
                     f"margin {margin:.3g}) and no {run.vm} design was found (", status_message(run.final.solver), ")")
    return run.result(decide_status(Evidence(lower_only=True)), st, reason=reason)


def infeasible_reason(run: _Run, ev: SpecEvaluator) -> tuple[Message, str, np.ndarray]:
    """``(reason, binding field, best x tried)``: which constraint binds at the best point tried, and
    whether another point is worst on another one (the constraints conflict)."""
    p, final = run.p, run.final
    par = p.par
    tried = [(f"{s.source} in {s.model}", s.x) for s in run.stages if s.x is not None]
    tried += [(lbl, x0) for lbl, x0 in par.starts]
    scored = [(lbl, xv, ev.worst(xv)) for lbl, xv in tried]
    lbl, xb, w_b = max(scored, key=lambda item: item[2].margin)
    reached_txt = f"; the best design found ({lbl}) reaches {w_b.reached:.4g}" if math.isfinite(w_b.reached) else ""
    status = status_message(final.solver)
    if w_b.field.startswith("operating point"):
        return (Message(f"no feasible operating point in scenario {w_b.scenario!r}: {w_b.field} (", status, ")"),
                w_b.field, xb)
    reason = [f"{w_b.field} cannot be met in scenario {w_b.scenario!r} within design bounds "
              f"({bound_field(p.command, par)}){reached_txt} ({final.solver.name or 'solver'}: ", status, ")"]
    near = []                   # limits in conflict: another point tried is worst on another constraint
    if par.one_parameter is not None:     # the neighbours of the best value (one bracketing step away)
        for f in (STEP, 1 / STEP):
            xn = np.clip(np.asarray(xb, float) * f, par.lbx, par.ubx)
            if not np.allclose(xn, xb):
                near.append((f"{par.one_parameter[0]} = {float(xn[0]):.4g}", xn, ev.worst(xn)))
    other = [(lb, w) for lb, _x, w in scored + near if w.field != w_b.field and math.isfinite(w.margin)]
    if other:
        lb, w = max(other, key=lambda item: item[1].margin)
        reason.append(f"; at {lb} the worst constraint is {w.field} instead (relative margin {w.margin:.3g} in "
                      f"scenario {w.scenario!r}): the constraints conflict there")
    return Message(*reason), w_b.field, xb


def _infeasible(run: _Run, ev: SpecEvaluator) -> DesignResult:
    p, final = run.p, run.final
    reason, field_, xb = infeasible_reason(run, ev)
    sp_b = p.par.apply(p.spec, xb)
    return DesignResult(
        command=p.command, status=decide_status(Evidence()), model=run.vm,
        equilibrium_method="power-flow" if run.vm != "simplified" else (final.method or ""),
        dgs=dg_rows(sp_b, varied_names(p.spec, p.command)), scale=None, critical=None, verification=None,
        reason=reason, solver={**final.solver.to_dict(), "stages": run.statuses()},
        constraints=_constraints(p.spec.constraints), spec=sp_b, warnings=tuple(run.warnings),
        design_model=run.design_model, verify_model=run.vm, verify_model_reason=run.vm_reason,
        continuation=tuple(run.continuation), binding=field_)


def design(spec, command: str, par, model: str | None, equilibrium: str | None, sdp: bool,
           ipopt: dict | None = None, formulation: str | None = None, measure=None) -> DesignResult:
    """Continuation over the models, statuses ``solved|feasible|optimistic|infeasible`` (module docstring).

    ``measure``: ``(model, margin(x))``, the margins in that model from another implementation of the same measure
    (:func:`lvmg_design.design.modal.proportional_margin`); the verification stays the independent one."""
    m_model, m_margin = measure if measure is not None else (None, None)
    p = Problem(spec, command, par, equilibrium, sdp, ipopt, formulation, measure=m_margin, measure_model=m_model)
    design_model = model or spec.analysis.model
    vm, vm_reason, notes = verification_model(spec, design_model)
    # fleet scale (issue 19): where the modal formulation applies it designs in the verification model directly
    design_model, p.formulation = modal.route(spec, par, design_model, vm, formulation)
    warnings = list(notes)
    st_list = run_stages(p, design_model, continuation_models(spec, design_model, vm), vm, warnings)
    for st_ in st_list:
        rule = st_.solver.damping_rule or ""
        if rule.startswith("every mode: the lmi") and f"{st_.model}: {rule}" not in warnings:
            warnings.append(f"{st_.model}: {rule}")
    ev = p.measured(SpecEvaluator(spec, par, vm, st_list[-1].method, sdp))
    cands = candidates(st_list[-1], ev)
    st3 = second_opinion(p, st_list[-1], cands, vm)
    if st3 is not None:
        st_list.append(st3)
        cands.insert(0, st3)
    rows = [r for st in st_list for r in (st.repaired, st) if r is not None]
    checks = vm_checks(rows, ev)
    objective = objective_of(par)
    # a stage's repaired start (its warm start moved along the ray) first
    continuation = [stage_summary(r, vm, checks.get(id(r)), objective) for r in rows]
    run = _Run(p, design_model, vm, vm_reason, warnings, st_list, continuation, checks)
    if cands:
        return _verified(run, cands, ev)
    lower = [s for s in st_list if s.model != vm and s.verified]
    if lower:
        return _optimistic(run, lower[-1])
    return _infeasible(run, ev)
