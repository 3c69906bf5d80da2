"""The stages of a design in one model: bracketing of one parameter, or the NLP with its verification.

A :class:`Stage` is one design made, and verified, in one model (:func:`one_parameter_stage` for a
common scale or a proportional droop factor, :func:`nlp_stage` for IPOPT). The continuation of
:mod:`.continuation` chains stages over the models; the status is decided from them there.

:func:`nlp_stage` in steps (each a function below):

1. :func:`_stage_model`: the model (classes aggregated exactly), its reduced size, the formulation
   (:func:`choose_formulation`);
2. :func:`_starts`: the starts scored by their exact margin; the feasible ones are tried first;
3. :func:`_solve`: IPOPT (one wall-time budget for the stage), the ``ssa`` fallback of ``auto`` when the
   per-mode rows stall, one restart from a feasible stopped iterate, the better of two stopped iterates;
4. :func:`_verify_answer`: the answer verified, retreating toward its feasible start by round-off steps
   (:func:`lvmg_design.design.search.retreat`), or a stopped iterate moved along its ray (:func:`repair`);
5. :func:`polish_stage`: an ``ssa`` (or stopped) answer moved onto the exact boundary (:mod:`.polish`).

:func:`coordinate_stage` is the driver's per-DG polish (every formulation): the DGs whose 1 % step of the
optimality evidence still meets the constraints, each moved alone onto its boundary, verified, in rounds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..certify import BracketResult, bracket
from ..errors import SpecError
from ..models import build_model
from . import modal, nlp
from .evaluator import MeasuredEvaluator, SpecEvaluator
from .parametrisation import objective_of
from .records import SolveRecord
from .search import Boundary, boundary, retreat, verified_or_none
from .starts import with_line_start

#: ``design.formulation: auto`` uses the Lyapunov-certificate NLP up to this many reduced states and the
#: per-mode spectral constraints above. Measured by benchmarks/bench_design.py: the LMI NLP takes ~1 s at
#: 5 states (2 DGs) but 4-9 s at 8 and 15 s to over 60 s at 14, the spectral one 0.01-0.6 s of IPOPT up to
#: 29 states; at 5 states both are about as fast and the certificates stay smooth where modes coalesce
LMI_MAX_STATES = 5
#: ``auto`` takes ``ssa`` directly from this many reduced states on (20 DGs) when there are several variables
SSA_MIN_STATES = 59
#: IPOPT iteration limit of the per-mode spectral rows under ``design.formulation: auto`` with several
#: design variables, before the ssa fallback: they converge in 25-300 iterations where they converge
#: (benchmarks/bench_design_scale.py, 5-10 DGs) and stall where modes coalesce
AUTO_SPECTRAL_MAX_ITER = 300
#: the one-parameter answer is where the smallest relative margin reaches this (not 0): exactly on the
#: boundary the Lyapunov-equation certificate fails (P grows like 1/margin; measured: ζ − ζ_min = 1.6e-10
#: fails it on the paper microgrid in network-dynamic); 1e-6 of the natural size moves the answer ~1e-6 relative
TARGET_MARGIN = 1e-6
#: wall time (s) of one NLP stage in a network model (spectral try, ssa fallback and restart together) when
#: the caller sets no ``ipopt.max_wall_time``: the stage starts from a verified design (the previous model's
#: answer moved along its ray), so stopping there still returns a verified ``feasible`` design. Measured: the
#: per-DG network-dynamic stages of 20 DGs take 10-20 s; of 40 DGs (bus, two scenarios) they ran past 900 s
NETWORK_NLP_WALL_SECONDS = 120.0
#: time budget of the exact-boundary polish of an ``ssa`` answer (:mod:`.polish`): at least this many seconds,
#: else as long as IPOPT took (the polish then at most doubles the design's solver time)
POLISH_MIN_SECONDS = 20.0
#: the modal SQP's budget in a network model, in design points (each an exact power flow and
#: eigen-decomposition of the network model), instead of :data:`NETWORK_NLP_WALL_SECONDS`: the same answer
#: whatever the load of the machine (measured on the bus fleets: 686-855 points at 20 DGs, 1173-1307 at 50;
#: at load average ~4 the 120 s wall time stopped the 50-DG SQP after 318 iterations, `feasible`); twice the
#: 50-DG count
MODAL_MAX_POINTS = 2500
#: the polish ends where the smallest relative margin is this (ζ − ζ_min ≈ 1e-7 for a floor of 0.1), as the
#: one-parameter answers: the 1 % step test needs the margin below each DG's 1 % sensitivity (measured on the
#: 10-DG bus max-droop: 1.4e-6 for the least sensitive DG, so a target of 1e-5 left three DGs unproven).
#: Where the Lyapunov certificates fail by round-off there (network-dynamic: measured on the 10-DG bus at
#: 6.9e-6, passed at 2.7e-5), :func:`polish_stage` retreats along the design's ray
POLISH_TARGET = TARGET_MARGIN
#: rounds of the driver's per-DG polish (:func:`coordinate_stage`) at most: a DG moved onto its boundary can
#: loosen another DG's 1 % step (the rows couple every DG), so the evidence is taken again after each round
COORDINATE_ROUNDS = 3


@dataclass
class Stage:
    """One stage of the continuation: a design made (and verified) in one model.

    Attributes
    ----------
    model, method
        The model and its equilibrium method.
    x, spec
        The design variables and the designed spec (None: no design).
    converged
        IPOPT converged, or the bracketing found the boundary.
    verified
        Verified in this stage's model.
    solver
        How the design was found (:class:`lvmg_design.design.records.SolveRecord`, the JSON ``solver``).
    verification, boundary, outcome
        The verification, the one-parameter search, the IPOPT outcome (each where there is one).
    source
        Where the design comes from, in words (``IPOPT``, ``bracketing``, ``start (spec)``).
    reason
        Why there is no design (bracketing found no feasible value).
    feasible_starts
        ``[(label, x)]``: the starts that met the constraints in this model (candidates of the driver).
    repaired
        The warm start of a continued stage moved along its ray, as a stage of its own.
    """

    model: str
    method: str | None
    x: np.ndarray | None
    spec: object | None
    converged: bool
    verified: bool
    solver: SolveRecord
    verification: object | None = None
    boundary: Boundary | None = None
    outcome: object | None = None
    source: str = ""
    reason: str = ""
    feasible_starts: list = field(default_factory=list)
    repaired: Stage | None = None


def choose_formulation(requested: str, states: int, model: str = "simplified", variables: int = 1) -> str:
    """``lmi``, ``spectral`` or ``ssa``: as requested, or for ``auto`` by measurement.

    - simplified model, at most :data:`LMI_MAX_STATES` reduced states: ``lmi`` (the certificates are
      smooth where modes coalesce and as fast as anything at that size);
    - simplified model, larger: ``spectral`` (per-mode rows: 0.01-0.6 s of IPOPT up to 29 states,
      about 1 s of IPOPT for 1000 units in 10 classes), and when its IPOPT does not converge, the design
      is solved again with ``ssa`` (:func:`nlp_stage`): the per-mode rows stall where nearly identical
      units put their modes on the floor together (per-DG min-Z of 10 and 20 DGs, benchmarks/
      bench_design_scale.py), the smoothed spectral abscissa of :mod:`.ssa` is smooth there;
    - several design variables and at least :data:`SSA_MIN_STATES` reduced states: ``ssa`` directly
      (per-DG min-Z of 20 and 50 DGs: the per-mode rows did not converge in any run, and their try
      cost 45 s of the 225 s at 50 DGs);
    - a network model (below that): ``spectral`` (measured on the paper microgrid, 5 reduced states with
      network-static: the LMI NLP stops at IPOPT's iteration limit after 24 s, the spectral one solves
      in 9 iterations, 0.03 s), with the same ``ssa`` fallback when its IPOPT does not converge.
    """
    if requested not in ("auto", "lmi", "spectral", "ssa", "modal"):
        raise SpecError([("design.formulation",
                          f"unknown formulation {requested!r} (auto, lmi, spectral, ssa or modal)")])
    if requested != "auto":
        return requested
    if variables > 1 and states >= SSA_MIN_STATES:
        return "ssa"
    if model != "simplified":
        return "spectral"
    return "lmi" if states <= LMI_MAX_STATES else "spectral"


def eq_label(out_methods: dict[str, str], model: str) -> str:
    """The equilibrium method of an NLP answer as ``solver["equilibrium"]`` names it."""
    eq = "exact" if "exact" in out_methods.values() else (next(iter(out_methods.values()), "") or "")
    if not eq and model != "simplified":
        eq = "power-flow"          # the network models' equilibrium is the islanded droop power flow
    return eq


def damping_rule_of(spec, model: str, form: str) -> str:
    """Which modes the NLP's damping rows cover (``solver["damping_rule"]``), in words.

    ``spectral`` and ``ssa`` express ``constraints.damping_modes: droop`` (the droop modes by participation,
    :func:`lvmg_design.nlp._droop_mask`); the ``lmi`` sector certificate is one matrix inequality on the
    whole ``A_r`` and cannot select modes, so it holds every mode to the floor: conservative, and the
    verification (which applies the rule) decides. The simplified model has droop states only.
    """
    c = spec.constraints
    if c.min_damping_ratio <= 0:
        return "no damping floor"
    if c.damping_modes == "all" or model == "simplified":
        return "every mode"
    if form == "lmi":
        return ("every mode: the lmi certificate cannot select the droop modes of constraints.damping_modes: "
                "droop (conservative; the verification applies the rule)")
    return "droop modes by participation (constraints.damping_modes: droop)"


@dataclass
class Problem:
    """What one design run is about: the spec, its variables and the options of the command (one object
    instead of ``equilibrium``, ``sdp``, ``ipopt`` and ``formulation`` threaded through every stage).

    Attributes
    ----------
    spec, command, par
        The spec, ``min-Z`` or ``max-droop``, the :class:`lvmg_design.design.nlp.Parametrisation`.
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (None: ``spec.analysis.equilibrium``), decided per model by
        :meth:`evaluator`.
    sdp
        Also confirm every verification by the SDP certificate.
    ipopt
        Extra CasADi/IPOPT options.
    formulation
        ``auto`` | ``lmi`` | ``spectral`` | ``ssa`` | ``modal`` (None: ``design.formulation``).
    """

    spec: object
    command: str
    par: object
    equilibrium: str | None
    sdp: bool
    ipopt: dict | None
    formulation: str | None
    #: ``measure(x)``: the margins from another implementation of the same measure (the modal evaluator's
    #: common scale, :func:`lvmg_design.design.modal.common_scale_margin`), None: the exact margins
    measure: Callable | None = None
    #: ... in this model only (None: in every model the problem is evaluated in)
    measure_model: str | None = None

    @property
    def auto(self) -> bool:
        return (self.formulation or self.spec.design.formulation) == "auto"

    def evaluator(self, model: str) -> SpecEvaluator:
        return self.measured(SpecEvaluator.resolve(self.spec, self.par, model, self.equilibrium, self.sdp))

    def measured(self, ev: SpecEvaluator) -> SpecEvaluator:
        """``ev`` with this problem's measure where it applies to ``ev.model``, else the modal one where a modal
        design of the same spec exists (:func:`with_modal_measure`)."""
        if self.measure is not None and self.measure_model in (None, ev.model):
            return MeasuredEvaluator(ev, self.measure)
        return with_modal_measure(ev)


def with_modal_measure(ev: SpecEvaluator) -> SpecEvaluator:
    """``ev``, or where a modal design of this very spec and parametrisation was made in ``ev.model``, the same
    evaluator measuring on the modal evaluator's operating points (:class:`MeasuredEvaluator`)."""
    fast = modal.evaluator_for(ev.spec, ev.model, ev.par)
    return ev if fast is None else MeasuredEvaluator(ev, fast.margin, fast.worst)



