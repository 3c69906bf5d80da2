"""The per-DG robust NLP (issue 15 point 1): the scenario set as parameter scenarios of one NLP.

The points of the scenario set ``S`` become parameter scenarios of ONE NLP of :mod:`..nlp` with
the shared decision variables of the per-DG problem (every spec scenario of every point,
:func:`scenario_case`: a tolerance on a designed field is a fixed multiplier on its decision
variable, ``Z_eff,i = Z_i·(1 + t·u_i)``; every other toleranced field enters that scenario's own
spec and model). Loop (Blankenship & Falk): solve (warm-started from the ray answer, then from the
last candidate), check every scenario with exact eigenvalues, search the box for the candidate's
worst point (:func:`.box.worst_case`), add it, until no violation (robust) or
:data:`NLP_ITERATIONS`. :func:`run_per_dg` certifies the answer and decides whether it replaces
the ray answer (:class:`.block.NlpBlock`).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ...errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from ...spec import Spec
from ..records import Message, status_message
from .block import NlpBlock, NlpRun
from .box import RobustSearch, apply_factor, make_box, worst_case
from .certificate import NLP_ITERATIONS, certify

#: the NLP answer replaces the ray answer only when better by more than this (relative, in the NLP objective
#: normalised to the ray answer: the spectral rows stop ~1e-8 inside the boundary, brentq ~1e-9)
BETTER_THAN_RAY = 1e-6
#: IPOPT wall time per robust NLP solve (``ipopt.max_wall_time``, unless the caller sets it): the NLP improves a
#: robust answer that exists already, it must not cost more than the certificate (~30 s with a network model)
NLP_WALL_SECONDS = 60.0
#: a toleranced coupling field of a DG, and the NLP parameter it acts on (``params`` of the parametrisation)
_PARAM_OF = {"coupling.Z": "Z", "coupling.theta": "theta", "m": "m", "n": "n"}


def scenario_case(spec: Spec, par, fields: list, u: np.ndarray, model: str, method: str | None, tag: str):
    """One parameter scenario of the robust NLP: the tolerance point ``u ∈ [−1, 1]^p`` of the box.

    Every toleranced field ``j`` is multiplied by ``1 + t_j·u_j``: a field the NLP sets through its
    parameters (``par.params``: the couplings ``Z, θ`` for min-Z, the droops ``m, n`` for max-droop)
    as a fixed multiplier on that parameter expression (``Z_eff,i = Z_i(x)·(1 + t·u_i)``, so a
    designed field keeps its decision variable; ``R``/``X``/``L`` of such a coupling through
    ``R = Z cos θ``, ``X = Z sin θ``), every other field (loads, lines, the droops of min-Z …)
    in the scenario's own spec and model. Returns ``(spec_u, model_u, params_u, tag)`` for
    :func:`..nlp.solve`'s ``cases``.
    """
    import casadi as ca

    from ...models import build_model
    from ..parametrisation import units as units_of

    units = units_of(spec)
    params = {k: [ca.SX(v)[j] for j in range(ca.SX(v).numel())] for k, v in par.params.items()}
    sp = spec
    for v, t, ui in zip(fields, [f.tolerance for f in fields], u, strict=True):
        f = 1.0 + t * float(ui)
        if f == 1.0:
            continue
        js = [j for j, i in enumerate(units) if i == v.index] if v.kind == "dg" else []
        key = _PARAM_OF.get(v.field)
        if v.kind == "dg" and key is not None and key in params:
            for j in js:
                params[key][j] = params[key][j] * f
        elif v.kind == "dg" and v.field in ("coupling.R", "coupling.X", "coupling.L") and "Z" in params:
            for j in js:
                Z, th = params["Z"][j], params["theta"][j]
                R, X = Z * ca.cos(th), Z * ca.sin(th)
                R, X = (R * f, X) if v.field == "coupling.R" else (R, X * f)
                params["Z"][j], params["theta"][j] = ca.sqrt(R ** 2 + X ** 2), ca.atan2(X, R)
        else:
            sp = sp.scale(v.path, f)
    return sp, build_model(sp, model, method), {k: ca.vertcat(*vals) for k, vals in params.items()}, tag


@dataclasses.dataclass
class NlpSearch:
    """Outcome of the per-DG robust NLP loop (the scenario set, its last NLP, the worst point)."""

    x: np.ndarray | None              # design variables of the last robust-checked candidate
    spec: Spec | None                 # the candidate design
    robust: bool                      # the last worst-case search found no violation
    converged: bool                   # the last NLP converged (IPOPT success)
    iterations: int
    scenarios: np.ndarray             # (|S|, p) points of u
    worst_u: np.ndarray
    worst_margin: float
    history: list                     # per iteration: objective, worst margin, scenarios, IPOPT status
    formulation: str = ""
    objective: float | None = None    # NLP objective (normalised: 1 = the ray answer for min-Z)
    ray_objective: float | None = None
    scenario_margin: float | None = None    # smallest exact margin over the scenario set
    evaluations: int = 0
    seconds: float = 0.0
    note: str = ""
    outcome: object | None = None     # the last NLP's :class:`..nlp.NlpOutcome`
    par: object | None = None         # the parametrisation (of the spec's per-DG problem)


def parametrisation(spec: Spec, command: str):
    """The per-DG parametrisation of ``command`` on ``spec`` (:mod:`..problems`)."""
    from ..parametrisation import max_droop_parametrisation, min_z_parametrisation

    return min_z_parametrisation(spec) if command == "min-Z" else max_droop_parametrisation(spec)


def design_variables(spec: Spec, command: str, designed: Spec) -> np.ndarray:
    """The per-DG design variables of ``spec``'s parametrisation that give ``designed`` (inverse of ``apply``)."""
    from ..parametrisation import droop_profile

    w_n = spec.system.nominal_frequency
    if command == "min-Z":
        cfg = spec.design.min_Z
        names = cfg.vary if cfg.vary is not None else spec.dg_names
        idx = [spec.dg_names.index(nm) for nm in names]
        z0 = np.array([abs(spec.dgs[i].coupling.impedance(w_n)) for i in idx])
        z = np.array([designed.dgs[i].coupling.impedance(w_n) for i in idx])
        return np.abs(z) / z0 if cfg.keep == "angle" else np.concatenate([z.real / z0, z.imag / z0])
    m0, n0 = droop_profile(spec)
    base = {"m": m0, "n": n0}
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    return np.array([getattr(designed.dgs[i], g) / base[g][i] for g in which for i in range(len(spec.dgs))])


