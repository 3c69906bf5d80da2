"""Structured eigenvalues of the rank-2 fleet model: the secular equation, solved by Aberth.

With ``A = blkdiag(D_c) + U·G·β·K`` (:class:`lvmg_design.rank2.RankTwo`), Sylvester's
determinant identity gives the characteristic polynomial as

    det(λ − A) = Π_c det(λ − D_c) · det(I₂ − G·Σ_c count_c·β_c·(λ − D_c)⁻¹·U_c)

— a product of the units' own cubics and a 2 × 2 *secular* determinant. Its logarithmic
derivative costs O(C) per point (3 × 3 adjugates, or partial fractions over the 3C poles, which
turn the evaluation at every root into one Cauchy-matrix product; no matrix of size 3C is
factorised)::

    p'/p(λ) = Σ_c tr (λ − D_c)⁻¹ + tr(M⁻¹·M'),    M = I − G·S,  M' = G·Σ_c count_c·β_c·R_c²·U_c

so every root is refined by the Aberth–Ehrlich iteration (simultaneous Newton with mutual
repulsion, cubically convergent), started at the units' own eigenvalues (the poles: a
rank-2 coupling through the load bus moves each only a little). One sweep costs O(C²)
against O(C³) for a dense Hessenberg-QR eigen-decomposition. The structural zero (a
common angle shift) is deflated exactly (``p'/p − 1/λ``), so the roots are the
3C − 1 eigenvalues of the reduced model.

The solver verifies itself: every root must converge (Newton correction below ``tol``
relative), no two roots may coincide, and the power sums ``Σλ``, ``Σλ²`` must equal
``tr A_r``, ``tr A_r²`` (Newton's identities, an independent check that no root is missing or
spurious); otherwise :func:`eigenvalues` returns ``None`` and the caller uses LAPACK. Units
with identical parameters listed one by one (multiple poles, where Aberth is only linear) go
to LAPACK directly; as a class (``count``) they are aggregated exactly instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rank2 import RankTwo, resolvent_entries


@dataclass(frozen=True)
class SecularResult:
    eigenvalues: np.ndarray          # 3C − 1 roots (structural zero deflated)
    sweeps: int
    converged: bool
    max_correction: float            # largest final |Newton correction| / max(|λ|, 1)


def _coupling_log_derivative(G, S, S2):
    """``tr(M⁻¹·M')`` for ``M = I − G·S`` and ``M' = G·S2`` (batched 2 × 2, by the adjugate):
    the derivative of ``log det(I − α⁻¹ Σ β_c (λ − D_c)⁻¹ U_c)`` with respect to λ."""
    M = np.eye(2) - G @ S
    Mp = G @ S2
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    return (M[:, 1, 1] * Mp[:, 0, 0] - M[:, 0, 1] * Mp[:, 1, 0]
            - M[:, 1, 0] * Mp[:, 0, 1] + M[:, 0, 0] * Mp[:, 1, 1]) / det

def _entries(rt: RankTwo):
    D, U, B = rt.D, rt.U, rt.B
    return (D[:, 0, 0], D[:, 0, 1], D[:, 2, 0], D[:, 2, 1], -D[:, 2, 2],
            U[:, 0, :], U[:, 2, :], B[:, :, 0], B[:, :, 1])


def log_derivative(z: np.ndarray, rt: RankTwo, deflate_zero: bool = True, chunk: int = 256) -> np.ndarray:
    """``d/dλ log det(λ − A)`` at the points ``z`` in O(C) per point (structure above)."""
    _, _, _, _, _, uE, uW, bE, bP = _entries(rt)
    kbE, kbP = (rt.counts[:, None] * bE).T, (rt.counts[:, None] * bP).T    # (2, C)
    G = rt.G
    out = np.empty(z.shape, dtype=complex)
    for s in range(0, z.size, chunk):
        lam = z[s:s + chunk, None]
        r = resolvent_entries(z[s:s + chunk], rt)                          # (λ − D_c)⁻¹ entries
        trace = (r[0][0] + r[1][1] + r[2][2]).sum(axis=1)
        # R·U, rows E, φ, ω (U has rows E and ω only): each (m, C, 2)
        RU = [r[i][0][..., None] * uE + r[i][2][..., None] * uW for i in range(3)]
        S = kbE @ RU[0] + kbP @ RU[1]                                          # Σ k·β·R·U
        S2 = sum(kbE @ (r[0][j][..., None] * RU[j]) + kbP @ (r[1][j][..., None] * RU[j])
                 for j in range(3))                                            # Σ k·β·R²·U
        val = trace + _coupling_log_derivative(G, S, S2)
        if deflate_zero:
            val = val - 1.0 / lam[:, 0]
        out[s:s + chunk] = val
    return out


@dataclass(frozen=True)
class PoleForm:
    """``S(λ) = Σ_c count_c·β_c·(λ − D_c)⁻¹·U_c = Σ_p F_p/(λ − μ_p)`` in partial fractions.

    ``μ_p`` are the 3C poles (eigenvalues of every ``D_c``), ``F_p = count_c·(β_c·v_p)(u_pᵀ·U_c)``
    with right/left eigenvectors ``v_p, u_p`` of ``D_c`` (``u_pᵀ·v_p = 1``). Evaluating ``S`` and
    ``S'`` at M points is then a Cauchy matrix ``1/(λ_m − μ_p)`` times ``F``: one BLAS product.
    """

    poles: np.ndarray                # (P,)
    F: np.ndarray                    # (P, 4): F_p flattened row-major

    @classmethod
    def of(cls, rt: RankTwo) -> PoleForm:
        mu, V = np.linalg.eig(rt.D)                                    # (C, 3), (C, 3, 3)
        W = np.linalg.inv(V)                                           # rows: left eigenvectors
        BV = rt.B @ V                                                  # (C, 2, 3): columns β·v_i
        WU = W @ rt.U                                                  # (C, 3, 2): rows u_iᵀ·U
        F = np.einsum("cri,ciq->cirq", BV, WU) * rt.counts[:, None, None, None]
        return cls(poles=mu.reshape(-1), F=F.reshape(-1, 4))


def log_derivative_poles(z: np.ndarray, pf: PoleForm, G: np.ndarray, deflate_zero: bool = True,
                         chunk: int = 512) -> np.ndarray:
    """:func:`log_derivative` through the partial fractions of :class:`PoleForm` (BLAS products)."""
    out = np.empty(z.shape, dtype=complex)
    for s in range(0, z.size, chunk):
        lam = z[s:s + chunk]
        cauchy = 1.0 / (lam[:, None] - pf.poles[None, :])              # (m, P)
        trace = cauchy.sum(axis=1)                                     # Σ_c tr (λ − D_c)⁻¹
        S = (cauchy @ pf.F).reshape(-1, 2, 2)
        S2 = ((cauchy * cauchy) @ pf.F).reshape(-1, 2, 2)              # Σ F/(λ − μ)² = Σ k·β·R²·U
        val = trace + _coupling_log_derivative(G, S, S2)
        if deflate_zero:
            val = val - 1.0 / lam
        out[s:s + chunk] = val
    return out


def _repulsion(zi: np.ndarray, idx: np.ndarray, z: np.ndarray, chunk: int = 512) -> np.ndarray:
    """``Σ_{j ≠ i} 1/(z_i − z_j)`` for the active roots, in chunks (O(M) memory per row)."""
    out = np.empty(zi.size, dtype=complex)
    for s in range(0, zi.size, chunk):
        diff = zi[s:s + chunk, None] - z[None, :]
        diff[np.arange(diff.shape[0]), idx[s:s + chunk]] = np.inf
        out[s:s + chunk] = (1.0 / diff).sum(axis=1)
    return out


def solve(rt: RankTwo, tol: float = 1e-13, max_sweeps: int = 100) -> SecularResult:
    """All 3C − 1 eigenvalues of the reduced class model by Aberth–Ehrlich iteration."""
    poles = np.linalg.eigvals(rt.D).ravel()
    ps = np.sort_complex(poles)
    if ps.size > 1 and np.min(np.abs(np.diff(ps))) <= 1e-12 * max(float(np.max(np.abs(ps))), 1.0):
        # identical units listed one by one: their differential modes are multiple roots, where
        # Aberth converges only linearly; give way to LAPACK (or list them as a class: count)
        return SecularResult(eigenvalues=poles[:-1], sweeps=0, converged=False, max_correction=np.inf)
    pf = PoleForm.of(rt)
    # 3C poles for 3C − 1 roots: drop the pole nearest the deflated structural zero; offset each
    # start by a small irrational rotation so that no start sits on a pole (where p'/p is infinite)
    poles = np.delete(poles, np.argmin(np.abs(poles)))
    scale = max(float(np.max(np.abs(poles))), 1.0)
    z = poles + 1e-3 * scale * np.exp(1j * (0.7 + 2.399963 * np.arange(poles.size))) / np.sqrt(poles.size)
    active = np.ones(z.size, dtype=bool)
    corr = np.full(z.size, np.inf)
    sweeps = 0
    while active.any() and sweeps < max_sweeps:
        sweeps += 1
        idx = np.flatnonzero(active)
        zi = z[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = 1.0 / log_derivative_poles(zi, pf, rt.G)
            sigma = _repulsion(zi, idx, z)
            step = newton / (1.0 - newton * sigma)
        bad = ~np.isfinite(step)
        step[bad] = 1e-6 * scale * (1 + 1j)                       # nudged off a pole or a double root
        z[idx] = zi - step
        corr[idx] = np.abs(step) / np.maximum(np.abs(z[idx]), 1.0)
        active[idx] = (corr[idx] > tol) | bad
    converged = not active.any()
    if converged:
        # two roots at one place would hide a missing eigenvalue
        zs = np.sort_complex(z)
        gap = np.min(np.abs(np.diff(zs))) if zs.size > 1 else np.inf
        converged = bool(gap > 1e3 * tol * scale)
    return SecularResult(eigenvalues=z, sweeps=sweeps, converged=converged,
                         max_correction=float(np.max(corr)))


def real_pairs(z: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Roots of a real matrix come in conjugate pairs: snap the imaginary part of those within
    ``rtol`` of the real axis to 0 (where LAPACK's real Schur form returns exact zeros)."""
    z = z.copy()
    near = np.abs(z.imag) <= rtol * np.maximum(np.abs(z), 1.0)
    z[near] = z[near].real
    return z


def power_sums_agree(z: np.ndarray, A_r: np.ndarray, rtol: float = 1e-9) -> bool:
    """Newton's identities as an independent check: ``Σλ = tr A_r`` and ``Σλ² = tr A_r²``.

    A missing, duplicated or spurious root shifts both sums by about its own size (squared);
    ``rtol`` relative to ``Σ|λ|`` (``Σ|λ|²``) leaves room for rounding in sums of ~10⁴ terms.
    """
    t1, t2 = np.trace(A_r), float(np.sum(A_r * A_r.T))
    a1, a2 = np.sum(np.abs(z)), np.sum(np.abs(z) ** 2)
    return bool(abs(np.sum(z) - t1) <= rtol * a1 and abs(np.sum(z * z) - t2) <= rtol * a2)


def eigenvalues(rt: RankTwo, A_r: np.ndarray | None = None, tol: float = 1e-13) -> np.ndarray | None:
    """Reduced-model eigenvalues by the secular equation, or ``None`` when they do not verify
    (a root did not converge, two coincide, or, given ``A_r``, the power sums disagree)."""
    res = solve(rt, tol)
    if not res.converged:
        return None
    z = real_pairs(res.eigenvalues)
    if A_r is not None and not power_sums_agree(z, A_r):
        return None
    return z