# -- one parameter ----------------------------------------------------------------------------


def one_parameter_stage(p: Problem, model: str, start: float, step: float | None = None,
                        needed: Callable[[float], bool] | None = None) -> Stage:
    """Bracketing of the one design parameter in ``model`` (common scale, proportional droop); ``step``: the
    geometric step of the bracket search from ``start`` (default :data:`lvmg_design.design.search.STEP`; a
    small one where ``start`` is known to lie near the boundary). ``needed(value)``: whether the bracketed
    answer must be verified (a comparison whose outcome that answer, retreated or not, cannot change skips
    the retreat and its verifications: the stage is then not ``verified``, its ``x`` the feasible end of the
    bracket)."""
    name, lo, hi, above = p.par.one_parameter
    ev = p.evaluator(model)
    b = boundary(ev.scalar(), float(start), lo, hi, better_down=above, target=TARGET_MARGIN,
                 **({} if step is None else {"step": step}))
    solver = SolveRecord(name="bracketing", method="brentq on the smallest relative constraint margin",
                         parameter=name, evaluations=b.evaluations, seconds=b.seconds, start=float(start),
                         return_status="boundary located" if b.value is not None else "no feasible value",
                         iterations=b.evaluations, variables=1, constraints=0, formulation="bracketing")
    if b.value is None:
        return Stage(model, ev.method, np.array([b.best]), ev.spec_at([b.best]), False, False,
                     solver, boundary=b, source="bracketing", reason=b.note)
    rel = 0.0 if b.root is None else abs(b.value - b.root) / abs(b.root)
    br = BracketResult(answer=b.value, root=None if b.at_bound else b.root, at_bound=b.at_bound,
                       relative_difference=rel, tolerance=1e-6, seconds=b.seconds, evaluations=b.evaluations,
                       note=b.note or "the answer is the feasible end of the brentq bracket", agrees=True)
    if needed is not None and not needed(b.value):
        return Stage(model, ev.method, np.array([b.value]), ev.spec_at([b.value]), True, False, solver, boundary=b,
                     source="bracketing")
    # round-off at the boundary: step to the feasible side
    r = retreat(lambda t: np.array([min(max(b.value * (1 + t) if above else b.value * (1 - t), lo), hi)]),
                lambda x: ev.verify(x, bracket=br))
    solver.retreat = r.step
    return Stage(model, ev.method, r.x, ev.spec_at(r.x), True, r.passed, solver, verification=r.verification,
                 boundary=b, source="bracketing")


