"""Polish of a smoothed-abscissa answer onto the exact constraint boundary, one DG at a time.

The ``ssa`` rows of :mod:`.ssa` bound the spectral abscissa from above (``α_ε > α``), so an ``ssa``
answer sits a little inside the exact feasible set: measured on fleets of 5-20 DGs, the worst damping
ratio ends at 0.1002-0.1017 for a floor of 0.1, and the 1 % optimality step of
:func:`lvmg_design.design.evidence.optimality` on one DG alone still meets the constraints, so the
answer could not be called ``solved``. This module moves it onto the exact boundary, on the exact
margins (:func:`lvmg_design.certify.worst_constraint`: eigenvalues of every scenario's ``A_r``, with the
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
:data:`lvmg_design.design.stages.TARGET_MARGIN` (the feasible end of each bracket), so the
polish never leaves the feasible set and never worsens the objective. It is a coordinate-wise
(Gauss-Seidel) boundary search, not an optimiser: from the ``ssa`` answer, which is already close
to a KKT point of the smoothed problem, it closes the conservative gap; the optimality evidence
(the 1 % step test) is then checked independently by the caller, and only that decides ``solved``.

:func:`coordinate_polish` is the per-DG polish of the driver (:func:`lvmg_design.design.stages.coordinate_stage`):
the DGs whose 1 % step of the optimality evidence still meets the constraints, each moved alone onto its
own boundary by the one boundary search (:func:`lvmg_design.design.search.boundary`, brentq to its
relative tolerance). Unlike the sweeps above it visits only the DGs the evidence names, and its caller
retreats only the moved DGs' own coordinates (not the whole ray) where the verification needs a hair
of margin, so a retreat does not loosen every other DG's 1 % step again.
"""

from __future__ import annotations

import time

import numpy as np

from .records import PolishSummary

#: brentq's relative tolerance on the factor: far below the 1 % optimality step (the evidence it must pass)
RTOL = 1e-7
#: coordinate sweeps at most: a later DG's move can loosen an earlier one's 1 % step (measured on the 20-DG
#: feeder min-Z: after one sweep that moved 4 DGs, 6 others' 1 % steps met the constraints again); a sweep
#: in which no DG moves ends them (it costs one evaluation per DG; measured: 3 sweeps on the 50-DG bus min-Z)
SWEEPS = 10
#: the first trial factor of a 1-D search: the 1 % optimality step of evidence.optimality (the step test)
FIRST_STEP = 0.01


def _search(margin, target: float, f_max: float, m_now: float) -> tuple[float, float, int]:
    """Largest feasible factor ``f ∈ [1, f_max]`` of a 1-D move (``f = 1`` feasible with margin ``m_now``):
    :func:`lvmg_design.design.search.expand` from the 1 % step :data:`FIRST_STEP`, brentq to :data:`RTOL`."""
    from .search import expand

    return expand(margin, target, f_max, m_now, FIRST_STEP, RTOL)


def _moved(par, base: np.ndarray, idx: np.ndarray, f: float) -> np.ndarray:
    """``base`` with the variables ``idx`` moved by the factor ``f ≥ 1`` toward the better objective (clipped)."""
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)
    out = base.copy()
    out[idx] = np.clip(base[idx] / f if par.better_down else base[idx] * f, lbx[idx], ubx[idx])
    return out


def _f_limit(par, base: np.ndarray, idx: np.ndarray) -> float:
    """The factor at which the first variable of ``idx`` reaches its bound on the better side."""
    b = base[idx]
    lim = (b / np.maximum(np.asarray(par.lbx, float)[idx], 1e-300)) if par.better_down else (
        np.asarray(par.ubx, float)[idx] / np.maximum(b, 1e-300))
    return float(np.max(lim)) if lim.size else 1.0


def group_indices(par, n: int, grp: str) -> np.ndarray:
    """The design variables of the DG group ``grp`` (``x<k>`` where the parametrisation names no groups)."""
    groups = list(par.groups) if par.groups is not None else [f"x{k}" for k in range(n)]
    return np.array([j for j, g in enumerate(groups) if g == grp], dtype=int)


