"""IPOPT on the smoothed-spectral-abscissa NLP by continuation in ε (the stages of :mod:`.ssa`).

:func:`solve` takes the NLP (:class:`Problem`: variables, objective, other constraints, bounds, start
and the :class:`lvmg_design.design.ssa.Block` of each scenario) and :class:`StageOptions`, and runs one
IPOPT stage per ``ε_rel`` of :data:`STAGES`, each from the previous stage's
answer (a stage that stops leaves the previous, conservative and feasible, answer).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .callback import CALLBACK_ROWS, ipopt_stage
from .records import StageStatus

#: IPOPT stages in ε_rel (``trace P / k = 1/ε_rel``), each started from the previous stage's answer (x only,
#: :data:`WARM_MULTIPLIERS`); a stage that stops leaves the previous, conservative and feasible, answer.
#: Measured (per-DG min-Z, benchmarks/bench_design.py fleets and 20 nearly identical DGs): one stage at 1e-3
#: from the upper bound solves 5 and 10 DGs but not 20; 1e-4 alone stalls at 10; 1e-1 alone solves the 20
#: identical DGs in 9 iterations but leaves ζ = 0.13 for a floor of 0.1. The continuation below solves all
#: of them, 20 identical DGs ending at ζ = 0.1006 (its 1e-3 stage stalls there: kept 3e-3)
STAGES: tuple[float, ...] = (1e-1, 3e-2, 1e-2, 3e-3, 1e-3)

#: a later stage starts from the previous stage's x with its multipliers and a small barrier (True) or
#: from its x alone (False)
WARM_MULTIPLIERS = False

#: iteration limit of every stage after the first (a refinement: when it stops, the previous stage's
#: answer, conservative and feasible, is kept). Measured on the 20 nearly identical DGs of
#: tests/test_design_ssa.py: the stages 0.1 ... 3e-3 converge in 9-18 iterations each, the 1e-3 stage
#: stalls (modes coalesce within its smoothing band) and would spend 500 iterations for nothing
REFINE_MAX_ITER = 60


@dataclass(frozen=True)
class StageOptions:
    """How :func:`solve` runs IPOPT.

    Attributes
    ----------
    ipopt
        Extra CasADi/IPOPT options (``ipopt.max_wall_time`` is the budget of all stages together).
    stages
        The continuation in ``ε_rel`` (default :data:`STAGES`).
    n_log
        The first ``n_log`` variables (the design factors, positive bounds) are given to IPOPT as
        ``y = ln x``: impedances and gains span decades between their bounds, and a quasi-Newton model of
        the constraints is far better in the logarithm (measured: per-DG min-Z of 20 DGs from the upper
        bound hits the iteration limit in ``x`` and solves in ``ln x``).
    """

    ipopt: dict | None = None
    stages: tuple[float, ...] | None = None
    n_log: int = 0


@dataclass
class Problem:
    """``min f(X)`` s.t. ``lbg ≤ G(X) ≤ ubg``, ``lbx ≤ X ≤ ubx`` and every ``α_ε`` row of ``blocks`` ``≤ 0``."""

    X: object                         # CasADi symbol of the variables
    f: object                         # objective expression
    G: object                         # the other constraints (expression)
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    x_start: np.ndarray
    blocks: list                      # lvmg_design.design.ssa.Block per scenario
    callback: Callable                # (name, blocks, eps_rel, nX) -> CasADi callback of every row (ssa.make_callback)


@dataclass(frozen=True)
class _LogMap:
    """``y = ln x`` on the first ``n`` variables (:attr:`StageOptions.n_log`)."""

    n: int

    def to_y(self, xv) -> np.ndarray:
        yv = np.asarray(xv, float).copy()
        yv[:self.n] = np.log(yv[:self.n])
        return yv

    def to_x(self, yv) -> np.ndarray:
        xv = np.asarray(yv, float).ravel().copy()
        xv[:self.n] = np.exp(xv[:self.n])
        return xv

    def multipliers(self, lam_x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Multipliers of ``y = ln x`` are ``x``·(those of ``x``): those of ``x``."""
        lx = lam_x.copy()
        lx[:self.n] = lx[:self.n] / np.maximum(self.to_x(y)[:self.n], 1e-300)
        return lx


def _ipopt_options(ipopt: dict | None) -> tuple[dict, float | None]:
    """The IPOPT options of every stage and the wall-time budget of all of them."""
    opts = {
        **CALLBACK_ROWS,           # every α_ε row is moreover an upper bound of the abscissa it limits
        # measured on the 10-DG per-DG min-Z: adaptive μ with the default 6-pair L-BFGS memory hits the
        # iteration limit; a monotone barrier with 30 pairs solves it in 149 iterations at ε_rel = 1e-2
        "ipopt.mu_strategy": "monotone",
        "ipopt.limited_memory_max_history": 30,
    }
    opts.update(ipopt or {})
    return opts, opts.pop("ipopt.max_wall_time", None)


