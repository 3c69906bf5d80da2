"""Eigenvalue constraints on the exact spectrum of A_r: a CasADi Callback with exact gradients.

The alternative to the Lyapunov certificates of :mod:`lvmg_design.design.lmi` for larger state
counts. Per scenario and per constraint, the eigenvalues ``λ_k`` of the (balanced, normalised)
reduced matrix ``A_n = (T⁻¹·A_r·T)/s`` enter through one rotated real part

- decay ``Re λ ≤ −σ_min``: ``v_k = Re λ_k + σ_min/s`` (rotation ``w = 1``);
- damping ``ζ ≥ ζ_min``: ``v_k = Re(w·λ_k)``, ``w = c + j·ζ_min``, ``c = √(1−ζ_min²)``.
  For ``λ = a + jb`` the conjugate pair gives ``c·a ∓ ζ_min·b``, whose larger value is
  ``c·a + ζ_min·|b|``; ``c·a + ζ_min·|b| ≤ 0`` ⇔ ``|b|/(−a) ≤ c/ζ_min`` ⇔ ``ζ = −a/|λ| ≥ ζ_min``
  (the same conic sector as the Chilali–Gahinet certificate, with no certificate unknowns).

and the constraints are, per row, the ``K = ⌈n/2⌉`` largest values ``v_k`` (one member of each
conjugate pair, sorted) ``≤ 0``: one constraint per mode (:func:`_modes`). Sorting makes the k-th value a
continuous function whatever the ordering of the eigenvalues, and since every row has the same bound
the feasible set is that of "every ``v_k ≤ 0``": where two modes tie (the typical per-DG optimum, where
several modes sit on the damping floor at once) IPOPT sees two active constraints with their own exact
gradients, locally the same as the smooth constraints of the two modes, and the answer is exact with no
smoothing to remove. Taking one member per conjugate pair keeps duplicate (linearly dependent) rows out;
the count ``⌈n/2⌉`` is fixed because a real matrix always has at least that many such eigenvalues, and any
one left out is below the ``K``-th kept one. What remains non-smooth is rare at an optimum: two real
eigenvalues coalescing into a pair (the sensitivity below blows up) and ``|Im λ|`` at zero. Where
several nearly identical units put modes on the floor together they do coalesce: per-DG min-Z on
20 such DGs stalls near the optimum (dual infeasibility 0.04-0.5 over 3000 iterations) and is
reported as a solver failure; the certificates of :mod:`.lmi` are smooth there but far too slow.

A log-sum-exp smoothing ``g_t = t·log Σ_k exp(v_k/t) ≤ 0`` per row (``max v ≤ g_t ≤ max v + t·log n``)
was measured and removed: on the 5-DG per-DG min-Z of ``benchmarks/bench_design.py`` it stopped 1.4 %
above the per-mode answer (the blend of the tied modes' gradients into one constraint hides the active
set from IPOPT), and at 10 DGs it did not converge in 3000 iterations, while the per-mode rows solve
both in 60-200 iterations. The smooth formulation where modes coalesce is :mod:`.ssa`.

Gradients are exact: ``dλ_k = y_kᴴ·dA·x_k / (y_kᴴ·x_k)`` with left/right eigenvectors ``y_k``,
``x_k`` of the numeric ``A_n`` (scipy), and ``dA`` the parameter Jacobian of the same CasADi
expression ``A_r(u, x)`` that :meth:`symbolic` provides. IPOPT runs with a limited-memory Hessian
(only first derivatives are exact).
Each NLP iteration costs one ``n × n`` eigen-decomposition and one ``n² × n_vars`` Jacobian per
scenario, against ``O(n⁶)`` for the dense certificate KKT.
"""

from __future__ import annotations

import numpy as np

from .callback import CALLBACK_ROWS, ipopt_stage, vector_callback
from .records import StageStatus
from .rows import Row
from .rows import scenario_rows as formulation_rows

