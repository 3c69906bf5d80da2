"""The optimiser of the modal formulation: SLSQP (BFGS Hessian) on the sorted rows, in trust boxes
(:func:`optimise_sqp`; why SLSQP and not IPOPT, an Sℓ1LP or an Sℓ1QP: docs/fleet.md, measured)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .evaluator import SQP_WINDOW, ModalEvaluator, Point, _row_of

#: iteration limit (SLSQP iterations over all rounds)
MAX_ITER = 2000


def _linear_rows(pt: Point, c):
    """Values and exact gradients of the window rows of ``pt`` (``value``, ``grad`` per row, labels)."""
    vals, grads, labels = [], [], []
    for r in pt.window:
        cl = pt.clusters[r.cluster]
        mu = complex(cl.lam[r.member])
        dmu = cl.E[r.member, r.member, :]
        val, dv = _row_of(r.kind, mu, c)
        vals.append(val)
        grads.append(dv.real * dmu.real + dv.imag * dmu.imag)
        labels.append(r.label)
    return np.array(vals), np.array(grads).reshape(len(vals), pt.x.size), labels


@dataclass
class ModalOutcome:
    x: np.ndarray
    success: bool
    status: str
    iterations: int
    evaluations: int
    seconds: float
    build_seconds: float
    multipliers: dict
    bound_multipliers: np.ndarray | None
    objective: float
    rows: int


#: SLSQP rounds, iterations per round and the first trust box (relative)
SQP_ROUNDS = 40
#: ... iterations per round, both problems. Measured on the bench's bus fleet (same session, 30 against 60): min-Z
#: at 8/12/16/20/24/32/50 DGs 2.7/3.4/7.3/9.1/12.1/23.1/36.3 s against 6.1/6.5/10.8/11.0/23.6/44.7/45.3 s, the
#: answer better at five of the seven sizes (16 DGs ΣZ/ΣZ⁰ 0.9577 against 0.9748) and worse by at most 0.12 % at
#: two; max-droop (once its rounds' ends were restored onto the rows, :func:`_restore`) at 8/12/16/20/24/32/50 DGs
#: 3.0/4.7/10.0/6.8/14.2/22.4/55.6 s against 2.3/6.7/12.4/16.4/22.1/29.1/80.9 s, mean m/m⁰ better at 20 and 50
#: DGs (1.0998 against 1.0701, 1.0932 against 1.0904), equal at 8 and 12, worse by at most 0.23 % at 16, 24, 32
SQP_ROUND_ITER = 30
SQP_BOX = 0.3
#: largest trust box (a factor 2 per round from a far start, e.g. the upper bounds; measured on the 5-DG bus:
#: a box up to 4 ended in a local optimum 1 % worse, 0.9833 against 0.9735)
SQP_BOX_MAX = 1.0
#: relative objective gain of a round below which the round counts as stalled (far below the 1 % steps of the
#: evidence). Measured with the rounds' ends restored onto the rows (:func:`_restore`), one stalled round
#: against two: 5-DG bus 0.9732674 against 0.9732670, 10 DGs 0.9953183 both, 20 DGs 0.9742916 both (the
#: second stalled round gained < 1e-6 for ~180 more points)
STALL_RTOL = 1e-5
#: ... and this many such rounds in a row end it
STALL_ROUNDS = 1
#: ... unless the round's SLSQP ended outside the rows this much better (relative): then the box shrinks
#: (at most three times from SQP_BOX) and the round runs again (far above the end-game's 1e-4..1e-3 gaps at
#: coalescing modes of the network models, where a stall is a stall)
STALL_GAP = 1e-2
#: the row count of the SQP is fixed (SLSQP): per scenario and kind, the largest values, padded far inside
_PAD = -1.0


class _SortedRows:
    """Fixed-size rows for a general NLP solver: per scenario and kind the ``K`` largest row values (``K`` the
    count at the start), sorted (continuous whatever the order of the modes), padded far inside."""

    def __init__(self, ev: ModalEvaluator, x0: np.ndarray):
        ev.window = SQP_WINDOW
        self.ev, self.n = ev, x0.size
        self.cache: dict[bytes, object] = {}
        self.last_ok = None
        pt0 = self.at(x0)
        if pt0 is None:
            raise ValueError("no operating point at the start")
        groups: dict[tuple, int] = {}
        for r in pt0.rows:
            groups[(r.scenario, r.kind)] = groups.get((r.scenario, r.kind), 0) + 1
        self.keys = sorted(groups)
        self.K = groups
        self.m = sum(groups.values())

    def at(self, x):
        key = np.asarray(x, float).tobytes()
        if key not in self.cache:
            if len(self.cache) > 6:
                self.cache.clear()
            us = self.last_ok.us if self.last_ok is not None else None
            pt = self.ev.point(np.asarray(x, float), us=us)
            self.cache[key] = pt
            if pt is not None:
                self.last_ok = pt
        return self.cache[key]

    def rows(self, x, gradients: bool = True):
        """``(values, gradients, labels)`` of the sorted rows at ``x``; without ``gradients`` (SLSQP's line
        search) the gradients are not computed (zeros)."""
        pt = self.at(x)
        if pt is None:
            raise ValueError("no operating point")
        win: dict = {}
        if gradients:
            _V, Gm, _L = _linear_rows(pt, self.ev.c)
            win = {id(r): Gm[j] for j, r in enumerate(pt.window)}
        vals, grads, labels = [], [], []
        for key in self.keys:
            sel = sorted((r for r in pt.rows if (r.scenario, r.kind) == key), key=lambda r: -r.value)[:self.K[key]]
            for r in sel:
                vals.append(r.value)
                grads.append(win.get(id(r), np.zeros(self.n)))
                labels.append(r.label)
            for _ in range(self.K[key] - len(sel)):
                vals.append(_PAD)
                grads.append(np.zeros(self.n))
                labels.append(f"padding of {key[1]} in scenario {key[0]!r}")
        return np.array(vals), np.array(grads).reshape(len(vals), self.n), labels


#: moves along the ray tried to bring a round's better but slightly violating end into the feasible set
RESTORE = (1e-6, 1e-5, 1e-4, 1e-3, 3e-3, 1e-2)


def _restore(ev: ModalEvaluator, at, x: np.ndarray, pt: Point, lbx, ubx, better_down: bool) -> None:
    """A round that ends on a better objective just outside the rows (SLSQP at its iteration limit, where
    modes coalesce on the floor: measured at 20 DGs, two rounds in a row ending at 0.9743 with the best
    verified point at 0.9978) is moved along its ray (every coupling ``×(1 + t)``, every gain ``×(1 − t)``)
    by the smallest ``t`` of :data:`RESTORE` that brings every row inside; ``at`` records it as the best
    point where it is (the points are exact evaluations, as every other)."""
    f0 = pt.f
    for t in RESTORE:
        xt = np.clip(x * (1 + t) if better_down else x * (1 - t), lbx, ubx)
        p = at(xt)
        if p is None or p.f >= f0 + 10 * t * abs(f0) + 1e-12:     # the move costs more than 10 t of the objective
            return
        if p.worst <= -0.5 * ev.target:
            return


#: factors of the start's ray scanned where the start violates a row (:func:`feasible_start`)
RAY_POINTS = 25


def feasible_start(ev: ModalEvaluator, x0: np.ndarray) -> np.ndarray:
    """``x0``, or where a row is violated there, the best point with every row inside on its ray ``s·x0``
    (``s`` scanned geometrically over the bounds, :data:`RAY_POINTS` points, then bisected toward its better
    neighbour to 1e-3): the proportional design of max-droop, the common scale of min-Z. SLSQP from an
    infeasible start in trust boxes found no feasible point (measured: per-DG max-droop of 20 DGs from the
    spec's gains, violated in damping, and from the lower bounds, violated in decay)."""
    par = ev.par
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)

    def ok(xv):
        pt = ev.point(xv, gradients=False)
        return pt if pt is not None and pt.worst <= -0.5 * ev.target else None

    if ok(x0) is not None or np.any(x0 <= 0):
        return x0
    s_lo, s_hi = float(np.max(lbx / x0)), float(np.min(ubx / x0))
    if not s_lo < s_hi:
        return x0
    ss = np.geomspace(s_lo, s_hi, RAY_POINTS)
    pts = [(s, ok(np.clip(s * x0, lbx, ubx))) for s in ss]
    good = [(s, p) for s, p in pts if p is not None]
    if not good:
        return x0
    s_b, p_b = min(good, key=lambda sp: sp[1].f)
    k = int(np.flatnonzero(ss == s_b)[0])
    f_near = [ss[j] for j in (k - 1, k + 1) if 0 <= j < ss.size and pts[j][1] is None]
    if f_near:               # the better side is the violated neighbour: bisect toward it (in log s)
        bad = min(f_near, key=lambda s: float(ev.f_fun(np.clip(s * x0, lbx, ubx))[0]))
        for _ in range(12):
            mid = math.sqrt(s_b * bad)
            p = ok(np.clip(mid * x0, lbx, ubx))
            if p is not None and p.f < p_b.f:
                s_b, p_b = mid, p
            else:
                bad = mid
            if abs(math.log(bad / s_b)) < 1e-3:
                break
    return np.clip(s_b * x0, lbx, ubx)


