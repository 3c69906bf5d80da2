"""Robust design over the tolerances box (issue 15, points 1-2).

A robust design meets ``spec.constraints`` at every point of the box
``Π_j [1 − t_j, 1 + t_j]`` of relative factors of the toleranced fields (``spec.tolerances``, the
box ``study`` samples), in every scenario. Method: the scenario approach with an adversarial
worst-case search (Calafiore & Campi's scenario programs, made exact on the box by a cutting-plane
loop in the manner of Blankenship & Falk's semi-infinite programming algorithm):

1. the nominal design (``min_z``/``max_droop`` as usual) fixes the direction of the design: its
   varied couplings (min-Z) or droop gains (max-droop) are multiplied by one factor ``k``; for the
   one-parameter problems (common scale, proportional droop) this ray *is* the problem (a robust
   optimum by bracketing), per DG it is the ray of the nominal per-DG answer (a feasible robust
   design, the start of the per-DG robust NLP below);
2. the scenario set ``S`` starts with the nominal point and the box vertices that matter (the worst
   vertices of the nominal design);
3. ``k`` is bracketed on ``g_S(k) = min_{u ∈ S} margin(k, u)`` (brentq, as the one-parameter
   problems, :func:`.problems.bracket_boundary`);
4. the box is searched for the worst relative margin of the candidate ``k_S``: every vertex (or
   the sign vertex and its neighbours when there are too many), a study draw, then L-BFGS-B over
   ``u ∈ [−1, 1]^p`` from the three worst of them with batched forward-difference gradients;
   every margin is the exact one (eigenvalues of the study's evaluator in the verification model);
5. a violated worst point joins ``S``, back to 3; no violation: robust. An iteration cap gives the
   status ``not-robust`` (exit 1), never a robust claim.

Per DG (min-Z with several varied couplings, max-droop without ``proportional``) the ray answer is
then improved by the **per-DG robust NLP** (:func:`robust_nlp`): the points of ``S`` become parameter
scenarios of ONE NLP of :mod:`.nlp` with the shared decision variables of the per-DG problem (every
spec scenario of every point, :func:`scenario_case`: a tolerance on a designed field is a fixed
multiplier on its decision variable, ``Z_eff,i = Z_i·(1 + t·u_i)``; every other toleranced field
enters that scenario's own spec and model). Loop: solve (warm-started from the ray answer, then from
the last candidate), check every scenario with exact eigenvalues, search the box for the candidate's
worst point (:func:`worst_case`), add it, until no violation (robust) or :data:`NLP_ITERATIONS`. Its
answer is taken only when robust, certified (1.0) and better than the ray answer; otherwise the ray
answer is returned, ``feasible`` with the reason. Where the ray finds no robust factor (a gain on its
bound), the NLP starts from the nominal design. Status ``solved`` needs the last NLP converged, every
scenario met, no violation found in the box and the certificate at 1.0.

The certificate (point 2) is a Monte Carlo ``study`` of the robust design (fixed seed) in the
verification model: ``design.certificate_samples`` samples where the simplified model is the
verification model, or as many as :data:`CERTIFICATE_SECONDS` allow at the rate a pilot study
measures (network models evaluate ~25-600 samples/s); the output says which. A failing
sample joins ``S`` as well; a design is called robust only with the certificate at 1.0.

The margin is :func:`lvmg_design.study._combine`'s smallest relative constraint margin (as ``check``,
including the damping rule of the network models).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np

from ..errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from ..spec import Spec
from .outcome import Evidence, decide_status

#: cap of the scenario loop (bracketing + worst-case search); hitting it gives ``not-robust``
ROBUST_ITERATIONS = 8
#: every vertex of the box is evaluated up to this many (simplified; network models: :data:`MAX_VERTICES_NETWORK`)
MAX_VERTICES = 1024
MAX_VERTICES_NETWORK = 64
#: study draw of the worst-case search (starts of the local searches)
DRAW = {"simplified": 500, "network": 20}
#: local searches per worst-case search, L-BFGS-B iterations per search
STARTS = 3
LOCAL_ITERATIONS = 25
#: L-BFGS-B function evaluations per local search (each one batch of ``p + 1`` exact margins)
LOCAL_EVALUATIONS = 2 * LOCAL_ITERATIONS
#: forward-difference step of the gradient in the normalised box coordinate ``u``
FD_STEP = 1e-5
#: seconds of network-model study the certificate may take at the measured rate
CERTIFICATE_SECONDS = 30.0
#: the certificate's seed (fixed: the same design, the same certificate)
CERTIFICATE_SEED = 1
#: a network-model certificate has at least this many samples (whatever the measured rate)
CERTIFICATE_MIN_NETWORK = 200


@dataclasses.dataclass
class Box:
    """The tolerances box of a base design plus the design factor ``k`` as extra study columns.

    ``problem`` is the study problem of ``base`` with one extra :class:`lvmg_design.study.Varied`
    column per designed field (tolerance 0), so that ``k`` enters as a factor and the network
    models' compiled functions are built once.
    """

    problem: object
    tol: np.ndarray                  # (p,) relative half-widths of the toleranced fields
    paths: tuple[str, ...]           # the toleranced fields (item paths)
    design_paths: tuple[str, ...]    # the designed fields (item paths)
    evaluations: int = 0
    seconds: float = 0.0

    @property
    def p(self) -> int:
        return int(self.tol.size)

    def factors(self, u: np.ndarray, k: float) -> np.ndarray:
        u = np.atleast_2d(np.asarray(u, float))
        return np.hstack([1.0 + u * self.tol, np.full((u.shape[0], len(self.design_paths)), float(k))])

    def margins(self, u: np.ndarray, k: float) -> np.ndarray:
        """Smallest relative constraint margin per row of ``u`` at design factor ``k`` (−inf: no operating point)."""
        from ..study import _combine, evaluate_batch

        t0 = time.perf_counter()
        f = self.factors(u, k)
        values = evaluate_batch(self.problem, f)
        self.evaluations += f.shape[0]
        self.seconds += time.perf_counter() - t0
        return _combine(self.problem, values)[1]

    @property
    def rate(self) -> float:
        """Samples per second measured so far."""
        return self.evaluations / self.seconds if self.seconds > 0 else math.inf


def design_paths(spec: Spec, command: str) -> tuple[str, ...]:
    """The fields the design factor ``k`` multiplies: varied couplings (min-Z) or droop gains (max-droop)."""
    from ..paths import join_path

    if command == "min-Z":
        names = spec.design.min_Z.vary if spec.design.min_Z.vary is not None else spec.dg_names
        return tuple(join_path(["dgs", nm, "coupling", "Z"]) for nm in names)
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    return tuple(join_path(["dgs", nm, g]) for g in which for nm in spec.dg_names)


def make_box(base: Spec, command: str, model: str, equilibrium: str | None) -> Box:
    """The :class:`Box` of the designed spec ``base`` in ``model``."""
    from ..paths import split_path
    from ..study import Varied, problem_of

    problem = problem_of(base, equilibrium, model)
    extra = []
    for path in design_paths(base, command):
        parts = split_path(path)
        i = base.dg_names.index(parts[1])
        (value,) = base.get(path)
        extra.append(Varied(path, "dg", i, ".".join(parts[2:]), 0.0, float(value)))
    problem = dataclasses.replace(problem, varied=tuple(problem.varied) + tuple(extra))
    p = len(problem.varied) - len(extra)
    tol = np.array([v.tolerance for v in problem.varied[:p]])
    return Box(problem, tol, tuple(v.path for v in problem.varied[:p]), tuple(v.path for v in extra))


def vertices(p: int, limit: int) -> np.ndarray | None:
    """Every vertex of ``[−1, 1]^p`` (``2^p × p``), or None above ``limit`` vertices."""
    if 2 ** p > limit:
        return None
    return np.array(list(itertools.product((-1.0, 1.0), repeat=p))) if p else np.zeros((1, 0))


def _corner_candidates(box: Box, k: float, limit: int) -> np.ndarray:
    """Vertices to try: all of them, or (too many) the sign vertex of the one-at-a-time effects,
    its one-flip neighbours and the axis points."""
    v = vertices(box.p, limit)
    if v is not None:
        return v
    axis = np.vstack([np.eye(box.p), -np.eye(box.p)])
    mg = box.margins(axis, k)
    sign = np.where(mg[: box.p] <= mg[box.p:], 1.0, -1.0)
    flips = np.tile(sign, (box.p, 1))
    flips[np.arange(box.p), np.arange(box.p)] *= -1.0
    return np.vstack([sign[None, :], flips, axis])


def worst_case(box: Box, k: float, extra: np.ndarray | None = None, seed: int = 0) -> tuple[np.ndarray, float]:
    """The worst point ``u ∈ [−1, 1]^p`` of the box for design factor ``k``, and its relative margin.

    Candidates (vertices, a uniform draw, ``extra`` points) are evaluated exactly; L-BFGS-B runs
    from the :data:`STARTS` worst with forward-difference gradients evaluated as one batch.
    """
    from scipy.optimize import minimize

    network = box.problem.model != "simplified" or box.problem.per_sample     # the slow paths
    limit = MAX_VERTICES_NETWORK if network else MAX_VERTICES
    rng = np.random.default_rng(seed)
    cands = [np.zeros((1, box.p)), _corner_candidates(box, k, limit),
             rng.uniform(-1.0, 1.0, size=(DRAW["network" if network else "simplified"], box.p))]
    if extra is not None and len(extra):
        cands.append(np.atleast_2d(extra))
    pts = np.vstack(cands)
    mg = box.margins(pts, k)
    best_u, best = pts[int(np.argmin(mg))].copy(), float(np.min(mg))
    if box.p == 0 or not math.isfinite(best):
        return best_u, best
    order = np.argsort(mg)
    starts, seen = [], []
    for j in order:
        if len(starts) == STARTS:
            break
        if all(np.max(np.abs(pts[j] - s)) > 1e-9 for s in seen):
            starts.append(pts[j])
            seen.append(pts[j])
    lo = -np.ones(box.p)
    hi = np.ones(box.p)

    def fun(u):
        u = np.clip(u, lo, hi)
        steps = np.tile(u, (box.p + 1, 1))
        h = np.where(u + FD_STEP <= 1.0, FD_STEP, -FD_STEP)
        steps[1 + np.arange(box.p), np.arange(box.p)] += h
        vals = box.margins(steps, k)
        if not np.all(np.isfinite(vals)):
            return (float(vals[0]) if np.isfinite(vals[0]) else 1e6), np.zeros(box.p)
        return float(vals[0]), (vals[1:] - vals[0]) / h

    for u0 in starts:
        res = minimize(fun, u0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)),
                       options={"maxiter": LOCAL_ITERATIONS, "maxfun": LOCAL_EVALUATIONS})
        u = np.clip(res.x, lo, hi)
        val = float(box.margins(u[None, :], k)[0])
        if val < best:
            best, best_u = val, u
    return best_u, best


@dataclasses.dataclass
class RobustSearch:
    """Outcome of the scenario loop along the ray of a base design."""

    k: float | None                   # robust design factor (None: none within the bounds)
    robust: bool                      # the last worst-case search found no violation
    iterations: int
    scenarios: np.ndarray             # (|S|, p) points of u
    worst_u: np.ndarray
    worst_margin: float
    history: list                     # per iteration: k, worst margin, scenarios
    note: str = ""


def robust_ray(box: Box, bounds: tuple[float, float], better_down: bool,
               iterations: int | None = None, initial: np.ndarray | None = None) -> RobustSearch:
    """The best design factor ``k`` whose worst margin over the box is ``≥ 0`` (scenario loop of the module;
    ``iterations`` default :data:`ROBUST_ITERATIONS`)."""
    from .problems import TARGET_MARGIN, bracket_boundary

    iterations = ROBUST_ITERATIONS if iterations is None else iterations

    lower, upper = bounds
    k0 = min(max(1.0, lower), upper)
    S = [np.zeros(box.p)]
    # the vertices that matter: the worst ones of the base design (violated ones first)
    network = box.problem.model != "simplified" or box.problem.per_sample     # the slow paths
    corners = _corner_candidates(box, k0, MAX_VERTICES_NETWORK if network else MAX_VERTICES)
    mg = box.margins(corners, k0)
    for j in np.argsort(mg)[:STARTS]:
        if mg[j] < TARGET_MARGIN:
            S.append(corners[j])
    if initial is not None:
        S.extend(np.atleast_2d(initial))
    history = []
    k = k0
    worst_u, worst = np.zeros(box.p), -math.inf
    for it in range(1, iterations + 1):
        pts = np.vstack(S)

        def g(v: float, pts=pts) -> float | None:
            val = float(np.min(box.margins(pts, v)))
            return None if val == -math.inf else val

        b = bracket_boundary(g, k, lower, upper, better_down)
        if b.value is None:
            history.append({"iteration": it, "k": None, "worst_margin": None, "scenarios": len(S)})
            return RobustSearch(None, False, it, pts, worst_u, worst, history,
                                note=f"no design factor within the bounds meets the constraints at the "
                                     f"{len(S)} scenario points ({b.note})")
        k = b.value
        worst_u, worst = worst_case(box, k, extra=pts, seed=it)
        history.append({"iteration": it, "k": k, "worst_margin": worst, "scenarios": len(S)})
        if worst >= 0.0:
            return RobustSearch(k, True, it, pts, worst_u, worst, history)
        S.append(worst_u)
    return RobustSearch(k, False, iterations, np.vstack(S), worst_u, worst, history,
                        note=f"the worst-case search still finds a violation after {iterations} iterations")


# -- the per-DG robust NLP (issue 15 point 1) ------------------------------------------------------

#: cap of the robust NLP's scenario loop (NLP, scenario check, worst-case search); hitting it: the ray answer
NLP_ITERATIONS = ROBUST_ITERATIONS
#: retreat of an NLP answer toward the (robust) ray answer when round-off leaves a scenario a hair outside
RETREAT = (0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)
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
    :func:`.nlp.solve`'s ``cases``.
    """
    import casadi as ca

    from ..models import build_model
    from .problems import _units

    units = _units(spec)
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
    outcome: object | None = None     # the last NLP's :class:`.nlp.NlpOutcome`
    par: object | None = None         # the parametrisation (of the spec's per-DG problem)


