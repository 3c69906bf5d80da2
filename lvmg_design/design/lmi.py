"""Eigenvalue constraints as smooth NLP constraints: Lyapunov certificates in CasADi.

CasADi has no differentiable eigenvalues of non-symmetric matrices, so every
bound on the spectrum of the reduced state matrix ``A_r`` is written as the
existence of a Lyapunov certificate, which is exact:

- decay: ``A + σI`` Hurwitz ⇔ ``∃ P ≻ 0``: ``(A + σI)ᵀP + P(A + σI) ≺ 0``;
- damping: every ``ζ ≥ ζ_min`` ⇔ ``W = w·A`` with ``w = √(1−ζ_min²) + j·ζ_min``
  is Hurwitz (Chilali–Gahinet conic sector) ⇔ ``∃ P = Pᴴ ≻ 0``:
  ``WᴴP + PW ≺ 0``. The complex Hermitian form is the structured real
  ``2n × 2n`` form ``[[cA, −sA], [sA, cA]]`` with half the unknowns.

Smooth equality form: ``P = LLᵀ``, ``−(MᵀP + PM) = NNᵀ + I`` with ``L``, ``N``
lower-triangular decision variables, and ``trace P ≤ κ``. Fixing the
residual at ``⪰ I`` (rather than normalising ``trace P = 1``) matters: with
a trace normalisation a singular ``P`` on a stable invariant subspace meets
the non-strict LMI of *any* matrix, so an unstable design is only ``O(ε)``
infeasible and IPOPT drifts into it; here an unstable design violates the
equalities by ``O(1)`` (for ``Mv = λv``, ``Re λ ≥ 0``:
``v*(MᵀP + PM)v = 2 Re λ·v*Pv ≥ 0 > −|v|²``). The bound ``κ`` keeps the
optimum attained: the binding eigenvalue keeps a margin of about ``1/(2κ)``
on the normalised matrix. The complex case uses complex ``L``, ``N`` with real
diagonals. The certificate works on the balanced, normalised matrix
``(T⁻¹·A_r·T)/s`` with a fixed diagonal ``T`` and scale ``s`` taken at the start
point, which moves no eigenvalue across a sector boundary but keeps the
unknowns of order one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

#: bound on ``trace P`` of the certificate (normalised matrix): the binding eigenvalue keeps a margin of
#: about 1/(2κ) = 5e-8 relative to the median eigenvalue magnitude. A decay floor is a flat constraint
#: (Re λ moves ~0.7 1/s per unit of ln Z on the paper microgrid), so κ = 1e5 left the answer 0.1 %
#: conservative there; 1e7 leaves it ~1e-5 (measured against brentq). An equality violation δ < 1 still
#: leaves a valid certificate (the residual stays ⪰ (1 − δ)·I), so IPOPT's tolerance need not shrink with κ.
KAPPA = 1e7


@dataclass(frozen=True)
class CertificateBlock:
    """Decision variables, start values and equality constraints of one certificate."""

    label: str                 # e.g. "decay in scenario 'nominal'"
    variables: Any             # ca.SX column
    start: np.ndarray
    equalities: Any            # ca.SX column, = 0
    trace: Any                 # ca.SX scalar, trace P / κ ≤ 1


def _lower_indices(n: int, strict: bool = False) -> list[tuple[int, int]]:
    """Row-major indices of the lower triangle (without the diagonal when ``strict``)."""
    return [(i, j) for i in range(n) for j in range(i if strict else i + 1)]


def _tri(vec, n: int, strict: bool = False):
    import casadi as ca

    L = ca.SX.zeros(n, n)
    for k, (i, j) in enumerate(_lower_indices(n, strict)):
        L[i, j] = vec[k]
    return L


def _entries(S, n: int, strict: bool = False):
    import casadi as ca

    return ca.vertcat(*[S[i, j] for i, j in _lower_indices(n, strict)])


def _psd_factor(S: np.ndarray, shift: float) -> np.ndarray:
    """Lower Cholesky factor of ``S − shift·I`` with eigenvalues clipped to stay positive definite."""
    S = 0.5 * (S + S.conj().T) - shift * np.eye(S.shape[0])
    w, V = np.linalg.eigh(S)
    w = np.maximum(w, 1e-6 * max(float(w.max()), 1e-6))
    return np.linalg.cholesky((V * w) @ V.conj().T)


def _start_lyapunov(W0: np.ndarray, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """``P`` with ``W0ᴴP + PW0 = −2I`` (``W0`` shifted left if needed; trace at most ``κ/2``), and ``−(W0ᴴP + PW0)``."""
    import scipy.linalg as sla

    n = W0.shape[0]
    alpha = float(np.max(np.linalg.eigvals(W0).real))
    shift = 0.0 if alpha < -1e-3 else alpha + 0.1
    Ws = W0 - shift * np.eye(n)
    P = sla.solve_continuous_lyapunov(Ws.conj().T, -2.0 * np.eye(n))
    P = 0.5 * (P + P.conj().T)
    tr = float(np.trace(P).real)
    if tr > 0.5 * kappa:
        P = P * (0.5 * kappa / tr)
    R = -(W0.conj().T @ P + P @ W0)
    return P, R


def decay_block(M, M0: np.ndarray, label: str, kappa: float = KAPPA) -> CertificateBlock:
    """Certificate that ``M`` (n×n expression, value ``M0`` at the start) is Hurwitz."""
    import casadi as ca

    n = M0.shape[0]
    k = n * (n + 1) // 2
    lv, nv = ca.SX.sym(f"L_{label}", k), ca.SX.sym(f"N_{label}", k)
    L, N = _tri(lv, n), _tri(nv, n)
    P = ca.mtimes(L, L.T)
    R = -(ca.mtimes(M.T, P) + ca.mtimes(P, M)) - ca.mtimes(N, N.T) - ca.DM.eye(n)
    P0, R0 = _start_lyapunov(M0, kappa)
    L0, N0 = _psd_factor(P0, 0.0), _psd_factor(R0, 1.0)
    start = np.concatenate([[L0[i, j] for i, j in _lower_indices(n)], [N0[i, j] for i, j in _lower_indices(n)]])
    return CertificateBlock(label, ca.vertcat(lv, nv), start, _entries(R, n), ca.trace(P) / kappa)


def sector_block(A, A0: np.ndarray, zeta: float, label: str, kappa: float = KAPPA) -> CertificateBlock:
    """Certificate that every eigenvalue of ``A`` has damping ratio above ``zeta`` (conic sector).

    ``W = (c + j·s)·A`` with ``c = √(1−ζ²)``, ``s = ζ``; Hermitian ``P = LLᴴ``
    (``L = L_r + j·L_i`` lower-triangular, real diagonal), residual
    ``−(WᴴP + PW) = NNᴴ + I``. With ``P = P_r + jP_i``:
    ``Re(WᴴP + PW) = c(AᵀP_r + P_rA) + s(AᵀP_i − P_iA)``,
    ``Im(WᴴP + PW) = c(AᵀP_i + P_iA) + s(P_rA − AᵀP_r)``.
    """
    import casadi as ca

    n = A0.shape[0]
    c, s = math.sqrt(1.0 - zeta**2), zeta
    kd, ks = n * (n + 1) // 2, n * (n - 1) // 2

    def herm(prefix):
        re, im = ca.SX.sym(f"{prefix}r_{label}", kd), ca.SX.sym(f"{prefix}i_{label}", ks)
        return re, im, _tri(re, n), _tri(im, n, strict=True)

    lr, li, Lr, Li = herm("L")
    nr, ni, Nr, Ni = herm("N")
    Pr = ca.mtimes(Lr, Lr.T) + ca.mtimes(Li, Li.T)
    Pi = ca.mtimes(Li, Lr.T) - ca.mtimes(Lr, Li.T)
    AtPr, PrA, AtPi, PiA = ca.mtimes(A.T, Pr), ca.mtimes(Pr, A), ca.mtimes(A.T, Pi), ca.mtimes(Pi, A)
    Hr = c * (AtPr + PrA) + s * (AtPi - PiA)
    Hi = c * (AtPi + PiA) + s * (PrA - AtPr)
    Rr = -Hr - (ca.mtimes(Nr, Nr.T) + ca.mtimes(Ni, Ni.T)) - ca.DM.eye(n)
    Ri = -Hi - (ca.mtimes(Ni, Nr.T) - ca.mtimes(Nr, Ni.T))
    eqs = ca.vertcat(_entries(Rr, n), _entries(Ri, n, strict=True))
    W0 = (c + 1j * s) * A0
    P0, R0 = _start_lyapunov(W0, kappa)
    L0, N0 = _psd_factor(P0, 0.0), _psd_factor(R0, 1.0)

    def pack(F):
        return np.concatenate([[F[i, j].real for i, j in _lower_indices(n)],
                               [F[i, j].imag for i, j in _lower_indices(n, strict=True)]])

    return CertificateBlock(label, ca.vertcat(lr, li, nr, ni), np.concatenate([pack(L0), pack(N0)]), eqs,
                            ca.trace(Pr) / kappa)


def normalise(A_r, A0: np.ndarray) -> tuple[Any, np.ndarray, float]:
    """Balanced, normalised ``(T⁻¹·A_r·T)/s`` (expression, start value and ``s``), fixed ``T``, ``s``.

    ``s`` is the median eigenvalue magnitude at the start, so the modes that decide a design
    (the oscillatory ones) have magnitude near one and the certificate margin ε is relative to them.
    """
    import casadi as ca

    from ..certify import balance

    A0b, t = balance(A0)
    s = float(np.median(np.abs(np.linalg.eigvals(A0b)))) or 1.0
    W = np.outer(1.0 / t, t) / s
    return A_r * ca.DM(W), A0 * W, s


def solve(X, f, G, lbg, ubg, lbx, ubx, x_start, ipopt: dict | None = None):
    """IPOPT on the certificate NLP ``min f(X)`` s.t. ``G(X)`` in bounds (the certificate unknowns in ``X``).

    Returns ``(solution dict of x, f, lam_g, lam_x; success; return status; IPOPT seconds; iterations)``.
    """
    import casadi as ca

    from .. import _signals
    from .callback import QUIET

    opts = {
        **QUIET,
        # the certificate residual is normalised to ⪰ I: a violation δ < 1 of its equalities still leaves
        # −(MᵀP + PM) ⪰ (1 − δ)I, so 1e-6 is far inside; the independent verification judges the answer
        "ipopt.tol": 1e-8,
        "ipopt.constr_viol_tol": 1e-6,
        "ipopt.acceptable_tol": 1e-6,
        "ipopt.acceptable_constr_viol_tol": 1e-5,
        "ipopt.acceptable_iter": 10,
        "ipopt.max_iter": 3000,          # the certificate equalities converge slowly near the optimum
        "ipopt.mu_strategy": "adaptive",
    }
    opts.update(ipopt or {})
    solver = ca.nlpsol("design", "ipopt", {"x": X, "f": f, "g": G}, opts)
    t0 = time.perf_counter()
    sol = solver(x0=x_start, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    seconds = time.perf_counter() - t0
    _signals.checkpoint()         # an interrupt IPOPT swallowed ("user requested stop") ends the run here
    stats = solver.stats()
    return (sol, bool(stats.get("success", False)), str(stats.get("return_status", "unknown")), seconds,
            int(stats.get("iter_count", -1)))