@dataclasses.dataclass
class _NlpProblem:
    """What every iteration of the robust NLP loop shares."""

    ray_spec: Spec
    command: str
    model: str
    method: str | None
    par: object
    fields: list
    objective: object                 # x -> the NLP objective (float)
    x_ray: np.ndarray
    requested: str                    # the formulation asked for (auto | lmi | spectral | ssa)
    form: str                         # the formulation in use (auto may switch spectral -> ssa)
    ipopt: dict


def _nlp_problem(ray_spec: Spec, command: str, model: str, method: str | None, formulation: str | None,
                 ipopt: dict | None, problem: Spec) -> _NlpProblem:
    import casadi as ca

    from ...study import varied_fields
    from ..stages import choose_formulation

    par = parametrisation(problem, command)
    fields = varied_fields(ray_spec)
    f_obj = ca.Function("objective", [par.x], [par.objective])

    def objective(xv):
        return float(f_obj(np.asarray(xv, float)))

    x_ray = np.clip(design_variables(problem, command, ray_spec), par.lbx, par.ubx)
    nominal_mdl = scenario_case(ray_spec, par, fields, np.zeros(len(fields)), model, method, "")[1]
    states = max(nominal_mdl.symbolic(sc, par.params).A_r.shape[0] for sc in ray_spec.scenarios)
    requested = formulation or ray_spec.design.formulation
    # auto: the per-mode spectral rows (ssa where they stall), never the LMI certificates: measured on the
    # per-DG tolerance example (simplified, 5 parameter scenarios x 2 spec scenarios) the LMI NLP stopped at
    # IPOPT's 3000-iteration limit after 82 s, the spectral one converged in 9 iterations, 0.15 s
    form = choose_formulation(requested, states, "network" if requested == "auto" else nominal_mdl.name,
                              par.x.numel())
    return _NlpProblem(ray_spec, command, model, method, par, fields, objective, x_ray, requested, form,
                       {"ipopt.max_wall_time": NLP_WALL_SECONDS, **(ipopt or {})})


