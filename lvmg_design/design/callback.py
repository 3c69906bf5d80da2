"""CasADi glue shared by the spectral and ssa formulations.

Both evaluate their stability rows outside CasADi (eigenvalues, Lyapunov equations) and hand IPOPT
the values and the exact Jacobian through :func:`vector_callback`; both solve a sequence of
smoothed problems, each stage one warm-started IPOPT solve (:func:`ipopt_stage`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .. import _signals

#: numerical failures of a formulation's numpy evaluation at an IPOPT trial point (a Schur/Riccati solve
#: that overflows far from the start): the callback answers NaN instead, so IPOPT backtracks
_TRIAL_POINT_ERRORS = (ValueError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError)

#: IPOPT and CasADi silent (computation never prints; a NaN at a trial point makes IPOPT backtrack)
QUIET = {"print_time": False, "show_eval_warnings": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}

#: the options the spectral and ssa rows share: a quasi-Newton Hessian (the rows come from a callback with
#: an exact Jacobian only) and tolerances for rows normalised to order one (by the median slow |λ|): a
#: violation below 1e-9 is far below what the exact eigenvalue check resolves, and the verification (with
#: its retreat) judges the answer anyway
CALLBACK_ROWS = {**QUIET, "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-8,
                 "ipopt.constr_viol_tol": 1e-9, "ipopt.acceptable_tol": 1e-6,
                 "ipopt.acceptable_constr_viol_tol": 1e-8, "ipopt.acceptable_iter": 5, "ipopt.max_iter": 500}

#: IPOPT options of a stage warm-started from the previous stage's primal-dual point
WARM_START = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
              "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6}


def ipopt_stage(name: str, x: Any, f: Any, g: Any, opts: dict, bounds: dict,
                warm: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[dict, dict, float]:
    """One IPOPT solve of ``min f(x) s.t. g(x)``, warm-started from ``warm = (lam_g, lam_x)`` if given.

    Parameters
    ----------
    name
        Name of the CasADi solver.
    x, f, g
        The decision variables (MX symbol) and the objective and constraint expressions.
    opts
        CasADi/IPOPT options of this stage (the warm-start options are added when ``warm``).
    bounds
        ``x0``, ``lbx``, ``ubx``, ``lbg``, ``ubg``.
    warm
        Multipliers of the previous stage, or ``None`` for a cold start.

    Returns
    -------
    tuple
        ``(solution, stats, seconds)``: the solution as numpy arrays (``x``, ``lam_g``, ``lam_x``),
        IPOPT's statistics and the wall seconds of the solve.
    """
    import casadi as ca

    stage_opts = {**opts, **(WARM_START if warm is not None else {})}
    solver = ca.nlpsol(name, "ipopt", {"x": x, "f": f, "g": g}, stage_opts)
    kw = dict(bounds)
    if warm is not None:
        kw.update({"lam_g0": warm[0], "lam_x0": warm[1]})
    t0 = time.perf_counter()
    sol = solver(**kw)
    seconds = time.perf_counter() - t0
    _signals.checkpoint()         # an interrupt IPOPT swallowed ("user requested stop") ends the run here
    out = {k: np.asarray(sol[k], float).ravel() for k in ("x", "lam_g", "lam_x")}
    return out, solver.stats(), seconds


def vector_callback(name: str, nX: int, m: int, values: Callable[[np.ndarray], np.ndarray],
                    jacobian: Callable[[np.ndarray], np.ndarray]):
    """CasADi Callback ``g(X)`` (``nX`` inputs, ``m`` outputs) with an exact Jacobian callback.

    Parameters
    ----------
    name
        Name of the CasADi function (the Jacobian is ``name_jac``).
    nX
        Number of decision variables.
    m
        Number of constraint values.
    values
        ``x -> g(x)``, shape ``(m,)``.
    jacobian
        ``x -> dg/dx``, shape ``(m, nX)``; no finite differences are ever taken (``enable_fd`` off).
    """
    import casadi as ca

    keep: list = []

    class Jac(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(f"{name}_jac", {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nX, 1) if i == 0 else ca.Sparsity.dense(m, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, nX)

        def eval(self, arg):
            try:
                return [jacobian(np.asarray(arg[0], float).ravel())]
            except _TRIAL_POINT_ERRORS:    # a trial point the formulation cannot evaluate: NaN, IPOPT backtracks
                return [np.full((m, nX), np.nan)]

    class G(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nX, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, 1)

        def eval(self, arg):
            try:
                return [values(np.asarray(arg[0], float).ravel())]
            except _TRIAL_POINT_ERRORS:    # (CasADi would print the traceback and stop the solve)
                return [np.full(m, np.nan)]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name_, inames, onames, opts):
            j = Jac()
            keep.append(j)                 # CasADi may ask more than once: keep every one alive
            return j

    g = G()
    g._keep = keep
    return g