# -- the NLP ----------------------------------------------------------------------------------


class _Clock:
    """One wall-time budget for a whole stage (``ipopt.max_wall_time``, None: no budget)."""

    def __init__(self, ipopt: dict | None):
        self.t0 = time.perf_counter()
        self.wall = (ipopt or {}).get("ipopt.max_wall_time")

    def left(self, opts: dict | None) -> dict:
        """``opts`` with ``max_wall_time`` cut to what is left of the budget."""
        if self.wall is None:
            return dict(opts or {})
        return {**(opts or {}), "ipopt.max_wall_time": max(1.0, float(self.wall) - self.elapsed())}

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


def _stage_model(spec, par, model: str, method, formulation: str | None):
    """``(model object, reduced states, formulation)`` of an NLP stage."""
    mdl = build_model(spec, model, method)       # classes: the class model (one variable, 3 states per class)
    if not hasattr(mdl, "symbolic"):
        raise SpecError([("analysis.model", f"model {model!r} has no symbolic linearisation; "
                          "the design commands need one (use --model simplified)")])
    if (formulation or spec.design.formulation) == "modal":      # no symbolic linearisation at fleet scale
        return mdl, modal.state_count(spec, mdl), "modal"
    states = max(mdl.symbolic(sc, par.params).A_r.shape[0] for sc in spec.scenarios)
    return mdl, states, choose_formulation(formulation or spec.design.formulation, states, mdl.name, par.x.numel())