def _solve(pb: _NlpProblem, S: list[np.ndarray], x: np.ndarray):
    """One NLP over the scenario set ``S`` from ``x`` (auto: spectral, then ssa where it stalls)."""
    from .. import nlp
    from ..stages import AUTO_SPECTRAL_MAX_ITER

    cases = [scenario_case(pb.ray_spec, pb.par, pb.fields, u, pb.model, pb.method, "" if k == 0 else f" @ point {k}")
             for k, u in enumerate(S)]
    auto = pb.requested == "auto"
    first = ({"ipopt.max_iter": AUTO_SPECTRAL_MAX_ITER}
             if pb.form == "spectral" and auto and pb.par.x.numel() > 1 else {})
    res = nlp.solve(pb.ray_spec, cases[0][1], pb.par, x, ipopt={**first, **pb.ipopt}, formulation=pb.form,
                    cases=cases)
    if not res.success and pb.form == "spectral" and auto:
        pb.form = "ssa"           # the per-mode rows stall where modes coalesce (as the stages of :mod:`..stages`)
        res = nlp.solve(pb.ray_spec, cases[0][1], pb.par, x, ipopt=pb.ipopt, formulation=pb.form, cases=cases)
    return res


@dataclasses.dataclass
class _ScenarioCheck:
    """A candidate checked on the scenario set: ``passed`` when every scenario holds exactly."""

    spec: Spec
    box: object
    margin: float                     # smallest exact relative margin over the scenario set

    @property
    def passed(self) -> bool:
        return self.margin >= 0.0


def _retreat(pb: _NlpProblem, S: list[np.ndarray], xc: np.ndarray):
    """The NLP answer, retreated toward the ray answer (:func:`..search.retreat`, its steps
    :data:`..search.RETREAT_STEPS`) until every scenario holds exactly (the ray answer does).

    Returns ``(x, design, box, smallest margin over S)``; the margin is negative when no step holds.
    """
    from ..search import retreat

    def check(xt) -> _ScenarioCheck:
        cand = pb.par.apply(pb.ray_spec, xt)
        box = make_box(cand, pb.command, pb.model, pb.method)
        return _ScenarioCheck(cand, box, float(np.min(box.margins(np.vstack(S), 1.0))))

    r = retreat(lambda t: xc + t * (pb.x_ray - xc), check)
    return r.x, r.verification.spec, r.verification.box, r.verification.margin


