"""Robust design over the tolerances box (issue 15, points 1-2).

A robust design meets ``spec.constraints`` at every point of the box
``Π_j [1 − t_j, 1 + t_j]`` of relative factors of the toleranced fields (``spec.tolerances``, the
box ``study`` samples), in every scenario. Method: the scenario approach with an adversarial
worst-case search (Calafiore & Campi's scenario programs, made exact on the box by a cutting-plane
loop in the manner of Blankenship & Falk's semi-infinite programming algorithm):

1. the nominal design (``min_z``/``max_droop`` as usual) fixes the direction of the design: its
   varied couplings (min-Z) or droop gains (max-droop) are multiplied by one factor ``k``; for the
   one-parameter problems (common scale, proportional droop) this ray *is* the problem, per DG it is
   the ray of the nominal per-DG answer (a feasible robust design, not a per-DG robust optimum);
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

    network = box.problem.model != "simplified"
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
                       options={"maxiter": LOCAL_ITERATIONS})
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
    network = box.problem.model != "simplified"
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
    """Samples per second of a ``study`` of ``spec`` in ``model``, ``inf`` for the simplified model.

    Two pilots (``PILOT_SAMPLES // 4`` and ``PILOT_SAMPLES`` samples): the difference of their
    times is the per-sample cost without the compilation each study does once.
    """
    from ..study import run_study

    if model == "simplified":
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
    if model == "simplified":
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

    varied_fields(spec)
    _check_budget(spec.design.certificate_samples)


def _check_budget(samples: int) -> None:
    from ..limits import Limits

    lim = Limits.from_env()
    if samples > lim.samples:
        raise SpecError([("design.certificate_samples", f"a certificate of {samples} samples exceeds the limit "
                          f"of {lim.samples} (LVMG_MAX_SAMPLES); refused before any work")])


def _objective_value(result, command: str) -> float:
    """ΣZ of the varied DGs (min-Z) or the mean droop factor relative to the spec (max-droop)."""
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
    return _robust_result(spec, result, model, equilibrium, sdp)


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
    return _robust_result(spec, result, model, equilibrium, sdp)


def _robust_result(spec: Spec, result, model, equilibrium, sdp):
    if not spec.design.robust:
        return result
    from .crosscheck import cross_check

    robust = make_robust(spec, result, model, equilibrium, sdp)
    # the network-dynamic / detailed re-check of a simplified design: of the robust design now
    return cross_check(spec, dataclasses.replace(robust, cross_check=None)) if robust.cross_check else robust


def make_robust(spec: Spec, nominal, model: str | None, equilibrium: str | None, sdp: bool):
    """The robust design of ``spec`` from its nominal design result ``nominal`` (a :class:`DesignResult`).

    Returns a new :class:`DesignResult` with a ``robust`` block: ``robust`` (bool), ``factor``
    (robust design factor along the nominal design's ray), ``cost`` (robust ΣZ / nominal ΣZ for
    min-Z, robust droop / nominal droop for max-droop), ``nominal`` (status, objective, probability),
    ``worst`` (the worst point found: factor per toleranced field, relative margin), ``scenarios``,
    ``iterations``, ``history``, ``certificate`` (study of the robust design), ``method``, ``model``.
    Status ``not-robust`` (exit 1) when the worst-case search or the certificate finds a violation.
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
    box = make_box(base, command, vm, method)
    bounds, better_down = _ray_bounds(base, command)
    search = robust_ray(box, bounds, better_down)
    cert = cert_nominal = None
    cert_note = ""
    if search.k is not None and search.robust:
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
    if nominal.ok:
        n_nom, _ = certificate_plan(vm, requested, study_rate(nominal.spec, vm, method))
        cert_nominal, _ = certificate(nominal.spec, vm, n_nom, method)
    seconds = time.perf_counter() - t0
    varied = _varied_names(spec, command)
    worst = {"factors": {p: float(1.0 + u * t) for p, u, t in zip(box.paths, search.worst_u, box.tol, strict=True)},
             "margin": search.worst_margin if math.isfinite(search.worst_margin) else None}
    block = {
        "robust": False, "method": "scenario approach with adversarial worst-case search (vertices, study "
        "draw, L-BFGS-B over the box; exact eigenvalues)", "model": vm,
        "ray": "common scale" if command == "min-Z" and one_parameter else (
            "proportional droop" if one_parameter else "the nominal per-DG design's ray"),
        "factor": search.k, "iterations": search.iterations, "history": search.history,
        "scenarios": [{p: float(1.0 + u * t) for p, u, t in zip(box.paths, row, box.tol, strict=True)}
                      for row in search.scenarios],
        "worst": worst, "evaluations": box.evaluations, "seconds": seconds,
        "rate": box.rate if math.isfinite(box.rate) else None,
        "nominal": {"status": nominal.status, "objective": _objective_value(nominal, command) if nominal.ok else None,
                    "scale": nominal.scale, "probability": cert_nominal["probability"] if cert_nominal else None,
                    "certificate": cert_nominal},
        "certificate": cert, "certificate_note": cert_note, "tolerances": dict(spec.tolerances),
    }
    if search.k is None:
        return dataclasses.replace(nominal, status="infeasible", robust=block,
                                   reason=f"robust design: {search.note}")
    designed = apply_factor(base, command, search.k)
    ver = verify(designed, vm, method, sdp=sdp)
    robust = bool(search.robust and ver.passed and cert is not None and cert["failed"] == 0)
    block["robust"] = robust
    scale = (nominal.scale * search.k) if nominal.scale is not None else None
    rows = _dg_rows(designed, varied)
    critical = _critical(ver, spec.constraints) if ver.passed else nominal.critical
    at_worst = designed
    for p, f in worst["factors"].items():
        at_worst = at_worst.scale(p, f)
    try:                                 # the binding mode is the worst point's (exact eigenvalues)
        ver_w = verify(at_worst, vm, method, sdp=False)
        critical = {**_critical(ver_w, spec.constraints), "at": "worst point of the tolerances box"}
        worst["passed"] = bool(ver_w.passed)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        worst["passed"] = False
        worst["note"] = str(exc)
    res = dataclasses.replace(nominal, dgs=rows, spec=designed, scale=scale, verification=ver,
                              critical=critical, robust=block)
    block["objective"] = _objective_value(res, command)
    block["cost"] = (block["objective"] / block["nominal"]["objective"]
                     if block["nominal"]["objective"] else None)
    warnings = list(nominal.warnings)
    if not robust:
        why = search.note or ("the nominal point fails the verification" if not ver.passed else
                              f"the certificate fails {cert['failed']} of {cert['samples']} samples"
                              if cert else "no certificate")
        return dataclasses.replace(res, status="not-robust", reason=f"robust design: {why}")
    status = nominal.status
    if not one_parameter:
        status = "feasible"
        warnings.append("robust along the ray of the nominal per-DG design (a common factor on it): "
                        "robust and verified, not a per-DG robust optimum")
    return dataclasses.replace(res, status=status, warnings=tuple(warnings))