class _Problem:
    """The SLSQP callbacks on :class:`_SortedRows` and the best point with every row at ``−target/2``."""

    def __init__(self, ev: ModalEvaluator, sr: _SortedRows, x0: np.ndarray):
        self.ev, self.sr, self.n = ev, sr, x0.size
        self.best = None
        self.at(x0)
        if self.best is None:
            self.best = sr.at(x0)

    def at(self, x):
        pt = self.sr.at(x)
        if (pt is not None and pt.worst <= -0.5 * self.ev.target
                and (self.best is None or pt.f < self.best.f)):
            self.best = pt
        return pt

    def fun(self, x):
        pt = self.at(x)
        return pt.f if pt is not None else 1e6

    def jac(self, x):
        pt = self.at(x)
        return pt.df if pt is not None else np.zeros(self.n)

    def cfun(self, x):
        try:
            return -self.ev.target - self.sr.rows(x, gradients=False)[0]
        except ValueError:
            return np.full(self.sr.m, -10.0)

    def cjac(self, x):
        try:
            return -self.sr.rows(x)[1]
        except ValueError:
            return np.zeros((self.sr.m, self.n))


def optimise_sqp(ev: ModalEvaluator, x0: np.ndarray, max_iter: int = MAX_ITER, max_seconds: float | None = None,
                 max_points: int | None = None) -> ModalOutcome:
    """SQP with a BFGS Hessian (SLSQP) on the sorted rows of :class:`_SortedRows`, in trust boxes.

    Each round runs SLSQP from the best feasible point so far within the box ``x/(1+δ) ≤ x' ≤ x·(1+δ)``
    (and the bounds): far from the optimum the linearised rows of a mode that is not yet near its floor
    mislead a full SQP step by orders of magnitude (measured at 20 DGs from the upper bound: violations of
    70 natural sizes), the box keeps every round where the model holds. The box grows when a round ends on
    it, shrinks when a round finds nothing better; converged when SLSQP converges inside the box. A round is
    not started past ``max_seconds`` or ``max_points`` design points (``ev.evaluations`` from here on).
    """
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    par = ev.par
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)
    x0 = np.clip(np.asarray(x0, float), lbx, ubx)
    try:
        sr = _SortedRows(ev, x0)
    except ValueError:
        return ModalOutcome(x0, False, "no operating point at the start", 0, ev.evaluations,
                            time.perf_counter() - t0, 0.0, {}, None, math.nan, 0)
    pb = _Problem(ev, sr, x0)
    delta, iters, status, success = SQP_BOX, 0, "round limit", False
    stalls = 0
    res = None
    e0 = ev.evaluations
    for _round in range(SQP_ROUNDS):
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            status = "time limit"
            break
        if max_points is not None and ev.evaluations - e0 >= max_points:
            status = "point limit"
            break
        if iters >= max_iter:
            status = "iteration limit"
            break
        xb, f_before = pb.best.x, pb.best.f
        lo = np.maximum(lbx, xb / (1 + delta))
        hi = np.minimum(ubx, xb * (1 + delta))
        if _corner_step(pb, lo, hi):
            iters += 1                                  # one step, one design point
            delta = min(2 * delta, SQP_BOX_MAX)         # as a round that ends on its box with a gain
            continue
        res = minimize(pb.fun, xb, jac=pb.jac, bounds=list(zip(lo, hi, strict=True)),
                       constraints=[{"type": "ineq", "fun": pb.cfun, "jac": pb.cjac}], method="SLSQP",
                       options={"maxiter": SQP_ROUND_ITER, "ftol": 1e-12})
        iters += int(res.nit)
        xr = np.clip(res.x, lo, hi)
        ptr = pb.at(xr)
        if ptr is not None and ptr.worst > -0.5 * ev.target and ptr.f < pb.best.f:
            _restore(ev, pb.at, xr, ptr, lbx, ubx, par.better_down)
        inside = np.all((xr > lo * (1 + 1e-6)) | (lo <= lbx)) and np.all((xr < hi * (1 - 1e-6)) | (hi >= ubx))
        gain = f_before - pb.best.f
        if (res.success and inside and ptr is not None and ptr.worst <= -0.5 * ev.target
                and gain <= 1e-9 * (1 + abs(f_before))):
            status, success = "converged", True
            break
        stalls = stalls + 1 if gain <= STALL_RTOL * (1 + abs(f_before)) else 0
        if (stalls and ptr is not None and ptr.worst > -0.5 * ev.target
                and f_before - ptr.f > STALL_GAP * (1 + abs(f_before)) and delta > SQP_BOX * 0.3**3):
            # no feasible gain, but SLSQP ended far better outside the rows: the linearised rows misled the
            # round (measured on 8 DGs, simplified: 0.617 outside against 0.795 feasible, stall declared
            # there); the next round from the same point in a box 0.3 times as large
            delta *= 0.3
            stalls = 0
            continue
        if stalls >= STALL_ROUNDS:
            # STALL_ROUNDS rounds in a row gained less than STALL_RTOL (far below the 1 % of the evidence)
            # (where modes coalesce on the floor the rows are not differentiable and SLSQP ends its rounds on a
            # failed line search instead of a KKT test); the 1 % steps of problems._optimality then decide
            status, success = "converged (no decrease within the trust box)", True
            break
        if gain > 0 and not inside:
            delta = min(2 * delta, SQP_BOX_MAX)
        elif gain <= 1e-12:
            delta *= 0.3
            if delta < 1e-6:
                status, success = "box collapsed", bool(res.success)
                break
    pt = pb.best
    if pt.worst > -0.5 * ev.target:
        success, status = False, f"{status}; no point found with every row at -{ev.target:.0e}"
    mult, bound = _multipliers(sr, res, pt)
    return ModalOutcome(pt.x, success, status, iters, ev.evaluations, time.perf_counter() - t0, 0.0, mult,
                        bound, pt.f, sr.m)


