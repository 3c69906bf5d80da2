"""Polish of a smoothed-abscissa answer onto the exact constraint boundary, one DG at a time.

The ``ssa`` rows of :mod:`.ssa` bound the spectral abscissa from above (``α_ε > α``), so an ``ssa``
answer sits a little inside the exact feasible set: measured on fleets of 5-20 DGs, the worst damping
ratio ends at 0.1002-0.1017 for a floor of 0.1, and the 1 % optimality step of
:func:`lvmg_design.design.problems._optimality` on one DG alone still meets the constraints, so the
answer could not be called ``solved``. This module moves it onto the exact boundary, on the exact
margins (:func:`lvmg_design.certify.worst_margin`: eigenvalues of every scenario's ``A_r``, with the
``constraints.damping_modes`` rule of :func:`lvmg_design.constraints.damping_modes`):

1. **ray**: every variable together, ``x·f`` toward the better objective (``f < 1`` for min-Z, ``f > 1``
   for max-droop, clipped to the bounds), to the boundary by brentq on the smallest relative margin;
2. **coordinates**: per DG (its variables together, as the optimality step moves them), the same 1-D
   search on that DG's factor alone. A DG whose 1 % step already breaks a constraint from the current point
   costs one evaluation and is left where it is (it is at the boundary of its own direction to 1 %).
   Sweeps repeat (at most :data:`SWEEPS`) until one moves no DG.

What it cannot do: a DG so weakly coupled to the binding mode that a 1 % step moves the margin by less
than the target stays unproven (measured on the 50-DG bus min-Z: 35 of 50 DGs); an optimum would trade
margin between DGs, which a one-DG search does not.

Each accepted point meets the exact constraints with relative margin at least
:data:`lvmg_design.design.problems.TARGET_MARGIN` (the feasible end of each bracket), so the
polish never leaves the feasible set and never worsens the objective. It is a coordinate-wise
(Gauss-Seidel) boundary search, not an optimiser: from the ``ssa`` answer, which is already close
to a KKT point of the smoothed problem, it closes the conservative gap; the optimality evidence
(the 1 % step test) is then checked independently by the caller, and only that decides ``solved``.
"""

from __future__ import annotations

import math
import time

import numpy as np

#: brentq's relative tolerance on the factor: far below the 1 % optimality step (the evidence it must pass)
RTOL = 1e-7
#: coordinate sweeps at most: a later DG's move can loosen an earlier one's 1 % step (measured on the 20-DG
#: feeder min-Z: after one sweep that moved 4 DGs, 6 others' 1 % steps met the constraints again); a sweep
#: in which no DG moves ends them (it costs one evaluation per DG; measured: 3 sweeps on the 50-DG bus min-Z)
SWEEPS = 10
#: the first trial factor of a 1-D search: the 1 % optimality step of problems._optimality (the step test)
FIRST_STEP = 0.01


def _search(margin, target: float, f_max: float, m_now: float) -> tuple[float, float, int]:
    """Largest feasible factor ``f ∈ [1, f_max]`` of a 1-D move (``f = 1`` feasible with margin ``m_now``).

    ``margin(f)``: smallest relative margin (None: no operating point). Tries ``1 + FIRST_STEP``; when it
    breaks a constraint and ``m_now`` is already within 1e-4 of the boundary the move stops there (one
    evaluation); otherwise the step doubles until a constraint breaks or ``f_max`` is reached, then
    brentq locates ``margin = target`` to :data:`RTOL`. Returns ``(f, margin at f, evaluations)``.
    """
    from scipy.optimize import brentq

    count = 0
    cache: dict[float, float] = {}

    def g(f: float) -> float:
        nonlocal count
        if f not in cache:
            count += 1
            v = margin(f)
            cache[f] = -1.0 if v is None or not math.isfinite(v) else float(v)
        return cache[f]

    if f_max <= 1.0 + 1e-12:
        return 1.0, m_now, 0
    good, m_good = 1.0, m_now
    step = FIRST_STEP
    while True:
        f = min(1.0 + step, f_max)
        if g(f) >= target:
            good, m_good = f, g(f)
            if f >= f_max:
                return good, m_good, count
            step *= 2.0
            continue
        bad = f
        break
    if good == 1.0 and m_now <= 1e-4 and bad <= 1.0 + FIRST_STEP:
        return good, m_good, count            # on the boundary already: the 1 % step breaks it
    try:
        root = brentq(lambda v: g(v) - target, good, bad, xtol=RTOL * bad, rtol=RTOL)
    except ValueError:
        return good, m_good, count
    # the feasible end: the root itself or a hair toward the feasible side
    for k in (0.0, 1.0, 10.0, 100.0):
        cand = max(root * (1.0 - k * RTOL), good)
        if g(cand) >= target:
            return cand, g(cand), count
    return good, m_good, count