def robust_nlp(ray_spec: Spec, command: str, model: str, method: str | None, scenarios: np.ndarray,
               formulation: str | None = None, ipopt: dict | None = None,
               iterations: int | None = None, problem: Spec | None = None) -> NlpSearch:
    """Per-DG robust design: one NLP over the tolerance points ``scenarios`` with shared decision variables.

    The variables are those of the per-DG problem (:func:`..problems.min_z_parametrisation` /
    :func:`..problems.max_droop_parametrisation`) on ``ray_spec``, the warm start: the robust ray answer
    (it meets the constraints at every point of the box), or the nominal design where the ray finds no
    robust factor (e.g. a droop already on its bound: the ray cannot lower it, the per-DG NLP can move
    the others). Loop (Blankenship & Falk): solve the NLP with every point of ``S`` as a parameter
    scenario (:func:`scenario_case`) in ``model``; check every scenario with exact eigenvalues (the
    study evaluator; a hair outside: retreat toward the ray answer, :func:`..search.retreat`); search the box
    for the worst point of the candidate (:func:`.box.worst_case`); a violated worst point joins ``S``
    and the NLP is solved again from the candidate; no violation: robust. The cap
    :data:`NLP_ITERATIONS` ends it without a robust claim.

    ``problem``: the spec whose per-DG problem is solved (its variables, bounds and objective: ``ΣZ/ΣZ⁰``,
    minus the mean droop factor against its gains); default ``ray_spec``.
    """
    t0 = time.perf_counter()
    iterations = NLP_ITERATIONS if iterations is None else iterations
    pb = _nlp_problem(ray_spec, command, model, method, formulation, ipopt, ray_spec if problem is None else problem)
    S = [np.asarray(r, float) for r in np.atleast_2d(scenarios)]
    out = NlpSearch(None, None, False, False, 0, np.vstack(S), np.zeros(len(pb.fields)), -math.inf, [],
                    ray_objective=pb.objective(pb.x_ray))
    x = pb.x_ray
    evaluations = 0
    for it in range(1, iterations + 1):
        try:
            res = _solve(pb, S, x)
        except (InfeasibleOperatingPoint, SolverFailure, RuntimeError) as exc:
            out.note = f"the robust NLP could not be built or solved at iteration {it}: {exc}"
            break
        xc = np.clip(res.x, pb.par.lbx, pb.par.ubx)
        xt, cand, box, mS = _retreat(pb, S, xc)
        n_check = box.evaluations
        evaluations += n_check
        if mS < 0.0:
            out.history.append({"iteration": it, "objective": pb.objective(xc), "worst_margin": None,
                                "scenario_margin": mS, "scenarios": len(S), "ipopt": status_message(res)})
            out.note = Message(f"the robust NLP's answer at iteration {it} (", status_message(res), ") violates its "
                               f"own scenarios in {model} (smallest relative margin {mS:.3g})")
            break
        u_w, m_w = worst_case(box, 1.0, extra=np.vstack(S), seed=it)
        evaluations += box.evaluations - n_check
        out.history.append({"iteration": it, "objective": pb.objective(xt), "worst_margin": m_w,
                            "scenario_margin": mS, "scenarios": len(S), "ipopt": status_message(res),
                            "nlp_iterations": res.iterations, "nlp_seconds": res.seconds})
        out.x, out.spec, out.converged, out.iterations = xt, cand, bool(res.success), it
        out.outcome, out.par = res, pb.par
        out.worst_u, out.worst_margin, out.scenario_margin = u_w, m_w, mS
        out.objective, out.formulation = pb.objective(xt), pb.form
        if m_w >= 0.0:
            out.robust = True
            break
        S.append(np.asarray(u_w, float))
        x = xt
    else:
        out.note = f"the worst-case search still finds a violation after {iterations} robust NLPs"
    out.scenarios = np.vstack(S)
    out.evaluations, out.seconds = evaluations, time.perf_counter() - t0
    return out


def robust_optimality(spec: Spec, command: str, out: NlpSearch, model: str, method: str | None) -> dict:
    """Evidence that the robust NLP answer is a robust optimum, as :func:`..evidence.optimality` per DG.

    Per varied DG (its variables together) not at its bound: a step of ``OPTIMALITY_STEP`` toward a better
    objective on that DG alone must break a constraint somewhere in the box: at a point of the scenario
    set (exact eigenvalues), else at the worst point :func:`.box.worst_case` finds for the stepped design.
    """
    from ..evidence import OPTIMALITY_STEP, binding_multipliers, optimality_steps

    par, x = out.par, np.asarray(out.x, float)
    steps = []
    for grp, xs in optimality_steps(par, x):
        if xs is None:
            steps.append({"dg": grp, "at_bound": True, "breaks": None, "margin": None})
            continue
        box = make_box(par.apply(spec, xs), command, model, method)
        m = float(np.min(box.margins(out.scenarios, 1.0)))
        where = "scenario set"
        if m >= 0:
            m = worst_case(box, 1.0, extra=out.scenarios)[1]
            where = "worst-case search"
        steps.append({"dg": grp, "at_bound": False, "breaks": bool(m < 0), "where": where,
                      "margin": float(m) if math.isfinite(m) else None})
    res: dict = {"step": OPTIMALITY_STEP, "model": model, "steps": steps, "robust": True,
                 "holds": all(st["breaks"] is not False for st in steps)}
    mult = binding_multipliers(out.outcome)
    if mult is not None:
        res["multipliers"] = mult
    return res


