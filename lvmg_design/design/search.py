"""One-dimensional searches of the design engine: one boundary search, one retreat helper.

Every search along one parameter in the package goes through this module (issue 20, item 2):

- :func:`root`: brentq on a sign change, ``None`` where the bracket has none. ``check``'s binding
  factor, ``sweep``'s stability boundaries and :func:`lvmg_design.certify.bracket` use it directly;
- :func:`boundary`: the best feasible value of one parameter (geometric steps from a start until the
  margin changes sign, brentq, the feasible end of the final bracket, bisection where the operating point
  ceases to exist). The one-parameter designs (common scale, proportional droop), the move of a design
  along its ray (:func:`lvmg_design.design.continuation.repair`) and the robust factor search use it;
- :func:`expand`: the same boundary from a feasible point outward with doubling steps (the coordinate
  moves of :mod:`.polish`);
- :func:`retreat`: "step back toward the feasible side until the verification passes", the round-off guard
  after every search: a design exactly on the boundary (relative margin ~1e-6) can fail the Lyapunov
  certificate, so the answer is moved by the relative steps of :data:`RETREAT_STEPS` along a direction the
  caller gives (the ray of the design, or toward a verified start) until it verifies.

Margins: a margin function returns the smallest relative constraint margin (``≥ 0`` feasible; the one
definition is :func:`lvmg_design.design.evaluator.worst_constraint`), and ``-inf`` where no operating
point exists (:data:`NO_POINT`). brentq cannot take ``-inf``: it sees :data:`FAILED` there instead (a
plainly violated finite value), and :func:`boundary` bisects where the operating point ends.

The module is pure numerics (scipy): no model, no spec. It is imported lazily by ``certify``, ``check`` and
``sweep`` (which sit below :mod:`lvmg_design.design` in the import graph).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

#: the margin of a point without an operating point (one failure value for every margin function)
NO_POINT = -math.inf
#: what brentq sees where no operating point exists: a finite, plainly violated margin
FAILED = -1.0
#: geometric step of the one-parameter search (as ``check``'s binding factor)
STEP = 1.25
#: brentq's relative tolerance of :func:`boundary`
RTOL = 1e-9
#: relative steps of :func:`retreat`: first the point itself, then ever larger moves to the feasible side
#: (the largest 0.1 %: a boundary answer that needs more than that is not round-off). Measured: a ray point
#: with relative margin 1e-6 in network-dynamic fails the certificate, 1e-5 of the ray passes (10-DG bus)
RETREAT_STEPS = (0.0, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)


def failed(m: float | None) -> bool:
    """True where a margin says "no operating point" (``-inf``; ``None`` of an older caller too)."""
    return m is None or m == NO_POINT


def finite(m: float | None) -> float:
    """The margin brentq may see: :data:`FAILED` for a point without an operating point or a non-finite value."""
    return FAILED if m is None or not math.isfinite(m) else float(m)


def root(h: Callable[[float], float], a: float, b: float, *, xtol: float, rtol: float,
         maxiter: int = 100) -> float | None:
    """brentq root of ``h`` in ``[a, b]`` (``a < b``); None where ``h(a)`` and ``h(b)`` have the same sign."""
    from scipy.optimize import brentq

    try:
        return float(brentq(h, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter))
    except ValueError:
        return None


def feasible_end(ok: Callable[[float], bool], r: float, good: float, rtol: float,
                 hairs: Sequence[float] = (1.0, 10.0, 100.0, 1000.0)) -> float | None:
    """The brentq root ``r`` if feasible, else ``r`` moved a hair (``k·rtol·|r|``) toward ``good``; None if
    none of the hairs is feasible."""
    if ok(r):
        return r
    for k in hairs:
        cand = r + (good - r) * min(1.0, k * rtol * abs(r) / max(abs(good - r), 1e-300))
        if ok(cand):
            return cand
    return None


@dataclass
class Boundary:
    """Answer of a one-parameter search: the best feasible value (or None: none within the bounds).

    Attributes
    ----------
    value
        The best feasible value (feasible end of the final bracket), None where none is feasible.
    at_bound
        The value is the bound on the better side (the constraints do not bind).
    root
        brentq's root (None where the bracket never closed).
    evaluations
        Margin evaluations (distinct values).
    seconds
        Wall time of the search.
    best
        Where none is feasible: the value tried with the largest margin (where the constraints come closest).
    note
        Why the search ended where it did, in words.
    """

    value: float | None
    at_bound: bool
    root: float | None
    evaluations: int
    seconds: float
    best: float
    note: str = ""


class _Cached:
    """A margin function evaluated once per value (the count is of distinct values)."""

    def __init__(self, margin: Callable[[float], float | None]):
        self.margin = margin
        self.values: dict[float, float] = {}

    def __call__(self, v: float) -> float:
        if v not in self.values:
            m = self.margin(v)
            self.values[v] = NO_POINT if m is None else m
        return self.values[v]


def boundary(margin: Callable[[float], float | None], start: float, lower: float, upper: float,
             better_down: bool, target: float = 0.0, step: float = STEP, rtol: float = RTOL) -> Boundary:
    """The best feasible value of one parameter in ``[lower, upper]`` (``margin(v) ≥ target`` feasible).

    ``better_down``: smaller values are better (min-Z), else larger (max-droop). From ``start`` the search
    steps geometrically (×``step``) toward better values while feasible, or toward worse ones until
    feasible, then locates the boundary with brentq to ``rtol`` relative (or by bisection where the
    operating point ceases to exist) and returns the feasible end of the final bracket, so the answer
    itself meets the constraints.
    """
    t0 = time.perf_counter()
    g = _Cached(margin)

    def ok(v: float) -> bool:
        return g(v) >= target

    def move(v: float, better: bool) -> float:
        up = (not better_down) if better else better_down
        return min(max(v * step if up else v / step, lower), upper)

    best_end, worst_end = (lower, upper) if better_down else (upper, lower)
    v = min(max(start, lower), upper)

    def done(value, at_bound, r=None, note=""):
        tried = [x for x, m in g.values.items() if not failed(m)]
        best = max(tried, key=lambda x: g.values[x]) if value is None and tried else v
        return Boundary(value, at_bound, r, len(g.values), time.perf_counter() - t0, best, note)

    good, bad = (v, None) if ok(v) else (None, v)
    while bad is None:                    # feasible: toward better values until a constraint breaks
        if good == best_end:
            return done(good, True, note="the answer is on its bound")
        nv = move(good, True)
        good, bad = (nv, None) if ok(nv) else (good, nv)
    while good is None:                   # infeasible: toward worse values until the constraints hold
        if bad == worst_end:
            return done(None, False, note="no value within the bounds meets the constraints")
        nv = move(bad, False)
        good, bad = (nv, bad) if ok(nv) else (None, nv)
    r = None
    if not failed(g(bad)):
        lo_, hi_ = sorted((good, bad))
        r = root(lambda x: g(x) - target if not failed(g(x)) else FAILED, lo_, hi_,
                 xtol=rtol * hi_, rtol=rtol)
        if r is not None:
            end = feasible_end(ok, r, good, rtol)
            good = end if end is not None else good
            bad = r if not ok(r) else bad
    # the operating point ceases to exist between them (or brentq left a wide bracket): bisect
    while abs(math.log(bad / good)) > 1e-8 and (r is None or not ok(good)):
        mid = math.sqrt(good * bad)
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return done(good, False, r=r if r is not None else good)


def expand(margin: Callable[[float], float | None], target: float, f_max: float, m_now: float,
           first: float, rtol: float) -> tuple[float, float, int]:
    """Largest feasible factor ``f ∈ [1, f_max]`` of a move from a feasible point (``f = 1``, margin ``m_now``).

    Tries ``1 + first``; when that breaks a constraint and ``m_now`` is already within 1e-4 of the boundary
    the move stops there (one evaluation); otherwise the step doubles until a constraint breaks or ``f_max``
    is reached, then brentq locates ``margin = target`` to ``rtol`` and the feasible end is returned
    (:func:`feasible_end`). Returns ``(f, margin at f, evaluations)``.
    """
    g = _Cached(lambda f: finite(margin(f)))
    if f_max <= 1.0 + 1e-12:
        return 1.0, m_now, 0
    good, m_good, step = 1.0, m_now, first
    while True:
        f = min(1.0 + step, f_max)
        if g(f) < target:
            bad = f
            break
        good, m_good = f, g(f)
        if f >= f_max:
            return good, m_good, len(g.values)
        step *= 2.0
    if good == 1.0 and m_now <= 1e-4 and bad <= 1.0 + first:
        return good, m_good, len(g.values)            # on the boundary already: the first step breaks it
    r = root(lambda v: g(v) - target, good, bad, xtol=rtol * bad, rtol=rtol)
    if r is None:
        return good, m_good, len(g.values)
    end = feasible_end(lambda v: g(v) >= target, r, good, rtol, hairs=(1.0, 10.0, 100.0))
    return (end, g(end), len(g.values)) if end is not None else (good, m_good, len(g.values))


@dataclass
class Retreat:
    """Outcome of :func:`retreat`: the last point tried and its verification.

    Attributes
    ----------
    step
        The relative step of the last point tried (of :data:`RETREAT_STEPS`).
    x
        That point (None where ``stop`` ended the retreat before any point was verified).
    verification
        Its verification (``.passed``), None where none was run.
    tries
        Points verified.
    """

    step: float
    x: Any
    verification: Any
    tries: int

    @property
    def passed(self) -> bool:
        return self.verification is not None and bool(self.verification.passed)


def verified_or_none(verify: Callable[[Any], Any], x):
    """``verify(x)``, or None where no verdict is possible there (:class:`lvmg_design.errors.IllConditioned`:
    an eigenvalue straddles a floor within its accuracy, measured at the boundary of the 20-DG feeder):
    such a point is not a verified one, and a retreat goes further in."""
    from ..errors import IllConditioned

    try:
        return verify(x)
    except IllConditioned:
        return None


def retreat(point: Callable[[float], Any], verify: Callable[[Any], Any], steps: Sequence[float] = RETREAT_STEPS,
            stop: Callable[[Any], bool] | None = None, once: bool = False) -> Retreat:
    """Step back toward the feasible side until the verification passes (the round-off guard of every search).

    Parameters
    ----------
    point
        ``point(t)``: the candidate at relative step ``t`` (``t = 0`` the answer itself), e.g. the design's
        ray ``x·(1 ± t)`` or ``x + t·(x_start − x)`` toward a verified start.
    verify
        ``verify(x)``: an object with ``.passed`` (a :class:`lvmg_design.certify.Verification`).
    steps
        The relative steps, in order (default :data:`RETREAT_STEPS`).
    stop
        ``stop(x)``: end the retreat before verifying ``x`` (e.g. the objective became worse than the
        design the retreat should improve on).
    once
        Verify the answer itself only (no feasible direction to retreat along).
    """
    out = Retreat(0.0, None, None, 0)
    for t in steps[:1] if once else steps:
        x = point(t)
        if stop is not None and stop(x):
            break
        out = Retreat(t, x, verified_or_none(verify, x), out.tries + 1)
        if out.passed:
            break
    return out