#: every row is held at ``≤ −MARGIN`` (units of the median |λ|), not ``≤ 0``: IPOPT relaxes constraint bounds by
#: ~1e-8 and an answer exactly on the boundary fails the Lyapunov-equation check of the verification (P grows
#: like 1/margin); measured on the 8-DG per-DG min-Z, ζ = 0.1 − 1e-9 without it. 1e-7 is twice the LMI
#: certificate's own margin 1/(2κ), so the two formulations agree to ~1e-6 relative on the answer.
MARGIN = 1e-7


#: one constraint per mode: the ``⌈n/2⌉`` largest ``Re(w·λ_k(A_n)) + shift ≤ 0`` (:func:`_modes`); the one row
#: type of the per-mode formulations (:class:`lvmg_design.design.rows.Row`)
SpectralRow = Row


class _Spectrum:
    """Numeric eigen-decomposition of ``A_n(X)`` with a one-entry cache (value and Jacobian share it)."""

    def __init__(self, A_fun, J_fun, n: int):
        self.A_fun, self.J_fun, self.n = A_fun, J_fun, n
        self._key: bytes | None = None

    def at(self, X: np.ndarray):
        key = X.tobytes()
        if key != self._key:
            import scipy.linalg as sla

            A = np.asarray(self.A_fun(X), float).reshape((self.n, self.n), order="F")
            lam, vl, vr = sla.eig(A, left=True, right=True)
            self._key, self._eig = key, (lam, vl, vr)
            self._J = None
        return self._eig

    def jacobian(self, X: np.ndarray) -> np.ndarray:
        self.at(X)
        if self._J is None:
            self._J = np.asarray(self.J_fun(X), float)
        return self._J


#: value of the rows a damping row does not need (fewer droop modes than ``K``): far inside, zero gradient
_PAD = -1.0