def _certified(spec: Spec, ray_spec: Spec, command: str, vm: str, method: str | None, requested: int,
               formulation: str | None, ipopt: dict | None, out: NlpSearch) -> tuple[NlpSearch, dict | None, str]:
    """The certificate of the robust NLP's answer; a failing sample joins the scenarios once (as for the ray)."""
    cert, cert_note = None, ""
    for attempt in range(2):
        if not out.robust or out.spec is None:
            break
        cert, st, cert_note = certify(out.spec, vm, requested, method)
        if cert["failed"] == 0 or attempt == 1:
            break
        box = make_box(out.spec, command, vm, method)
        u_bad = (st.factors[st.worst][: box.p] - 1.0) / np.where(box.tol > 0, box.tol, 1.0)
        out = robust_nlp(ray_spec, command, vm, method, np.vstack([out.scenarios, u_bad]), formulation, ipopt,
                         problem=spec)
        cert = None
    return out, cert, cert_note


def _run_record(out: NlpSearch, command: str, ray_ok: bool, cert: dict | None, seconds: float) -> NlpRun:
    return NlpRun(
        status=("converged" if out.converged else "stopped") if out.robust else "not robust",
        formulation=out.formulation, iterations=out.iterations, scenario_count=int(len(out.scenarios)),
        objective=out.objective, ray_objective=out.ray_objective if ray_ok else None,
        objective_meaning="objective of the per-DG NLP: " + (
            "sum Z / sum Z of the spec's couplings" if command == "min-Z" else
            "minus the mean droop factor against the spec's gains"),
        worst_margin=out.worst_margin if math.isfinite(out.worst_margin) else None,
        scenario_margin=out.scenario_margin, evaluations=out.evaluations, seconds=seconds,
        loop_seconds=out.seconds, history=out.history,
        return_status=out.history[-1]["ipopt"] if out.history else None,
        certificate={k: cert[k] for k in ("samples", "probability", "failed")} if cert else None)


def run_per_dg(spec: Spec, base: Spec, command: str, vm: str, method: str | None, search: RobustSearch,
               requested: int, formulation: str | None,
               ipopt: dict | None) -> tuple[NlpSearch | None, NlpBlock, dict | None, str]:
    """The per-DG robust NLP from the robust ray answer, certified; the block says whether it is accepted.

    A failing certificate sample joins the scenarios once (as for the ray). Not accepted: the NLP did not
    end robust, the certificate fails, or its objective is not better than the ray answer's.
    """
    ray_ok = search.k is not None and search.robust
    ray_spec = apply_factor(base, command, search.k) if ray_ok else base
    block = NlpBlock(start="ray" if ray_ok else "nominal")
    if any(d.count > 1 for d in base.dgs):
        block.reason = "not built for class fleets (count > 1): the ray answer"
        return None, block, None, ""
    t0 = time.perf_counter()
    try:
        out = robust_nlp(ray_spec, command, vm, method, search.scenarios, formulation, ipopt, problem=spec)
    except (SpecError, InfeasibleOperatingPoint, SolverFailure) as exc:
        block.reason = f"the robust NLP failed: {exc}"
        return None, block, None, ""
    out, cert, cert_note = _certified(spec, ray_spec, command, vm, method, requested, formulation, ipopt, out)
    better = out.objective is not None and (not ray_ok or out.objective < out.ray_objective
                                            - BETTER_THAN_RAY * abs(out.ray_objective))
    block.run = _run_record(out, command, ray_ok, cert, time.perf_counter() - t0)
    block.status = block.run.status
    if not out.robust:
        block.reason = out.note or "the robust NLP did not end robust"
    elif cert is None or cert["failed"]:
        block.reason = "its certificate fails" + (f" {cert['failed']} of {cert['samples']} samples" if cert else "")
    elif not better:
        block.reason = (f"its objective {out.objective:.8g} is not better than the ray answer's "
                        f"{out.ray_objective:.8g}: the ray answer is kept")
    else:
        block.accepted = True
    return out, block, cert, cert_note