def _starts(ev: SpecEvaluator, start, form: str) -> tuple[list, list]:
    """``(feasible starts [(label, x, margin)], IPOPT attempts [(label, x, extra options)])``."""
    par = ev.par
    scored = [(label, x0, ev.margin(x0)) for label, x0 in ([start] if start is not None else []) + list(par.starts)]
    feasible = [s for s in scored if s[2] >= 0]
    if form == "ssa":
        feasible = with_line_start(ev.spec, par, feasible, ev.model, ev.method)
    attempts = [(lbl, x0_, None) for lbl, x0_, _m in feasible]
    if not attempts:
        lbl, x0_, _m = max(scored, key=lambda s: s[2])
        attempts = [(lbl, x0_, None)]
    attempts.append((attempts[0][0], attempts[0][1], {"ipopt.mu_strategy": "monotone"}))
    return feasible, attempts[:2] if feasible else attempts[:1]


def _solve(ev: SpecEvaluator, mdl, form: str, auto: bool, feasible: list, attempts: list, ipopt, clock: _Clock):
    """IPOPT from the attempts, with the fallbacks of the module docstring (step 3).

    Returns ``(outcome, start label, start x, formulation, feasible starts, notes for the solver record)``.
    """
    spec, par = ev.spec, ev.par
    for label, x0, opts in attempts:  # noqa: B007  (the last attempt's label is the start's)
        if form in ("spectral", "ssa", "modal") and opts:
            continue           # the monotone-barrier retry is for the certificate equalities
        # under auto the per-mode rows get one short try before the smoothed abscissa takes over (where they
        # stall, they stall for every start: measured 500 iterations at 50 DGs, then 500 more from the next)
        first = {"ipopt.max_iter": AUTO_SPECTRAL_MAX_ITER} if auto and form == "spectral" and par.x.numel() > 1 else {}
        # a modal answer is verified by the design itself (its gate): with this stage's verification, cached, so
        # that _verify_answer finds it (measured 9.4 s a verification at 100 DGs)
        out = nlp.solve(spec, mdl, par, x0, ipopt={**first, **(opts or {}), **clock.left(ipopt)}, formulation=form,
                        **({"verify": ev.verify} if form == "modal" else {}))
        if out.success or first:
            break
    notes = SolveRecord()
    stopped = None
    if not out.success and form == "spectral" and auto:
        # the per-mode rows stall where modes coalesce (see choose_formulation): the smoothed abscissa
        notes.fallback_from = f"spectral: {out.return_status}"
        stopped, form = (out, label, x0), "ssa"
        feasible = with_line_start(spec, par, feasible, ev.model, ev.method)
        label, x0 = (feasible[0][0], feasible[0][1]) if feasible else (label, x0)
        out = nlp.solve(spec, mdl, par, x0, ipopt=clock.left(ipopt), formulation=form)
    if not out.success and (ipopt or {}).get("ipopt.max_iter") is None and form != "modal":
        # (the modal SQP keeps its best verified-feasible point itself: a restart would repeat its budget)
        # IPOPT stopped (restoration failure, iteration limit): once more from its last iterate when that
        # meets the constraints (a fresh barrier from a feasible point; measured on a 10-DG fleet: stopped
        # with Infeasible_Problem_Detected after 345 iterations, then converged from the stopped iterate)
        x_last = ev.clipped(out.x)
        if ev.feasible(x_last):
            out2 = nlp.solve(spec, mdl, par, x_last, ipopt=clock.left(ipopt), formulation=form)
            notes.first_attempt = out.return_status
            if out2.success or ev.feasible(ev.clipped(out2.x)):
                out, x0, label = out2, x_last, f"{label}, restarted from the stopped iterate"
    if stopped is not None and not out.success:
        # neither converged: keep the better verified iterate (measured on the 5-DG bus, per-DG max-droop in
        # network-dynamic: the stopped spectral iterate meets the constraints with mean factor 1.06, the
        # ssa one, from a fast-state split fixed at the start, ends unstable)
        f_obj = objective_of(par)
        x_sp, x_ss = ev.clipped(stopped[0].x), ev.clipped(out.x)
        if ev.feasible(x_sp) and (f_obj(x_sp) < f_obj(x_ss) or not ev.feasible(x_ss)):
            notes.kept_over = f"ssa: {out.return_status}"
            (out, label, x0), form = stopped, "spectral"
    return out, label, x0, form, feasible, notes