def _modes(lam: np.ndarray, r: SpectralRow, K: int, vl: np.ndarray | None = None,
           vr: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices and values of the ``K`` largest ``Re(w·λ) + shift`` over one member of each conjugate pair.

    For a rotation ``w = c + jζ`` the member with ``Im λ ≤ 0`` carries ``c·a + ζ·|b|`` (the larger of the
    pair), for ``w = 1`` either member does. There are at least ``⌈n/2⌉`` such eigenvalues, and
    every one left out is below the ``K``-th kept value, so ``top-K ≤ 0`` ⇔ all ``≤ 0``.
    """
    idx = np.flatnonzero(lam.imag <= 0) if r.w.imag > 0 else np.flatnonzero(lam.imag >= 0)
    if r.droop_mask is not None and vl is not None and r.w.imag > 0:
        from ..constraints import damping_selection, droop_shares

        # the rule of constraints.damping_modes: the droop-dominated modes, every mode where none is
        idx = idx[damping_selection(droop_shares(vl[:, idx], vr[:, idx], np.asarray(r.droop_mask, bool)))]
    v = (r.w * lam[idx]).real + r.shift
    order = np.argsort(-v, kind="stable")[:K]
    idx, v = idx[order], v[order]
    if idx.size < K:                      # padded: the rows the droop modes do not fill
        idx = np.concatenate([idx, np.full(K - idx.size, -1)])
        v = np.concatenate([v, np.full(K - v.size, _PAD)])
    return idx, v


def _values(spec_: _Spectrum, rows: list[SpectralRow], X: np.ndarray) -> np.ndarray:
    lam, _vl, _vr = spec_.at(X)
    K = (spec_.n + 1) // 2
    return np.concatenate([_modes(lam, r, K, _vl, _vr)[1] for r in rows])


def _jacobian(spec_: _Spectrum, rows: list[SpectralRow], X: np.ndarray) -> np.ndarray:
    lam, vl, vr = spec_.at(X)
    J = spec_.jacobian(X)                       # n² × nX, column-major vec(A)
    denom = np.sum(vl.conj() * vr, axis=0)      # y_kᴴ x_k
    K = (spec_.n + 1) // 2
    n = spec_.n
    blocks = []
    for r in rows:
        k, _v = _modes(lam, r, K, vl, vr)
        pad = k < 0
        k = np.where(pad, 0, k)
        # d Re(w λ_k) = Re(w·vec_F(conj(y_k) x_kᵀ)/(y_kᴴ x_k))·dvec(A)
        G = np.einsum("ik,jk->kji", vl[:, k].conj(), vr[:, k]).reshape(len(k), n * n)
        rows_J = (G * (r.w / denom[k])[:, None]).real @ J
        rows_J[pad] = 0.0
        blocks.append(rows_J)
    return np.vstack(blocks)


def _callbacks(name: str, spec_: _Spectrum, rows: list[SpectralRow], nX: int):
    """CasADi Callback ``g(X)`` (``⌈n/2⌉`` values per row) with an exact Jacobian callback."""
    m = len(rows) * ((spec_.n + 1) // 2)
    return vector_callback(name, nX, m, lambda x: _values(spec_, rows, x), lambda x: _jacobian(spec_, rows, x))


def scenario_rows(label: str, sigma_n: float, zeta: float, with_decay: bool) -> list[Row]:
    """The rows of one scenario (:func:`lvmg_design.design.rows.scenario_rows`)."""
    return formulation_rows(label, sigma_n, zeta, with_decay)


def solve_stages(X, f, G, lbg, ubg, lbx, ubx, x_start, blocks, ipopt: dict | None = None,
                 info: dict | None = None) -> tuple[np.ndarray, bool, tuple[StageStatus, ...], float, int]:
    """IPOPT on ``min f(X)`` s.t. ``G(X)`` in bounds and every per-mode row ``≤ −MARGIN`` (one stage).

    ``blocks``: ``[(A_n expression of X, rows)]`` per scenario. Returns ``(X, success, stages, seconds,
    iterations)``: the solution (or last iterate), whether IPOPT converged, its status as the one
    subproblem of smoothing ``t = 0`` (a :class:`lvmg_design.design.records.StageStatus`: the JSON writes it
    ``t=0: <status>``), the IPOPT seconds and iterations. ``info``, when given, receives ``lam_g``
    (multipliers of ``G`` then of the spectral rows) and ``rows_per_block`` (values per block:
    ``len(rows)·⌈n/2⌉``) when IPOPT converged.
    """
    import casadi as ca

    nX = X.numel()
    spectra = []
    for k, (A_n, rows) in enumerate(blocks):
        n = A_n.shape[0]
        vecA = ca.vec(A_n)
        A_fun = ca.Function(f"A{k}", [X], [vecA], ["X"], ["vec_A"])
        J_fun = ca.Function(f"J{k}", [X], [ca.densify(ca.jacobian(vecA, X))], ["X"], ["jac_vec_A"])
        spectra.append((_Spectrum(A_fun, J_fun, n), rows))
    F_fun = ca.Function("f", [X], [f], ["X"], ["f"])
    G_fun = ca.Function("g", [X], [G], ["X"], ["g"])
    opts = {**CALLBACK_ROWS, "ipopt.mu_strategy": "adaptive"}
    opts.update(ipopt or {})
    Xm = ca.MX.sym("X", nX)
    m = [len(r) * ((sp.n + 1) // 2) for sp, r in spectra]
    lbg_all = np.concatenate([lbg] + [np.full(k, -np.inf) for k in m])
    ubg_all = np.concatenate([ubg] + [np.full(k, -MARGIN) for k in m])
    cbs = [_callbacks(f"spectral{k}", sp, rows, nX) for k, (sp, rows) in enumerate(spectra)]
    g = ca.vertcat(G_fun(Xm), *[cb(Xm) for cb in cbs])
    sol, stats, seconds = ipopt_stage("spectral", Xm, F_fun(Xm), g, opts,
                                      {"x0": np.asarray(x_start, float), "lbx": lbx, "ubx": ubx, "lbg": lbg_all,
                                       "ubg": ubg_all}, None)
    ok = bool(stats.get("success", False))
    if ok and info is not None:
        info.update(lam_g=sol["lam_g"].copy(), lam_x=sol["lam_x"].copy(), rows_per_block=list(m), smoothing=0.0)
    del cbs
    stage = StageStatus("smoothing", 0.0, str(stats.get("return_status", "?")))
    return sol["x"], ok, (stage,), seconds, int(stats.get("iter_count", 0))