def _parametrisation(spec: Spec, command: str):
    from .problems import max_droop_parametrisation, min_z_parametrisation

    return min_z_parametrisation(spec) if command == "min-Z" else max_droop_parametrisation(spec)


def design_variables(spec: Spec, command: str, designed: Spec) -> np.ndarray:
    """The per-DG design variables of ``spec``'s parametrisation that give ``designed`` (inverse of ``apply``)."""
    from .problems import droop_profile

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


def robust_nlp(ray_spec: Spec, command: str, model: str, method: str | None, scenarios: np.ndarray,
               formulation: str | None = None, ipopt: dict | None = None,
               iterations: int | None = None, problem: Spec | None = None) -> NlpSearch:
    """Per-DG robust design: one NLP over the tolerance points ``scenarios`` with shared decision variables.

    The variables are those of the per-DG problem (:func:`.problems.min_z_parametrisation` /
    :func:`.problems.max_droop_parametrisation`) on ``ray_spec``, the warm start: the robust ray answer
    (it meets the constraints at every point of the box), or the nominal design where the ray finds no
    robust factor (e.g. a droop already on its bound: the ray cannot lower it, the per-DG NLP can move
    the others). Loop (Blankenship & Falk): solve
    the NLP with every point of ``S`` as a parameter scenario (:func:`scenario_case`) in ``model``;
    check every scenario with exact eigenvalues (the study evaluator; a hair outside: retreat toward
    the ray answer, :data:`RETREAT`); search the box for the worst point of the candidate
    (:func:`worst_case`); a violated worst point joins ``S`` and the NLP is solved again from the
    candidate; no violation: robust. The cap :data:`NLP_ITERATIONS` ends it without a robust claim.

    ``problem``: the spec whose per-DG problem is solved (its variables, bounds and objective: ``ΣZ/ΣZ⁰``,
    minus the mean droop factor against its gains); default ``ray_spec``.
    """
    import casadi as ca

    from ..study import varied_fields
    from . import nlp
    from .problems import AUTO_SPECTRAL_MAX_ITER, choose_formulation

    t0 = time.perf_counter()
    iterations = NLP_ITERATIONS if iterations is None else iterations
    problem = ray_spec if problem is None else problem
    par = _parametrisation(problem, command)
    fields = varied_fields(ray_spec)
    f_obj = ca.Function("objective", [par.x], [par.objective])

    def objective(xv):
        return float(f_obj(np.asarray(xv, float)))

    x_ray = np.clip(design_variables(problem, command, ray_spec), par.lbx, par.ubx)
    S = [np.asarray(r, float) for r in np.atleast_2d(scenarios)]
    p = len(fields)
    out = NlpSearch(None, None, False, False, 0, np.vstack(S), np.zeros(p), -math.inf, [],
                    ray_objective=objective(x_ray))
    nominal_mdl = scenario_case(ray_spec, par, fields, np.zeros(p), model, method, "")[1]
    states = max(nominal_mdl.symbolic(sc, par.params).A_r.shape[0] for sc in ray_spec.scenarios)
    requested = formulation or ray_spec.design.formulation
    # auto: the per-mode spectral rows (ssa where they stall), never the LMI certificates: measured on the
    # per-DG tolerance example (simplified, 5 parameter scenarios x 2 spec scenarios) the LMI NLP stopped at
    # IPOPT's 3000-iteration limit after 82 s, the spectral one converged in 9 iterations, 0.15 s
    form = choose_formulation(requested, states, "network" if requested == "auto" else nominal_mdl.name,
                              par.x.numel())
    x = x_ray
    evaluations = 0
    ipopt = {"ipopt.max_wall_time": NLP_WALL_SECONDS, **(ipopt or {})}
    for it in range(1, iterations + 1):
        cases = [scenario_case(ray_spec, par, fields, u, model, method, "" if k == 0 else f" @ point {k}")
                 for k, u in enumerate(S)]
        first = ({"ipopt.max_iter": AUTO_SPECTRAL_MAX_ITER}
                 if form == "spectral" and requested == "auto" and par.x.numel() > 1 else {})
        try:
            res = nlp.solve(ray_spec, cases[0][1], par, x, ipopt={**first, **(ipopt or {})}, formulation=form,
                            cases=cases)
            if not res.success and form == "spectral" and requested == "auto":
                form = "ssa"           # the per-mode rows stall where modes coalesce (as problems._nlp_stage)
                res = nlp.solve(ray_spec, cases[0][1], par, x, ipopt=ipopt, formulation=form, cases=cases)
        except (InfeasibleOperatingPoint, SolverFailure, RuntimeError) as exc:
            out.note = f"the robust NLP could not be built or solved at iteration {it}: {exc}"
            break
        xc = np.clip(res.x, par.lbx, par.ubx)
        cand = box = None
        mS = -math.inf
        for t in RETREAT:              # every scenario must hold exactly (the ray answer does)
            xt = xc + t * (x_ray - xc)
            cand = par.apply(ray_spec, xt)
            box = make_box(cand, command, model, method)
            mS = float(np.min(box.margins(np.vstack(S), 1.0)))
            if mS >= 0.0:
                break
        n_check = box.evaluations
        evaluations += n_check
        if mS < 0.0:
            out.history.append({"iteration": it, "objective": objective(xc), "worst_margin": None,
                                "scenario_margin": mS, "scenarios": len(S), "ipopt": res.return_status})
            out.note = (f"the robust NLP's answer at iteration {it} ({res.return_status}) violates its own "
                        f"scenarios in {model} (smallest relative margin {mS:.3g})")
            break
        u_w, m_w = worst_case(box, 1.0, extra=np.vstack(S), seed=it)
        evaluations += box.evaluations - n_check
        out.history.append({"iteration": it, "objective": objective(xt), "worst_margin": m_w,
                            "scenario_margin": mS, "scenarios": len(S), "ipopt": res.return_status,
                            "nlp_iterations": res.iterations, "nlp_seconds": res.seconds})
        out.x, out.spec, out.converged, out.iterations = xt, cand, bool(res.success), it
        out.outcome, out.par = res, par
        out.worst_u, out.worst_margin, out.scenario_margin = u_w, m_w, mS
        out.objective, out.formulation = objective(xt), form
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


