"""The tolerances box, its worst point and the scenario loop along a ray (steps 2-5 of :mod:`.robust`).

:class:`Box` evaluates the exact relative margins of a designed spec over the box
``Π_j [1 − t_j, 1 + t_j]`` (the study's batched evaluator in the verification model),
:func:`worst_case` searches the box for its worst point (vertices, a study draw, L-BFGS-B), and
:func:`robust_ray` is the scenario loop of the one-parameter problems: bracket the design factor
``k`` on the scenario set, search the box, add the violated worst point, again.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np

from ...spec import Spec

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

    @property
    def network(self) -> bool:
        """The slow evaluation paths (a network model, or the simplified model sample by sample)."""
        return self.problem.model != "simplified" or self.problem.per_sample

    def factors(self, u: np.ndarray, k: float) -> np.ndarray:
        u = np.atleast_2d(np.asarray(u, float))
        return np.hstack([1.0 + u * self.tol, np.full((u.shape[0], len(self.design_paths)), float(k))])

    def margins(self, u: np.ndarray, k: float) -> np.ndarray:
        """Smallest relative constraint margin per row of ``u`` at design factor ``k`` (−inf: no operating point)."""
        from ...study import combine_margins, evaluate_batch

        t0 = time.perf_counter()
        f = self.factors(u, k)
        values = evaluate_batch(self.problem, f)
        self.evaluations += f.shape[0]
        self.seconds += time.perf_counter() - t0
        return combine_margins(self.problem, values)[1]

    @property
    def rate(self) -> float:
        """Samples per second measured so far."""
        return self.evaluations / self.seconds if self.seconds > 0 else math.inf

    def point(self, u: np.ndarray) -> dict[str, float]:
        """The relative factor of every toleranced field at the box point ``u`` (JSON ``scenarios``, ``worst``)."""
        return {p: float(1.0 + ui * t) for p, ui, t in zip(self.paths, u, self.tol, strict=True)}


def design_paths(spec: Spec, command: str) -> tuple[str, ...]:
    """The fields the design factor ``k`` multiplies: varied couplings (min-Z) or droop gains (max-droop)."""
    from ...paths import join_path

    if command == "min-Z":
        names = spec.design.min_Z.vary if spec.design.min_Z.vary is not None else spec.dg_names
        return tuple(join_path(["dgs", nm, "coupling", "Z"]) for nm in names)
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    return tuple(join_path(["dgs", nm, g]) for g in which for nm in spec.dg_names)


def make_box(base: Spec, command: str, model: str, equilibrium: str | None) -> Box:
    """The :class:`Box` of the designed spec ``base`` in ``model``."""
    from ...paths import split_path
    from ...study import Varied, problem_of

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


def ray_bounds(base: Spec, command: str) -> tuple[tuple[float, float], bool]:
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


def vertices(p: int, limit: int) -> np.ndarray | None:
    """Every vertex of ``[−1, 1]^p`` (``2^p × p``), or None above ``limit`` vertices."""
    if 2 ** p > limit:
        return None
    return np.array(list(itertools.product((-1.0, 1.0), repeat=p))) if p else np.zeros((1, 0))


def corner_candidates(box: Box, k: float) -> np.ndarray:
    """Vertices to try: all of them (up to :data:`MAX_VERTICES`, :data:`MAX_VERTICES_NETWORK` on the slow
    paths), or (too many) the sign vertex of the one-at-a-time effects, its one-flip neighbours and the axis points."""
    v = vertices(box.p, MAX_VERTICES_NETWORK if box.network else MAX_VERTICES)
    if v is not None:
        return v
    axis = np.vstack([np.eye(box.p), -np.eye(box.p)])
    mg = box.margins(axis, k)
    sign = np.where(mg[: box.p] <= mg[box.p:], 1.0, -1.0)
    flips = np.tile(sign, (box.p, 1))
    flips[np.arange(box.p), np.arange(box.p)] *= -1.0
    return np.vstack([sign[None, :], flips, axis])


def _local_starts(pts: np.ndarray, mg: np.ndarray) -> list[np.ndarray]:
    """The :data:`STARTS` worst distinct candidates (starts of the local searches)."""
    starts: list[np.ndarray] = []
    for j in np.argsort(mg):
        if len(starts) == STARTS:
            break
        if all(np.max(np.abs(pts[j] - s)) > 1e-9 for s in starts):
            starts.append(pts[j])
    return starts


def _margin_with_gradient(box: Box, k: float):
    """The margin at ``u`` and its forward-difference gradient, one batch of ``p + 1`` exact margins."""
    lo, hi = -np.ones(box.p), np.ones(box.p)

    def fun(u):
        u = np.clip(u, lo, hi)
        steps = np.tile(u, (box.p + 1, 1))
        h = np.where(u + FD_STEP <= 1.0, FD_STEP, -FD_STEP)
        steps[1 + np.arange(box.p), np.arange(box.p)] += h
        vals = box.margins(steps, k)
        if not np.all(np.isfinite(vals)):
            return (float(vals[0]) if np.isfinite(vals[0]) else 1e6), np.zeros(box.p)
        return float(vals[0]), (vals[1:] - vals[0]) / h

    return fun


def worst_case(box: Box, k: float, extra: np.ndarray | None = None, seed: int = 0) -> tuple[np.ndarray, float]:
    """The worst point ``u ∈ [−1, 1]^p`` of the box for design factor ``k``, and its relative margin.

    Candidates (vertices, a uniform draw, ``extra`` points) are evaluated exactly; L-BFGS-B runs
    from the :data:`STARTS` worst with forward-difference gradients evaluated as one batch.
    """
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    cands = [np.zeros((1, box.p)), corner_candidates(box, k),
             rng.uniform(-1.0, 1.0, size=(DRAW["network" if box.network else "simplified"], box.p))]
    if extra is not None and len(extra):
        cands.append(np.atleast_2d(extra))
    pts = np.vstack(cands)
    mg = box.margins(pts, k)
    best_u, best = pts[int(np.argmin(mg))].copy(), float(np.min(mg))
    if box.p == 0 or not math.isfinite(best):
        return best_u, best
    lo, hi = -np.ones(box.p), np.ones(box.p)
    fun = _margin_with_gradient(box, k)
    for u0 in _local_starts(pts, mg):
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


def _initial_scenarios(box: Box, k0: float, initial: np.ndarray | None) -> list[np.ndarray]:
    """The nominal point, the worst vertices of the base design that are violated, and ``initial``."""
    from ..stages import TARGET_MARGIN

    S = [np.zeros(box.p)]
    corners = corner_candidates(box, k0)
    mg = box.margins(corners, k0)
    for j in np.argsort(mg)[:STARTS]:
        if mg[j] < TARGET_MARGIN:
            S.append(corners[j])
    if initial is not None:
        S.extend(np.atleast_2d(initial))
    return S


def robust_ray(box: Box, bounds: tuple[float, float], better_down: bool,
               iterations: int | None = None, initial: np.ndarray | None = None) -> RobustSearch:
    """The best design factor ``k`` whose worst margin over the box is ``≥ 0`` (scenario loop of :mod:`.robust`;
    ``iterations`` default :data:`ROBUST_ITERATIONS`)."""
    from ..search import boundary
    from ..stages import TARGET_MARGIN

    iterations = ROBUST_ITERATIONS if iterations is None else iterations
    lower, upper = bounds
    k = min(max(1.0, lower), upper)
    S = _initial_scenarios(box, k, initial)
    history = []
    worst_u, worst = np.zeros(box.p), -math.inf
    for it in range(1, iterations + 1):
        pts = np.vstack(S)

        def g(v: float, pts=pts) -> float | None:
            val = float(np.min(box.margins(pts, v)))
            return None if val == -math.inf else val

        b = boundary(g, k, lower, upper, better_down, target=TARGET_MARGIN)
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