def coordinate_polish(ev, x: np.ndarray, names, target: float, deadline: float
                      ) -> tuple[np.ndarray, list, list, int, bool]:
    """Each DG group of ``names`` moved alone onto its own boundary, in turn (Gauss-Seidel), from a feasible ``x``.

    Per group, :func:`lvmg_design.design.search.boundary` on the factor ``f ∈ [1, f_bound]`` of that
    group's variables (``x/f`` for min-Z, ``x·f`` for max-droop; ``f_bound`` where the first of them reaches
    its bound) on ``ev.margin`` (``≥ target`` feasible): the feasible end of the final brentq bracket, so
    every accepted point meets the constraints with margin ``target`` and the objective only improves.
    ``deadline``: a ``time.perf_counter()`` value past which no further group is started.

    A moved group whose 1 % step of the evidence (:func:`lvmg_design.design.evidence.optimality_steps`) still
    meets the constraints right after its own move is *weak*: its step moves the margin by less than
    ``target`` there, so no search to this target makes it break (measured on the 50-DG bus min-Z in the
    simplified model: of 35 loose DGs, whose 1 % steps move the margin by < 1e-6, one moved a hair and
    stayed loose, the 34 others not moved at all).

    Returns ``(x, the groups moved, the weak groups among them, margin evaluations, whether the deadline
    stopped it)``.
    """
    from .evidence import OPTIMALITY_STEP
    from .search import boundary

    par = ev.par
    x = np.asarray(x, float).copy()
    moved, weak, evals = [], [], 0
    for grp in names:
        if time.perf_counter() > deadline:
            return x, moved, weak, evals, True
        idx = group_indices(par, x.size, grp)
        f_max = _f_limit(par, x, idx)
        if idx.size == 0 or f_max <= 1.0 + 1e-12:
            continue
        b = boundary(lambda f, idx=idx, base=x: ev.margin(_moved(par, base, idx, f)), 1.0, 1.0, f_max,
                     better_down=False, target=target)
        evals += b.evaluations
        if b.value is not None and b.value > 1.0:
            x = _moved(par, x, idx, b.value)
            moved.append(grp)
            step = 1.0 / (1.0 - OPTIMALITY_STEP) if par.better_down else 1.0 + OPTIMALITY_STEP
            if _f_limit(par, x, idx) > 1.0 + 1e-12 and ev.margin(_moved(par, x, idx, step)) >= 0:
                weak.append(grp)
            evals += 1
    return x, moved, weak, evals, False


def polish(ev, x: np.ndarray, target: float, budget_seconds: float) -> tuple[np.ndarray, PolishSummary]:
    """``x`` moved onto the exact boundary (module docstring), within ``budget_seconds``.

    ``ev``: the :class:`lvmg_design.design.evaluator.Evaluator` of the model the boundary is in (its
    ``margin`` is the exact one, ``-inf`` without an operating point).

    Returns the polished variables (feasible, objective no worse) and the summary
    (:class:`lvmg_design.design.records.PolishSummary`, the JSON ``solver.polish``): the evaluations,
    seconds, ray factor, how many DG groups moved, and whether the budget ran out before every group
    was visited.
    """
    t0 = time.perf_counter()
    par = ev.par
    x = np.asarray(x, float).copy()
    groups = list(par.groups) if par.groups is not None else [f"x{k}" for k in range(x.size)]
    evals = 0

    def m_of(xv: np.ndarray) -> float:
        nonlocal evals
        evals += 1
        return ev.margin(xv)

    def moved(base: np.ndarray, idx: np.ndarray, f: float) -> np.ndarray:
        return _moved(par, base, idx, f)

    def f_limit(base: np.ndarray, idx: np.ndarray) -> float:
        return _f_limit(par, base, idx)

    m_now = m_of(x)
    info = PolishSummary(start_margin=m_now)
    if not m_now >= 0:
        info.evaluations, info.seconds, info.note = evals, time.perf_counter() - t0, "start not feasible: not polished"
        return x, info
    all_idx = np.arange(x.size)
    f, m_f, _n = _search(lambda v: m_of(moved(x, all_idx, v)), target, f_limit(x, all_idx), m_now)
    if f > 1.0:
        x, m_now = moved(x, all_idx, f), m_f
    info.ray_factor = f
    x_ray = x.copy()
    info.sweeps = 0
    for _sweep in range(SWEEPS):
        moved_now = 0
        info.sweeps += 1
        for grp in dict.fromkeys(groups):
            if time.perf_counter() - t0 > budget_seconds:
                info.budget_exhausted = True
                break
            idx = np.array([j for j, g_ in enumerate(groups) if g_ == grp])
            info.groups_visited += 1
            f, m_f, _n = _search(lambda v, idx=idx, base=x: m_of(moved(base, idx, v)), target, f_limit(x, idx),
                                 m_now)
            if f > 1.0:
                x, m_now = moved(x, idx, f), m_f
                moved_now += 1
        info.groups_moved += moved_now
        if moved_now == 0 or info.budget_exhausted:
            break
    info.evaluations, info.seconds, info.final_margin = evals, time.perf_counter() - t0, m_now
    info.coordinate_change = float(np.max(np.abs(np.log(x / x_ray)))) if np.all(x_ray > 0) else None
    return x, info
