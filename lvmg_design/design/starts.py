"""A start close to the optimum for the many-variable design NLP: bisection along a line of designs.

From a verified feasible start ``x_f`` the objective improves towards one corner of the bounds
(``lbx`` or ``ubx``, whichever has the smaller objective). The designs on the geometric path
``x(t) = x_f^(1−t)·corner^t`` (factors are positive and span decades) are checked by exact
eigenvalues (:func:`lvmg_design.certify.worst_constraint`), and the last feasible one of a bisection in
``t`` is the start. For per-DG min-Z from the upper bound (``Z_i = Z_max``, so ``Z_i(t) =
Z_max^(1−t)·Z_min^t``) it is the smallest feasible design with every varied coupling of the same
magnitude, a one-parameter answer that per-DG IPOPT can only improve on.

Why: measured on per-DG min-Z of 20 DGs (``benchmarks/bench_design.py`` fleet), IPOPT from the
upper bound with the smoothed-abscissa rows dives far into the unstable region (constraint
violation ~1 in units of the median |λ|) and does not come back within 500 iterations.
"""

from __future__ import annotations

import numpy as np

#: bisection steps in t (2⁻²⁰ of the path: far below the NLP's own accuracy)
STEPS = 20


def line_start(spec, par, x_f: np.ndarray, model: str | None, method: str | None) -> tuple[np.ndarray, float]:
    """The last feasible design on the path from ``x_f`` to the better corner of the bounds, and its ``t``."""
    import casadi as ca

    from .evaluator import SpecEvaluator

    feasible = SpecEvaluator(spec, par, model, method, sdp=False).feasible
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)
    x_f = np.asarray(x_f, float)
    if not (np.all(lbx > 0) and np.all(np.isfinite(ubx)) and np.all(x_f > 0)):
        return x_f, 0.0
    f = ca.Function("objective", [par.x], [par.objective], ["x"], ["f"])
    corner = lbx if float(f(lbx)) <= float(f(ubx)) else ubx

    def at(t: float) -> np.ndarray:
        return np.clip(np.exp((1 - t) * np.log(x_f) + t * np.log(corner)), lbx, ubx)

    if feasible(at(1.0)):
        return at(1.0), 1.0
    lo, hi = 0.0, 1.0
    for _ in range(STEPS):
        mid = 0.5 * (lo + hi)
        if feasible(at(mid)):
            lo = mid
        else:
            hi = mid
    return at(lo), lo


def with_line_start(spec, par, feasible: list, model: str | None, method: str | None) -> list:
    """``feasible`` starts ``[(label, x, margin)]`` with the line start of the first one put in front.

    One-parameter problems and problems without a feasible start are left as they are.
    """
    if not feasible or par.one_parameter is not None:
        return feasible
    x_line, t_line = line_start(spec, par, feasible[0][1], model, method)
    if t_line <= 0:
        return feasible
    label = f"{feasible[0][0]}, moved towards the better bounds (t = {t_line:.3g})"
    return [(label, x_line, 0.0), *feasible]