def _ray_bounds(base: Spec, command: str) -> tuple[tuple[float, float], bool]:
    """Bounds of the factor ``k`` along the base design's ray, and whether smaller ``k`` is better."""
    paths = design_paths(base, command)
    vals = [base.get(p)[0] for p in paths]
    if command == "min-Z":
        lo, hi = base.design.min_Z.bounds.Z
        return (max(lo / v for v in vals), min(hi / v for v in vals)), True
    b = base.design.max_droop.bounds
    lims = [(b.m if p.endswith(".m") else b.n) for p in paths]
    return (max(lo / v for (lo, _), v in zip(lims, vals, strict=True)),
            min(hi / v for (_, hi), v in zip(lims, vals, strict=True))), False


def apply_factor(base: Spec, command: str, k: float) -> Spec:
    """``base`` with every designed field multiplied by ``k``."""
    sp = base
    for p in design_paths(base, command):
        sp = sp.scale(p, k)
    return sp


#: samples of the pilot study that measures the certificate's rate (network models)
PILOT_SAMPLES = 40


def study_rate(spec: Spec, model: str, equilibrium: str | None) -> float:
    """Samples per second of a ``study`` of ``spec`` in ``model``, ``inf`` for the simplified model's
    batches (measured too where the spec takes the per-sample path, :func:`lvmg_design.study.needs_per_sample`).

    Two pilots (``PILOT_SAMPLES // 4`` and ``PILOT_SAMPLES`` samples): the difference of their
    times is the per-sample cost without the compilation each study does once.
    """
    from ..study import needs_per_sample, run_study

    if model == "simplified" and not needs_per_sample(spec):
        return math.inf
    times = []
    for n in (PILOT_SAMPLES // 4, PILOT_SAMPLES):
        t0 = time.perf_counter()
        run_study(spec, n, seed=CERTIFICATE_SEED + 1, equilibrium=equilibrium, model=model)
        times.append(time.perf_counter() - t0)
    per_sample = max((times[1] - times[0]) / (PILOT_SAMPLES - PILOT_SAMPLES // 4), times[1] / PILOT_SAMPLES / 10)
    return 1.0 / per_sample


def certificate_plan(model: str, requested: int, rate: float) -> tuple[int, str]:
    """Samples of the certificate in ``model`` and the sentence saying why that many."""
    if model == "simplified" and not math.isfinite(rate):
        return requested, ""
    affordable = max(CERTIFICATE_MIN_NETWORK, int(CERTIFICATE_SECONDS * rate)) if math.isfinite(rate) else requested
    n = min(requested, affordable)
    if n == requested:
        return n, ""
    return n, (f"{model}: {n} of the {requested} requested samples (a pilot study measured {rate:.0f} "
               f"samples/s, a {CERTIFICATE_SECONDS:.0f} s budget per certificate; certify with more using "
               "lvmg-design study on the design, or design with verify_model: simplified)")


def certificate(spec: Spec, model: str, samples: int, equilibrium: str | None) -> tuple[dict, object]:
    """Monte Carlo certificate of a design: ``study`` in ``model`` with the fixed seed."""
    from ..study import run_study

    st = run_study(spec, samples, seed=CERTIFICATE_SEED, equilibrium=equilibrium, model=model)
    lo, hi = st.interval()
    worst = st.sample_dict(st.worst)
    return {"model": model, "samples": samples, "seed": CERTIFICATE_SEED, "probability": st.probability,
            "interval": [lo, hi], "passed": int(st.passed.sum()), "failed": int((~st.passed).sum()),
            "worst": worst}, st


def check_robust(spec: Spec) -> None:
    """``SpecError`` (exit 2) before any work: a robust design needs tolerances, the certificate a budget."""
    if not spec.tolerances:
        raise SpecError([("design.robust", "a robust design needs tolerances (e.g. tolerances: "
                          "{dgs.*.coupling.Z: 0.1}): the box the design must meet the constraints on")])
    from ..study import varied_fields

    p = len(varied_fields(spec))
    _check_budget(spec.design.certificate_samples)
    from ..study import needs_per_sample

    network = (spec.design.verify_model != "simplified" or spec.analysis.model != "simplified"
               or needs_per_sample(spec))      # secondary loops, voltage-dependent loads: per sample as check
    _check_search_budget(p, network)


def _check_budget(samples: int) -> None:
    from ..limits import Limits

    lim = Limits.from_env()
    if samples > lim.samples:
        raise SpecError([("design.certificate_samples", f"a certificate of {samples} samples exceeds the limit "
                          f"of {lim.samples} (LVMG_MAX_SAMPLES); refused before any work")])


def search_evaluations(p: int, network: bool, scenarios: int | None = None) -> int:
    """Upper estimate of the exact evaluations of one :func:`worst_case` over ``p`` toleranced fields.

    The candidates (the nominal point, every vertex up to :data:`MAX_VERTICES` / :data:`MAX_VERTICES_NETWORK`
    or the ``2p`` axis points, sign vertex and ``p`` neighbours, the study draw, the scenario points) and
    :data:`STARTS` L-BFGS-B searches of at most :data:`LOCAL_EVALUATIONS` batches of ``p + 1`` each
    (doubled: L-BFGS-B may finish its last line search past ``maxfun``), plus one check per search.
    """
    limit = MAX_VERTICES_NETWORK if network else MAX_VERTICES
    corners = 2 ** p if p < 63 and 2 ** p <= limit else 3 * p + 1
    scenarios = (1 + STARTS + ROBUST_ITERATIONS + 1) if scenarios is None else scenarios
    draw = DRAW["network" if network else "simplified"]
    return 1 + corners + draw + scenarios + STARTS * (2 * LOCAL_EVALUATIONS * (p + 1) + 1)


def robust_evaluations(p: int, network: bool) -> int:
    """Upper estimate of the worst-case evaluations of a robust design: the ray loop and the per-DG NLP
    loop (:data:`ROBUST_ITERATIONS`, :data:`NLP_ITERATIONS` searches each), each run again once after a
    failing certificate."""
    return 2 * (ROBUST_ITERATIONS + NLP_ITERATIONS) * search_evaluations(p, network)


def _check_search_budget(p: int, network: bool) -> None:
    """``SpecError`` (exit 2) when the worst-case searches could evaluate more than ``LVMG_MAX_SAMPLES``."""
    from ..limits import Limits

    lim = Limits.from_env()
    n = robust_evaluations(p, network)
    if n > lim.samples:
        raise SpecError([("tolerances", f"a robust design over {p} toleranced fields may take {n} exact "
                          f"evaluations in its worst-case searches, over the limit of {lim.samples} "
                          "(LVMG_MAX_SAMPLES); refused before any work")])


def _objective_value(result, command: str) -> float:
    """ΣZ of the varied DGs (min-Z, ohm) or the mean droop gain ``m`` of the varied DGs (max-droop, rad/s
    per W; its ratio between two designs of one spec is the ratio of their mean droop factors)."""
    rows = [d for d in result.dgs if d["varied"]]
    if command == "min-Z":
        return float(sum(d["Z"] for d in rows))
    return float(np.mean([d["m"] for d in rows]))


def min_z(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
          ipopt: dict | None = None, formulation: str | None = None):
    """:func:`lvmg_design.design.problems.min_z`, made robust over the tolerances box with ``design.robust``.

    With ``spec.design.robust`` the nominal answer is passed to :func:`make_robust` (the result
    carries a ``robust`` block, status ``not-robust`` where the box is not met).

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
    from . import problems

    result = problems.min_z(spec, model, equilibrium, sdp, ipopt, formulation)
    return _robust_result(spec, result, model, equilibrium, sdp, formulation, ipopt)


def max_droop(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
              ipopt: dict | None = None, formulation: str | None = None):
    """:func:`lvmg_design.design.problems.max_droop`, made robust over the tolerances box with ``design.robust``.

    With ``spec.design.robust`` the nominal answer is passed to :func:`make_robust`.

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
    from . import problems

    result = problems.max_droop(spec, model, equilibrium, sdp, ipopt, formulation)
    return _robust_result(spec, result, model, equilibrium, sdp, formulation, ipopt)


def _robust_result(spec: Spec, result, model, equilibrium, sdp, formulation=None, ipopt=None):
    if not spec.design.robust:
        return result
    from .crosscheck import recheck, unrejected

    # from the design its verification model accepts; a more faithful model's verdict is re-done on the robust one
    robust = make_robust(spec, unrejected(result), model, equilibrium, sdp, formulation, ipopt)
    # the network-dynamic / detailed re-check of a simplified design: of the robust design now (once each)
    return recheck(spec, robust) if robust.cross_check else robust


def make_robust(spec: Spec, nominal, model: str | None, equilibrium: str | None, sdp: bool,
                formulation: str | None = None, ipopt: dict | None = None):
    """The robust design of ``spec`` from its nominal design result ``nominal`` (a :class:`DesignResult`).

    Returns a new :class:`DesignResult` with a ``robust`` block: ``robust`` (bool), ``factor``
    (robust design factor along the nominal design's ray), ``cost`` (robust ΣZ / nominal ΣZ for
    min-Z, robust droop / nominal droop for max-droop), ``nominal`` (status, objective, probability),
    ``worst`` (the worst point found: factor per toleranced field, relative margin), ``scenarios``,
    ``iterations``, ``history``, ``certificate`` (study of the robust design), ``method``, ``model``,
    ``design`` (``nlp``: the per-DG robust NLP's answer, ``ray``: the ray's) and ``nlp`` (the per-DG
    robust NLP: status, objective against the ray answer's, scenario count, iterations, history).
    Status ``not-robust`` (exit 1) when the worst-case search or the certificate finds a violation.

    Per DG, the ray answer is the start of :func:`robust_nlp`; its answer replaces the ray answer when
    it is robust (worst-case search), certified (1.0) and better than the ray answer
    (:data:`BETTER_THAN_RAY`); else the ray answer is returned and ``nlp.reason`` says why.
    """
    from ..certify import verify
    from .problems import _critical, _dg_rows, _resolve_equilibrium, _varied_names

    command = nominal.command
    check_robust(spec)
    requested = spec.design.certificate_samples
    vm = nominal.verify_model or nominal.model
    method = _resolve_equilibrium(spec, vm, equilibrium)
    t0 = time.perf_counter()
    base = nominal.spec if nominal.ok else spec
    # one parameter: the spec asks for it, or the per-DG answer was replaced by the common scale (scale set)
    one_parameter = (spec.design.min_Z.common_scale or nominal.scale is not None or spec.design.min_Z.vary
                     is not None and len(spec.design.min_Z.vary) == 1) if command == "min-Z" else (
        spec.design.max_droop.proportional or nominal.scale is not None)
    # the spec's problem has several variables (the per-DG robust NLP runs, also where the nominal per-DG answer
    # was replaced by the common scale)
    per_dg_problem = (not spec.design.min_Z.common_scale and len(
        spec.design.min_Z.vary if spec.design.min_Z.vary is not None else spec.dg_names) > 1
    ) if command == "min-Z" else not spec.design.max_droop.proportional
    box = make_box(base, command, vm, method)
    bounds, better_down = _ray_bounds(base, command)
    search = robust_ray(box, bounds, better_down)
    cert = cert_nominal = None
    cert_note = ""
    nlp_block = None
    nlp_search = None
    if per_dg_problem and not one_parameter and (nominal.ok or search.k is not None):
        nlp_search, nlp_block, cert, cert_note = _per_dg(spec, base, command, vm, method, search, requested,
                                                         formulation, ipopt)
        if not nlp_block["accepted"]:
            cert = None
    elif per_dg_problem and nominal.scale is not None:
        # measured on the CIGRE feeder (4 DGs, network-dynamic): where the nominal per-DG NLP lost to the common
        # scale, the robust one (9 scenarios) stopped in restoration after 55 s, worse than the ray again
        nlp_block = {"accepted": False, "status": "not run", "start": "ray", "ray_objective_value": None,
                     "reason": "the nominal per-DG answer was worse than the common scale (replaced by it), so "
                               "the per-DG robust NLP is not tried: the robust common scale"}
    if cert is None and search.k is not None and search.robust:
        for _ in range(2):                 # a failing certificate sample joins the scenarios once
            designed = apply_factor(base, command, search.k)
            rate = study_rate(designed, vm, method)
            n, cert_note = certificate_plan(vm, requested, rate)
            cert, st = certificate(designed, vm, n, method)
            if cert["failed"] == 0:
                break
            u_bad = (st.factors[st.worst] - 1.0) / np.where(box.tol > 0, box.tol, 1.0)
            search = robust_ray(box, bounds, better_down, initial=np.vstack([search.scenarios[1:], u_bad]))
            if search.k is None or not search.robust:
                break
    use_nlp = nlp_block is not None and nlp_block["accepted"]
    if nominal.ok:
        n_nom, _ = certificate_plan(vm, requested, study_rate(nominal.spec, vm, method))
        cert_nominal, _ = certificate(nominal.spec, vm, n_nom, method)
    seconds = time.perf_counter() - t0
    varied = _varied_names(spec, command)
    final = nlp_search if use_nlp else search
    worst = {"factors": {p: float(1.0 + u * t) for p, u, t in zip(box.paths, final.worst_u, box.tol, strict=True)},
             "margin": final.worst_margin if math.isfinite(final.worst_margin) else None}
    block = {
        "robust": False, "method": "scenario approach with adversarial worst-case search (vertices, study "
        "draw, L-BFGS-B over the box; exact eigenvalues)" + (
            "; per-DG robust NLP over the worst points as parameter scenarios" if use_nlp else ""), "model": vm,
        "ray": "common scale" if command == "min-Z" and one_parameter else (
            "proportional droop" if one_parameter else "the nominal per-DG design's ray"),
        "design": "nlp" if use_nlp else "ray",
        "factor": search.k, "iterations": search.iterations + (nlp_search.iterations if use_nlp else 0),
        "history": search.history,       # the ray's loop (the NLP's: nlp.history)
        "scenarios": [{p: float(1.0 + u * t) for p, u, t in zip(box.paths, row, box.tol, strict=True)}
                      for row in final.scenarios],
        "worst": worst, "evaluations": box.evaluations + (nlp_search.evaluations if nlp_search else 0),
        "seconds": seconds,
        "rate": box.rate if math.isfinite(box.rate) else None,
        "nominal": {"status": nominal.status.value,
                    "objective": _objective_value(nominal, command) if nominal.ok else None,
                    "scale": nominal.scale, "probability": cert_nominal["probability"] if cert_nominal else None,
                    "certificate": cert_nominal},
        "certificate": cert, "certificate_note": cert_note, "tolerances": dict(spec.tolerances),
    }
    if nlp_block is not None:
        block["nlp"] = nlp_block
    if search.k is None and not use_nlp:
        return dataclasses.replace(nominal, status=decide_status(Evidence(robust=False)), robust=block,
                                   reason=f"robust design: {search.note}")
    designed = nlp_search.spec if use_nlp else apply_factor(base, command, search.k)
    ver = verify(designed, vm, method, sdp=sdp)
    robust = bool(final.robust and ver.passed and cert is not None and cert["failed"] == 0)
    block["robust"] = robust
    scale = (nominal.scale * search.k) if nominal.scale is not None and not use_nlp else None
    rows = _dg_rows(designed, varied)
    critical = _critical(ver, spec.constraints, designed) if ver.passed else nominal.critical
    at_worst = designed
    for p, f in worst["factors"].items():
        at_worst = at_worst.scale(p, f)
    try:                                 # the binding mode is the worst point's (exact eigenvalues)
        ver_w = verify(at_worst, vm, method, sdp=False)
        critical = {**_critical(ver_w, spec.constraints, at_worst), "at": "worst point of the tolerances box"}
        worst["passed"] = bool(ver_w.passed)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        worst["passed"] = False
        worst["note"] = str(exc)
    res = dataclasses.replace(nominal, dgs=rows, spec=designed, scale=scale, verification=ver,
                              critical=critical, robust=block)
    block["objective"] = _objective_value(res, command)
    block["cost"] = (block["objective"] / block["nominal"]["objective"]
                     if block["nominal"]["objective"] else None)
    if nlp_block is not None and search.k is not None and search.robust:
        ray_res = dataclasses.replace(nominal, dgs=_dg_rows(apply_factor(base, command, search.k), varied))
        nlp_block["ray_objective_value"] = _objective_value(ray_res, command)
    warnings = list(nominal.warnings)
    if not robust:
        why = final.note or ("the nominal point fails the verification" if not ver.passed else
                             f"the certificate fails {cert['failed']} of {cert['samples']} samples"
                             if cert else "no certificate")
        return dataclasses.replace(res, status=decide_status(Evidence(verified=True, robust=False)),
                                   reason=f"robust design: {why}")
    status = nominal.status
    if use_nlp:
        opt = robust_optimality(spec, command, nlp_search, vm, method)
        o = nlp_search.outcome
        solver = {"name": "ipopt", "formulation": nlp_search.formulation, "return_status": o.return_status,
                  "iterations": o.iterations, "seconds": o.seconds, "build_seconds": o.build_seconds,
                  "variables": o.variables, "constraints": o.constraints,
                  "start": f"robust NLP over {len(nlp_search.scenarios)} parameter scenarios, from the "
                           + ("robust ray answer" if nlp_block["start"] == "ray" else "nominal design"),
                  "equilibrium": nominal.solver.get("equilibrium"), "nominal": dict(nominal.solver)}
        res = dataclasses.replace(res, solver=solver, optimality=opt)
        solved = nlp_search.converged and nlp_search.scenario_margin is not None and nlp_search.scenario_margin >= 0
        status = decide_status(Evidence(verified=True, optimal=solved, optimality_holds=bool(opt["holds"]),
                                        robust=True))
        if not solved:
            warnings.append(f"per-DG robust NLP: IPOPT stopped ({nlp_block['return_status']}) in the last of "
                            f"{nlp_search.iterations} NLPs; its answer is robust and certified, not proven optimal")
        elif not opt["holds"]:
            loose = [st["dg"] for st in opt["steps"] if st["breaks"] is False]
            warnings.append(f"per-DG robust NLP: a {opt['step']:.0%} step on {', '.join(loose)} alone still meets "
                            "the constraints over the box: robust and certified, not proven optimal")
    elif not one_parameter:
        status = decide_status(Evidence(verified=True, robust=True))      # along the ray: not a per-DG optimum
        why = f" (the per-DG robust NLP: {nlp_block['reason']})" if nlp_block is not None else ""
        warnings.append("robust along the ray of the nominal per-DG design (a common factor on it): "
                        f"robust and verified, not a per-DG robust optimum{why}")
    return dataclasses.replace(res, status=status, warnings=tuple(warnings))


def robust_optimality(spec: Spec, command: str, out: NlpSearch, model: str, method: str | None) -> dict:
    """Evidence that the robust NLP answer is a robust optimum, as :func:`.problems._optimality` per DG.

    Per varied DG (its variables together) not at its bound: a step of ``OPTIMALITY_STEP`` toward a better
    objective on that DG alone must break a constraint somewhere in the box: at a point of the scenario
    set (exact eigenvalues), else at the worst point :func:`worst_case` finds for the stepped design.
    """
    from .problems import OPTIMALITY_STEP, binding_multipliers, optimality_steps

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


def _per_dg(spec: Spec, base: Spec, command: str, vm: str, method: str | None, search: RobustSearch,
            requested: int, formulation: str | None,
            ipopt: dict | None) -> tuple[NlpSearch | None, dict, dict | None, str]:
    """The per-DG robust NLP from the robust ray answer, certified; the block says whether it is accepted.

    A failing certificate sample joins the scenarios once (as for the ray). Not accepted: the NLP did not
    end robust, the certificate fails, or its objective is not better than the ray answer's.
    """
    ray_ok = search.k is not None and search.robust
    ray_spec = apply_factor(base, command, search.k) if ray_ok else base
    block: dict = {"accepted": False, "reason": "", "status": "not run", "start": "ray" if ray_ok else "nominal",
                   "ray_objective_value": None}
    if any(d.count > 1 for d in base.dgs):
        block["reason"] = "not built for class fleets (count > 1): the ray answer"
        return None, block, None, ""
    t0 = time.perf_counter()
    try:
        out = robust_nlp(ray_spec, command, vm, method, search.scenarios, formulation, ipopt, problem=spec)
    except (SpecError, InfeasibleOperatingPoint, SolverFailure) as exc:
        block["reason"] = f"the robust NLP failed: {exc}"
        return None, block, None, ""
    cert, cert_note = None, ""
    for attempt in range(2):
        if not out.robust or out.spec is None:
            break
        n, cert_note = certificate_plan(vm, requested, study_rate(out.spec, vm, method))
        cert, st = certificate(out.spec, vm, n, method)
        if cert["failed"] == 0 or attempt == 1:
            break
        box = make_box(out.spec, command, vm, method)
        u_bad = (st.factors[st.worst][: box.p] - 1.0) / np.where(box.tol > 0, box.tol, 1.0)
        out = robust_nlp(ray_spec, command, vm, method, np.vstack([out.scenarios, u_bad]), formulation, ipopt,
                         problem=spec)
        cert = None
    better = out.objective is not None and (not ray_ok or out.objective < out.ray_objective
                                            - BETTER_THAN_RAY * abs(out.ray_objective))
    block.update({
        "status": ("converged" if out.converged else "stopped") if out.robust else "not robust",
        "formulation": out.formulation, "iterations": out.iterations, "scenario_count": int(len(out.scenarios)),
        "objective": out.objective, "ray_objective": out.ray_objective if ray_ok else None,
        "objective_meaning": "objective of the per-DG NLP: " + (
            "sum Z / sum Z of the spec's couplings" if command == "min-Z" else
            "minus the mean droop factor against the spec's gains"),
        "worst_margin": out.worst_margin if math.isfinite(out.worst_margin) else None,
        "scenario_margin": out.scenario_margin, "evaluations": out.evaluations,
        "seconds": time.perf_counter() - t0, "loop_seconds": out.seconds, "history": out.history,
        "return_status": out.history[-1]["ipopt"] if out.history else None,
        "certificate": {k: cert[k] for k in ("samples", "probability", "failed")} if cert else None,
    })
    if not out.robust:
        block["reason"] = out.note or "the robust NLP did not end robust"
    elif cert is None or cert["failed"]:
        block["reason"] = "its certificate fails" + (f" {cert['failed']} of {cert['samples']} samples" if cert else "")
    elif not better:
        block["reason"] = (f"its objective {out.objective:.8g} is not better than the ray answer's "
                           f"{out.ray_objective:.8g}: the ray answer is kept")
    else:
        block["accepted"] = True
    return out, block, cert, cert_note