def polish(spec, par, x: np.ndarray, model: str, method: str | None, target: float,
           budget_seconds: float, margin=None) -> tuple[np.ndarray, dict]:
    """``x`` moved onto the exact boundary (module docstring), within ``budget_seconds``; ``margin(x)``:
    the measure of ``worst_margin`` on the applied spec where one is at hand (the modal evaluator's).

    Returns the polished variables (feasible, objective no worse) and a summary for ``solver["polish"]``:
    the evaluations, seconds, ray factor, how many DG groups moved, the relative objective change,
    and whether the budget ran out before every group was visited.
    """
    from ..certify import worst_margin
    from ..errors import IllConditioned

    t0 = time.perf_counter()
    x = np.asarray(x, float).copy()
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)
    down = par.better_down
    groups = list(par.groups) if par.groups is not None else [f"x{k}" for k in range(x.size)]
    evals = 0

    def m_of(xv: np.ndarray) -> float:
        nonlocal evals
        evals += 1
        if margin is not None:
            m = margin(xv)
            return -1.0 if m is None else m
        try:
            return worst_margin(par.apply(spec, xv), model, method)
        except IllConditioned:
            # no verdict is possible there (an eigenvalue straddles a floor within its accuracy; measured on the
            # 20-DG feeder at the boundary): not a point the polish may move to
            return -1.0

    def moved(base: np.ndarray, idx: np.ndarray, f: float) -> np.ndarray:
        out = base.copy()
        out[idx] = np.clip(base[idx] / f if down else base[idx] * f, lbx[idx], ubx[idx])
        return out

    def f_limit(base: np.ndarray, idx: np.ndarray) -> float:
        """The factor at which the first variable of ``idx`` reaches its better bound."""
        b = base[idx]
        lim = (b / np.maximum(lbx[idx], 1e-300)) if down else (ubx[idx] / np.maximum(b, 1e-300))
        return float(np.max(lim)) if lim.size else 1.0

    m_now = m_of(x)
    info = {"evaluations": 0, "seconds": 0.0, "ray_factor": 1.0, "groups_moved": 0, "groups_visited": 0,
            "budget_exhausted": False, "start_margin": m_now}
    if not m_now >= 0:
        info.update(evaluations=evals, seconds=time.perf_counter() - t0, note="start not feasible: not polished")
        return x, info
    all_idx = np.arange(x.size)
    f, m_f, _n = _search(lambda v: m_of(moved(x, all_idx, v)), target, f_limit(x, all_idx), m_now)
    if f > 1.0:
        x, m_now = moved(x, all_idx, f), m_f
    info["ray_factor"] = f
    x_ray = x.copy()
    info["sweeps"] = 0
    for _sweep in range(SWEEPS):
        moved_now = 0
        info["sweeps"] += 1
        for grp in dict.fromkeys(groups):
            if time.perf_counter() - t0 > budget_seconds:
                info["budget_exhausted"] = True
                break
            idx = np.array([j for j, g_ in enumerate(groups) if g_ == grp])
            info["groups_visited"] += 1
            f, m_f, _n = _search(lambda v, idx=idx, base=x: m_of(moved(base, idx, v)), target, f_limit(x, idx),
                                 m_now)
            if f > 1.0:
                x, m_now = moved(x, idx, f), m_f
                moved_now += 1
        info["groups_moved"] += moved_now
        if moved_now == 0 or info["budget_exhausted"]:
            break
    info.update(evaluations=evals, seconds=time.perf_counter() - t0, final_margin=m_now,
                coordinate_change=float(np.max(np.abs(np.log(x / x_ray)))) if np.all(x_ray > 0) else None)
    return x, info