def _stage_options(opts: dict, wall: float | None, t_begin: float, stage: int) -> dict | None:
    """Options of stage ``stage`` (the wall time left, the refinement's iteration cap); None: no time left."""
    stage_opts = dict(opts)
    if wall is not None:
        left = float(wall) - (time.perf_counter() - t_begin)
        if left <= 0:
            return None
        stage_opts["ipopt.max_wall_time"] = left
    if stage > 0:
        stage_opts["ipopt.max_iter"] = min(int(stage_opts["ipopt.max_iter"]), REFINE_MAX_ITER)
    return stage_opts


def solve(pb: Problem, options: StageOptions | None = None,
          info: dict | None = None) -> tuple[np.ndarray, bool, tuple[StageStatus, ...], float, int]:
    """IPOPT on ``pb`` by continuation in ε (:attr:`StageOptions.stages`), each stage from the previous answer.

    ``info``, when given, receives the multipliers ``lam_g`` (rows of ``G``, then the α_ε rows) and
    ``lam_x`` (for ``x``) of the last converged stage.

    Returns ``(X, success, stages, seconds, iterations)``: the last converged stage's answer (a later
    stage that fails leaves the previous, more conservative and still feasible one), whether a stage
    converged, every stage run (a :class:`lvmg_design.design.records.StageStatus` of kind ``epsilon``, the
    JSON writes it ``eps=0.1: <status> (9 it)``), the summed IPOPT seconds and iterations.
    """
    import casadi as ca

    options = options or StageOptions()
    nX = pb.X.numel()
    F_fun = ca.Function("f", [pb.X], [pb.f])
    G_fun = ca.Function("g", [pb.X], [pb.G])
    lbx, ubx = np.asarray(pb.lbx, float).copy(), np.asarray(pb.ubx, float).copy()
    n_log = options.n_log
    if n_log and not (np.all(lbx[:n_log] > 0) and np.all(np.isfinite(ubx[:n_log]))):
        n_log = 0
    lg = _LogMap(n_log)
    opts, wall = _ipopt_options(options.ipopt)
    t_begin = time.perf_counter()
    x = lg.to_y(np.clip(pb.x_start, lbx, ubx))
    bounds = {"lbx": lg.to_y(lbx), "ubx": lg.to_y(ubx)}
    seconds, iterations, statuses, ok = 0.0, 0, [], False
    Ym = ca.MX.sym("Y", nX)
    # every variable log-mapped (per-DG max-droop: gains only): no linear tail to stack (a 1x0 slice of an
    # MX column does not vertcat with the 1x1 pieces)
    Xm = Ym if not n_log else ca.exp(Ym) if n_log == nX else ca.vertcat(ca.exp(Ym[:n_log]), Ym[n_log:])
    m = sum(len(b.rows) for b in pb.blocks)
    bounds["lbg"] = np.concatenate([pb.lbg, np.full(m, -np.inf)])
    bounds["ubg"] = np.concatenate([pb.ubg, np.zeros(m)])
    lam_g = lam_x = None
    for stage, eps_rel in enumerate(STAGES if options.stages is None else options.stages):
        stage_opts = _stage_options(opts, wall, t_begin, stage)
        if stage_opts is None:
            statuses.append(StageStatus("epsilon", eps_rel, "wall time"))
            break
        cb = pb.callback(f"ssa_{stage}", pb.blocks, eps_rel, nX)
        g = ca.vertcat(G_fun(Xm), cb(Xm))
        warm = (lam_g, lam_x) if lam_g is not None and WARM_MULTIPLIERS else None
        sol, stats, secs = ipopt_stage(f"ssa_{stage}", Ym, F_fun(Xm), g, stage_opts, {"x0": x, **bounds}, warm)
        seconds += secs
        iterations += int(stats.get("iter_count", 0))
        statuses.append(StageStatus("epsilon", eps_rel, str(stats.get("return_status", "?")),
                                    int(stats.get("iter_count", 0))))
        if not stats.get("success", False):
            if not ok:
                x = sol["x"]
            break
        ok = True
        x, lam_g, lam_x = sol["x"], sol["lam_g"], sol["lam_x"]
        if info is not None:
            info.update(lam_g=lam_g.copy(), lam_x=lg.multipliers(lam_x, x), eps_rel=eps_rel)
        del cb
    return np.clip(lg.to_x(x), lbx, ubx), ok, tuple(statuses), seconds, iterations