def _verify_answer(ev: SpecEvaluator, out, x0, feasible: bool, solver: SolveRecord):
    """The answer verified (step 4): ``(x, designed spec, verification, verified)``."""
    par = ev.par
    x = ev.clipped(out.x)

    def check(xt):
        br = None
        if par.one_parameter is not None:     # an NLP answer of one parameter: brentq confirms it
            _n, lo, hi, above = par.one_parameter
            br = bracket(ev.scalar(), float(xt[0]), lo, hi, above)
        return ev.verify(xt, bracket=br)

    # retreat towards a verified feasible start if round-off leaves the answer a hair outside
    r = retreat(lambda t: x + t * (x0 - x) if feasible else x, check, once=not feasible)
    if r.passed:
        solver.retreat = r.step
        return r.x, ev.spec_at(r.x), r.verification, True
    if feasible and not out.success and par.one_parameter is None:
        # a stopped iterate outside the constraints: moved back along its ray onto the boundary (repair), a
        # candidate when it verifies (the best verified design is chosen by the driver among the candidates)
        x_rep = repair(ev, x)
        if x_rep is not None:
            v_rep = verified_or_none(ev.verify, x_rep)
            f = objective_of(par)
            if v_rep is not None and v_rep.passed and f(x_rep) < f(x0):
                solver.repaired = "the stopped iterate moved along its ray onto the boundary"
                return x_rep, ev.spec_at(x_rep), v_rep, True
    return x, ev.spec_at(r.x), r.verification, False


