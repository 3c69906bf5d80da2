"""The evidence a design carries: optimality (the 1 % steps, multipliers, bracketing), stage summaries,
the critical mode and the binding constraint.

The optimality evidence (point 7 of issue 10) is a typed record (:class:`Optimality` with one
:class:`OptimalityStep` per varied DG); the JSON ``optimality`` block of the CONTRACT is rendered from it
(:meth:`Optimality.to_dict`). A stage's row of the JSON ``continuation`` list is :func:`stage_summary`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .evaluator import Evaluator
from .parametrisation import dg_rows
from .records import status_message

#: relative size of the optimality step of point 7 (issue 10): a 1 % move of one DG toward a better objective
OPTIMALITY_STEP = 0.01
#: a variable this close (relative) to the bound on its better side is "at its bound" for the optimality step
AT_BOUND = 1e-4


@dataclass(frozen=True)
class OptimalityStep:
    """The 1 % step of one varied DG (its variables together) toward a better objective.

    ``breaks``: the step breaks a constraint (None: the DG is at its bound, no step); ``margin``: the
    smallest relative margin after the step (None: no operating point, or no step); ``undecided``: the
    eigenvalues could not decide the stepped design (:attr:`lvmg_design.certify.Worst.undecided`: it lies on
    the boundary within the arithmetic's accuracy). Such a step counts as breaking, as every point without
    a verdict counts as outside in the searches, and the JSON and the text say it was not decided.
    """

    dg: str
    at_bound: bool
    breaks: bool | None
    margin: float | None
    undecided: bool = False

    def to_dict(self) -> dict:
        return {"dg": self.dg, "at_bound": self.at_bound, "breaks": self.breaks, "margin": self.margin,
                "undecided": self.undecided}


@dataclass(frozen=True)
class Optimality:
    """Evidence that a design is optimal, in the verification model (the JSON ``optimality`` block).

    ``holds``: every step that exists breaks a constraint. ``multipliers`` / ``bound_multipliers``: IPOPT's
    at the answer (an NLP answer); ``bracketing``: the one-parameter search (a bracketed answer).
    """

    step: float
    model: str
    steps: tuple[OptimalityStep, ...]
    multipliers: dict | None = None
    bound_multipliers: dict | None = None
    bracketing: dict | None = None
    extra: dict = field(default_factory=dict)       # comparisons added by the callers (common scale, ...)

    @property
    def holds(self) -> bool:
        return all(s.breaks is not False for s in self.steps)

    @property
    def all_at_bound(self) -> bool:
        return bool(self.steps) and all(s.at_bound for s in self.steps)

    def loose(self) -> list[str]:
        """The DGs whose 1 % step still meets the constraints."""
        return [s.dg for s in self.steps if s.breaks is False]

    def to_dict(self) -> dict:
        out: dict = {"step": self.step, "model": self.model, "steps": [s.to_dict() for s in self.steps],
                     "holds": self.holds}
        if self.multipliers is not None:
            out["multipliers"] = self.multipliers
            if self.bound_multipliers is not None:
                out["bound_multipliers"] = self.bound_multipliers
        elif self.bracketing is not None:
            out["bracketing"] = self.bracketing
        return {**out, **self.extra}


def groups_of(par, n: int) -> list[str]:
    """Per design variable, its group (DG, or factor); ``x<k>`` where the parametrisation names none."""
    return list(par.groups) if par.groups is not None else [f"x{k}" for k in range(n)]


def optimality_steps(par, x: np.ndarray):
    """The 1 % steps of the optimality evidence: ``(group, stepped x or None at its bound)`` per varied DG.

    A DG's variables move together by :data:`OPTIMALITY_STEP` toward the better objective, clipped to the
    bounds; a DG at its bound (within :data:`AT_BOUND` relative: IPOPT's interior point stops a hair
    inside, ~1e-8) has no step.
    """
    groups = groups_of(par, x.size)
    down = par.better_down
    for grp in dict.fromkeys(groups):
        idx = [j for j, g in enumerate(groups) if g == grp]
        if down:
            at_bound = all(x[j] <= par.lbx[j] * (1 + AT_BOUND) + 1e-12 for j in idx)
        else:
            at_bound = all(x[j] >= par.ubx[j] * (1 - AT_BOUND) for j in idx)
        if at_bound:
            yield grp, None
            continue
        xs = x.copy()
        for j in idx:
            xs[j] = x[j] * (1 - OPTIMALITY_STEP) if down else x[j] * (1 + OPTIMALITY_STEP)
        yield grp, np.clip(xs, par.lbx, par.ubx)


def binding_multipliers(outcome) -> dict[str, float] | None:
    """IPOPT multipliers of the binding inequality rows, largest first (equilibrium equalities never bind)."""
    if outcome is None or not getattr(outcome, "multipliers", None):
        return None
    mult = {k: v for k, v in outcome.multipliers.items() if v > 1e-8 and not k.startswith("equilibrium of")}
    return dict(sorted(mult.items(), key=lambda kv: -kv[1]))


def optimality(ev: Evaluator, stage) -> Optimality:
    """Evidence that the design of ``stage`` is optimal (point 7 of issue 10), in the evaluator's model.

    Per varied DG (its variables together) not at a bound: a step of :data:`OPTIMALITY_STEP` toward a
    better objective on that DG alone must break a constraint (exact eigenvalues, smallest relative
    margin < 0); plus the IPOPT multipliers of the binding constraints, or the bracketing evidence
    for a one-parameter answer.
    """
    x = np.asarray(stage.x, float)
    steps = []
    for grp, xs in optimality_steps(ev.par, x):
        if xs is None:
            steps.append(OptimalityStep(grp, True, None, None))
            continue
        m = ev.margin(xs)
        failed = m == -np.inf
        undecided = failed and bool(getattr(ev.worst(xs), "undecided", False))     # cached: no new work
        steps.append(OptimalityStep(grp, False, failed or m < 0, None if failed else float(m), undecided))
    mult = binding_multipliers(stage.outcome)
    lam = None
    if mult is not None and stage.outcome.bound_multipliers is not None:
        lam = {g: float(v) for g, v in zip(groups_of(ev.par, x.size), stage.outcome.bound_multipliers,
                                           strict=False) if abs(v) > 1e-8}
    bracketing = None
    if mult is None and stage.boundary is not None:
        bracketing = {"root": stage.boundary.root, "at_bound": stage.boundary.at_bound,
                      "evaluations": stage.boundary.evaluations}
    return Optimality(OPTIMALITY_STEP, ev.model, tuple(steps), mult, lam, bracketing)


def critical(ver, c, spec) -> dict:
    """The critical mode over every scenario, and the binding constraint named (which limit, where):
    :func:`lvmg_design.oplimits.critical_and_binding`."""
    from ..certify import CONSTRAINT_FIELD
    from ..constraints import margin_scale
    from ..oplimits import FIELDS, critical_and_binding

    return critical_and_binding(ver, spec, c, {**CONSTRAINT_FIELD, **FIELDS}, margin_scale)


@dataclass(frozen=True)
class VmCheck:
    """A stage of a lower-fidelity model re-checked in the verification model (exact margins)."""

    model: str
    passed: bool
    margin: float | None
    binding: str
    scenario: str


def stage_summary(st, vm: str, check: VmCheck | None, objective) -> dict:
    """One row of the JSON ``continuation`` list (CONTRACT): the stage, its design and its checks.

    The keys ``meets_constraints_in_<vm>`` / ``worst_margin_in_<vm>`` (CONTRACT names) are built from the
    verification model's name here, and nowhere parsed back (the text reads :func:`vm_fields`).
    """
    d = {"model": st.model, "source": st.source, "converged": st.converged, "verified": st.verified,
         "objective": objective(st.x) if st.x is not None else None,
         "x": [float(v) for v in st.x] if st.x is not None else None,
         "solver_status": status_message(st.solver), "seconds": st.solver.seconds}
    if st.spec is not None:
        d["dgs"] = [{"name": r["name"], "Z": r["Z"], "m": r["m"], "n": r["n"]} for r in dg_rows(st.spec, set())]
    if st.verification is not None:
        d["critical"] = critical(st.verification, st.spec.constraints, st.spec)
    if check is not None:
        d.update(vm_fields(vm, check.passed, check.margin))
    elif st.model == vm and st.verified is not None:
        d.update(vm_fields(vm, bool(st.verified), checked=False))   # in the verification model: its own check
    if st.reason:
        d["reason"] = st.reason
    return d


def vm_fields(vm: str, passed: bool, margin: float | None = None, checked: bool = True) -> dict:
    """The CONTRACT keys of a continuation row's check in the verification model ``vm``: whether the stage's
    design meets the constraints there, and (``checked``: re-checked there by exact margins) its worst margin."""
    out: dict = {f"meets_constraints_in_{vm}": passed}
    if checked:
        out[f"worst_margin_in_{vm}"] = margin
    return out