def _corner_step(pb: _Problem, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether the box's corner in the objective's descent direction (every coupling at ``x/(1+δ)`` for min-Z,
    every gain at ``x·(1+δ)`` for max-droop) has every row inside; then it is the best point (one design
    point). Far from the floors the rows have no gradient within the window and a round's SLSQP walks to that
    very corner (measured at 50 DGs from the upper bounds: five rounds of 22-28 iterations, 13.7 s, each
    ending on its corner, the objective halved a round); where the corner violates a row, the round runs."""
    df = pb.best.df
    corner = np.where(df > 0, lo, np.where(df < 0, hi, pb.best.x))
    if np.array_equal(corner, pb.best.x):
        return False
    pt = pb.at(corner)
    return pt is not None and pb.best is pt


def _multipliers(sr: _SortedRows, res, pt: Point) -> tuple[dict[str, float], np.ndarray | None]:
    """SLSQP's multipliers of the last round by row label (largest per label) and the bounds' multipliers."""
    mult: dict[str, float] = {}
    lam = getattr(res, "multipliers", None) if res is not None else None
    try:
        _v, g, labels = sr.rows(pt.x)
    except ValueError:
        return mult, None
    if lam is None or np.size(lam) != len(labels):
        return mult, None
    lam = np.asarray(lam, float)
    for lab, v in zip(labels, lam, strict=True):
        if not lab.startswith("padding"):
            mult[lab] = max(mult.get(lab, 0.0), float(v))
    return mult, -(pt.df + lam @ g)