def nlp_stage(p: Problem, model: str, start=None, polish: bool = True) -> Stage:
    """IPOPT in ``model`` from the first feasible start (or ``start``, the previous stage's answer).

    In a network model the stage has a wall-time budget of :data:`NETWORK_NLP_WALL_SECONDS` unless the
    caller sets ``ipopt.max_wall_time``: past it the best verified design is returned (``feasible``). The
    modal formulation's budget is :data:`MODAL_MAX_POINTS` design points instead (unless the caller sets a
    wall time), so that its answer does not depend on the load of the machine.
    The steps are those of the module docstring.
    """
    spec, par, ipopt = p.spec, p.par, p.ipopt
    ev = p.evaluator(model)
    mdl, states, form = _stage_model(spec, par, model, ev.method, p.formulation)
    if model != "simplified" and not (ipopt or {}).get("ipopt.max_wall_time"):
        budget = ({"modal.max_points": MODAL_MAX_POINTS} if form == "modal"
                  else {"ipopt.max_wall_time": NETWORK_NLP_WALL_SECONDS})
        ipopt = {**(ipopt or {}), **budget}
    feasible, attempts = _starts(ev, start, form)
    clock = _Clock(ipopt)
    out, label, x0, form, feasible, notes = _solve(ev, mdl, form, p.auto, feasible, attempts, ipopt, clock)
    if form == "modal" and not isinstance(ev, MeasuredEvaluator):
        # the polish's margins on the modal design's own operating points (the verification stays independent;
        # measured at 50 DGs: a fresh analyze per polish point, 1.5 s each, was 126 s of a 307 s design)
        ev = with_modal_measure(ev)
    solver = SolveRecord(name="ipopt", formulation=form, states=states, return_status=out.return_status,
                         iterations=out.iterations, seconds=out.seconds, build_seconds=out.build_seconds,
                         variables=out.variables, constraints=out.constraints, start=label,
                         feasible_start=bool(feasible), damping_rule=damping_rule_of(spec, mdl.name, form),
                         first_attempt=notes.first_attempt, fallback_from=notes.fallback_from,
                         kept_over=notes.kept_over, subproblems=out.subproblems)
    x, designed, ver, verified = _verify_answer(ev, out, x0, bool(feasible), solver)
    if verified and polish and (form == "ssa" or not out.success) and par.one_parameter is None:
        # the polish may take as long as the NLP stage did, callbacks included (IPOPT's own seconds leave out
        # the ssa callbacks: 1.5 s of 120 s measured at 40 DGs in network-dynamic, and 20 s moved 4 of 40 DGs)
        x, designed, ver = polish_stage(ev, x, designed, ver, solver, max(out.seconds, clock.elapsed()))
    stage = Stage(model, ev.method, x, designed, out.success, verified, solver, verification=ver, outcome=out,
                  source="IPOPT")
    solver.equilibrium = eq_label(out.methods, mdl.name)
    solver.wall_seconds = clock.elapsed()      # IPOPT with its callbacks, and the polish
    stage.feasible_starts = [(lbl, x0_) for lbl, x0_, _m in feasible]
    return stage


# -- polish and repair ------------------------------------------------------------------------


def polish_stage(ev: SpecEvaluator, x, designed, ver, solver: SolveRecord, ipopt_seconds: float):
    """An ``ssa`` answer moved onto the exact boundary (:func:`lvmg_design.design.polish.polish`), verified.

    The smoothed abscissa is conservative, so its answer sits inside the exact feasible set; the polish
    closes the gap on the exact margins. The polished design replaces the ``ssa`` answer only when the
    verification passes (else a retreat along the polished design's ray, as long as its objective stays
    better than the ``ssa`` answer's); the summary goes into ``solver.polish``.
    """
    from .polish import polish

    par = ev.par
    budget = max(POLISH_MIN_SECONDS, float(ipopt_seconds or 0.0))
    x_p, info = polish(ev, x, POLISH_TARGET, budget)
    f = objective_of(par)
    info.objective_before, info.objective_after, info.accepted = f(x), f(x_p), False
    if np.array_equal(x_p, x) and solver.polish is not None:
        return x, designed, ver                  # polished before and still where it was: keep that summary
    if not np.array_equal(x_p, x):
        # round-off at the boundary: retreat along the polished design's own ray (a uniform margin gain)
        r = retreat(lambda t: ev.clipped(x_p * (1 + t) if par.better_down else x_p * (1 - t)), ev.verify,
                    stop=lambda xt: f(xt) > f(x))
        if r.passed:
            info.accepted, info.retreat, info.objective_after = True, r.step, f(r.x)
            x, designed, ver = r.x, ev.spec_at(r.x), r.verification
    solver.polish = info
    return x, designed, ver


