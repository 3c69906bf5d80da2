"""Damped Newton with Armijo backtracking, shared by every equilibrium solver.

The residuals are CasADi functions with exact Jacobians (simplified A4, class aggregation, the
islanded droop power flow); the iteration itself is numpy.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def damped_newton(residual: Callable[[np.ndarray], object], jacobian: Callable[[np.ndarray], object],
                  u0: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, float]:
    """Solve ``residual(u) = 0`` from ``u0``.

    Each step is the Newton step, halved until the largest residual entry decreases by the
    Armijo factor ``1 − 1e-4·t`` (or falls below ``tol``). Stops at convergence (``max|r| <
    tol``), a singular Jacobian, a failed line search or ``max_iter``.

    Returns
    -------
    (u, norm)
        The last iterate and its largest absolute residual entry; the caller decides whether
        that is converged (and says so with the residual when it is not).
    """
    u = np.array(u0, dtype=float)
    r = np.asarray(residual(u), dtype=float).ravel()
    norm = float(np.max(np.abs(r))) if r.size else 0.0
    for _ in range(max_iter):
        if norm < tol:
            break
        try:
            step = np.linalg.solve(np.asarray(jacobian(u), dtype=float), -r)
        except np.linalg.LinAlgError:
            break
        t = 1.0
        while t > 1e-6:
            u_new = u + t * step
            r_new = np.asarray(residual(u_new), dtype=float).ravel()
            n_new = float(np.max(np.abs(r_new)))
            if np.isfinite(n_new) and (n_new < (1 - 1e-4 * t) * norm or n_new < tol):
                break
            t *= 0.5
        else:
            break
        u, r, norm = u_new, r_new, n_new
    return u, norm