def coordinate_stage(ev: SpecEvaluator, st: Stage, opt, budget_seconds: float):
    """The per-DG polish of a verified design whose 1 % evidence does not hold (:func:`lvmg_design.design.polish.
    coordinate_polish`); returns the evidence of the design kept, which is ``st`` updated in place.

    In at most :data:`COORDINATE_ROUNDS` rounds within ``budget_seconds``: every DG whose 1 % step still meets the
    constraints (``opt.loose()``) is moved alone onto its own boundary (margin :data:`POLISH_TARGET`, on
    ``ev.margin``: the modal evaluator's operating points where the modal formulation made the design); the
    result is verified (:func:`lvmg_design.certify.verify` through ``ev.verify``), retreating the moved DGs' own
    coordinates by the round-off steps of :func:`lvmg_design.design.search.retreat` where it fails, and kept
    only when it verifies and its objective is better; then the evidence again. The status rule is the
    caller's and unchanged: the evidence returned decides it.
    """
    from .evidence import optimality
    from .polish import coordinate_polish, group_indices
    from .records import CoordinateSummary

    t0 = time.perf_counter()
    deadline = t0 + budget_seconds
    par, f = ev.par, objective_of(ev.par)
    info = CoordinateSummary(objective_before=f(st.x))
    stuck: set = set()
    for _round in range(COORDINATE_ROUNDS):
        # a DG its own search did not move, or left loose (weak), is not searched again (measured on the 50-DG
        # bus min-Z in the simplified model: 35 loose DGs whose 1 % steps move the margin by < 1e-6, the target)
        todo = [g for g in opt.loose() if g not in stuck]
        if not todo:
            break
        if time.perf_counter() > deadline:
            info.budget_exhausted = True
            break
        info.rounds += 1
        x_c, moved, weak, n, late = coordinate_polish(ev, st.x, todo, POLISH_TARGET, deadline)
        info.evaluations, info.budget_exhausted = info.evaluations + n, late
        stuck.update(set(todo) - set(moved), weak)
        if not moved:
            break
        idx = np.concatenate([group_indices(par, x_c.size, g) for g in moved])
        x_prev = np.asarray(st.x, float)

        def point(t, x_c=x_c, idx=idx):
            xt = x_c.copy()
            xt[idx] = x_c[idx] * (1 + t) if par.better_down else x_c[idx] * (1 - t)
            return ev.clipped(xt)

        r = retreat(point, ev.verify, stop=lambda xt, x_prev=x_prev: f(xt) >= f(x_prev))
        if not r.passed:
            info.note = f"round {info.rounds}: the moved design did not verify (retreat up to {r.step:g})"
            break
        st.x, st.spec, st.verification = r.x, ev.spec_at(r.x), r.verification
        info.moved += moved
        info.retreat = max(info.retreat, r.step)
        opt = optimality(ev, st)
    info.loose, info.objective_after, info.seconds = opt.loose(), f(st.x), time.perf_counter() - t0
    st.solver.coordinate_polish = info
    return opt


def repair(ev: SpecEvaluator, x) -> np.ndarray | None:
    """A design along the ray ``f·x`` that meets the constraints (``f ≥ 1`` for min-Z, ``f ≤ 1`` for
    max-droop, the smallest such move, by :func:`lvmg_design.design.search.boundary`): the continuation's
    verified start."""
    par = ev.par
    x = np.asarray(x, float)
    pos = x > 0
    if not np.any(pos):
        return None
    lo_f = max(float(np.max(par.lbx[pos] / x[pos])), 1e-9)
    hi_f = float(np.min(par.ubx[pos] / x[pos]))
    if lo_f > hi_f:
        return None
    b = boundary(ev.along(x), 1.0, lo_f, hi_f, better_down=par.better_down, target=TARGET_MARGIN)
    return None if b.value is None else ev.clipped(x * b.value)
