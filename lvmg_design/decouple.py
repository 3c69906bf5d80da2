"""Exact decoupling of the very fast states of a stiff matrix (Chang transformation).

Used by the smoothed-abscissa rows of :mod:`lvmg_design.design.ssa` (constraints on the slow block only)
and by the decay certificate of :func:`lvmg_design.certify.decoupled_decay_certificate` (one certificate
per block of the block triangle). No imports from the package: both sides use it.
"""

from __future__ import annotations

import math

import numpy as np

#: modes faster than this (1/s) may be eliminated with their states before any Schur form (shunt capacitors)
QSS_MIN = 1e8
#: ... when a gap of at least this ratio in |λ| separates their modes from the others (candidates; the
#: elimination is accepted only when it is accurate, see :func:`qss_states`)
QSS_CAND_GAP = 10.0


class Qss:
    """Exact decoupling of the very fast states: ``A_s = A11 + A12·L`` on the slow invariant subspace.

    A network-dynamic matrix carries shunt-capacitor states with entries near ``1e12`` of the slow
    scale; any Schur form of the whole matrix then has a backward error ``~1e-16·‖A‖`` that swamps the
    droop modes (measured: central differences of the projected ``α_ε`` jump by 1e3 between steps
    1e-6 and 1e-8 on a 5-DG bus). These states are decoupled first: the slow invariant subspace is
    ``x_f = L·x_s`` with ``L`` the solution of the Riccati equation (Chang transformation)

        A22·L − L·A11 − L·A12·L + A21 = 0,        A_s = A11 + A12·L,

    by the fixed point ``L ← A22⁻¹·(L·A_s − A21)`` from the quasi-steady state ``L₀ = −A22⁻¹·A21`` (each
    step gains about ``|λ_slow|/|λ_fast|``). ``A_s`` has exactly the slow eigenvalues of ``A``. (The
    quasi-steady state ``A11 − A12·A22⁻¹·A21`` alone is not accurate enough: measured on the 5-DG bus, it
    moves the droop modes by 0.02 1/s and the line modes near ±jω by 2.2 1/s.)

    Gradient (adjoint of the Sylvester equation of ``dL``): with ``G = ∂/∂A_s``, ``F = A22 − L·A12``
    and ``Y`` from ``Fᵀ·Y − Y·A_sᵀ = A12ᵀ·G``: ``∂/∂A11 = G + Lᵀ·Y``, ``∂/∂A12 = (G + Lᵀ·Y)·Lᵀ``,
    ``∂/∂A21 = −Y``, ``∂/∂A22 = −Y·Lᵀ``.
    """

    #: fixed-point steps at most, and the relative change of ``L`` that ends them
    MAX_STEPS = 60
    TOL = 1e-14

    def __init__(self, A: np.ndarray, fast: np.ndarray):
        import scipy.linalg as sla

        self.f, self.s = fast, ~fast
        A11, A12 = A[np.ix_(self.s, self.s)], A[np.ix_(self.s, self.f)]
        A21, A22 = A[np.ix_(self.f, self.s)], A[np.ix_(self.f, self.f)]
        lu = sla.lu_factor(A22)
        L = -sla.lu_solve(lu, A21)
        self.converged = False
        for _ in range(self.MAX_STEPS):
            L_new = sla.lu_solve(lu, L @ (A11 + A12 @ L) - A21)
            change = np.max(np.abs(L_new - L)) / max(np.max(np.abs(L_new)), 1e-300)
            L = L_new
            if change <= self.TOL:
                self.converged = True
                break
        self.L, self.A12 = L, A12
        self.A = A11 + A12 @ L
        self.F = A22 - L @ A12
        self.n = A.shape[0]

    def lift(self, G: np.ndarray) -> np.ndarray:
        import scipy.linalg as sla

        Y = sla.solve_sylvester(self.F.T, -self.A.T, self.A12.T @ G)
        out = np.zeros((self.n, self.n))
        G11 = G + self.L.T @ Y
        out[np.ix_(self.s, self.s)] = G11
        out[np.ix_(self.s, self.f)] = G11 @ self.L.T
        out[np.ix_(self.f, self.s)] = -Y
        out[np.ix_(self.f, self.f)] = -Y @ self.L.T
        return out


def fast_eig(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(φ, U, U⁻¹)``: the eigen-decomposition of a decoupling's fast block ``F`` (for :func:`whole_vectors`)."""
    phi, U = np.linalg.eig(F)
    return phi, U, np.linalg.inv(U)


def whole_vectors(q, lam: np.ndarray, yl: np.ndarray, vs: np.ndarray, fast) -> tuple[np.ndarray, np.ndarray]:
    """``(vl, vr)``: the left and right eigenvectors of the whole matrix (columns, ``vlᴴ·A = λ·vlᴴ``) of the slow
    block's pairs ``(lam, yl, vs)`` of the decoupling ``q`` (:class:`Qss` or one with its attributes ``s``, ``f``,
    ``L``, ``A12``): ``v = [v_s; L·v_s]`` and ``yᴴ = [y_sᴴ + ηᴴ·L, −ηᴴ]`` with ``ηᴴ·(λI − F) = −y_sᴴ·A12``, solved
    on ``fast`` = :func:`fast_eig` of ``F`` (one decomposition for any number of modes)."""
    phi, U, Ui = fast
    n = q.s.size
    vr = np.zeros((n, lam.size), complex)
    vr[q.s] = vs
    vr[q.f] = q.L @ vs
    Z = (yl.conj().T @ q.A12) @ U                        # K × nf
    eta_h = -(Z / (lam[:, None] - phi[None, :])) @ Ui    # rows ηᴴ
    vl = np.zeros((n, lam.size), complex)
    vl[q.s] = yl + (eta_h @ q.L).conj().T
    vl[q.f] = -eta_h.conj().T
    return vl, vr


def qss_states(A: np.ndarray) -> np.ndarray | None:
    """States to eliminate: those that carry the modes beyond a gap of ``|λ|`` above :data:`QSS_MIN` (1/s).

    Candidate cuts are the gaps (ratio ≥ :data:`QSS_CAND_GAP`) of the sorted ``|λ|`` whose upper side
    is above QSS_MIN, from the fastest down. For a cut, the states eliminated are those whose
    participation in the modes above it (``Σ_fast Re(V_ik·V⁻¹_ki)``, participation factors of the
    eigenvector matrix ``V``: each state's sum over all modes is 1) exceeds 1/2. A cut is accepted only
    when this is a singular perturbation of the matrix: as many states as modes above the cut, every
    eigenvalue of the decoupled fast block ``F = A22 − L·A12`` above the cut and every one of the eliminated matrix
    ``A_s`` below it, the decoupling of :class:`Qss` converged, and each slow eigenvalue of ``A``
    matched by one of ``A_s`` (and back) to 1e-6 relative plus 1e-12 of the largest |λ|. The fastest accepted cut is
    used (it removes the stiffest states); None when no cut is accepted.

    (A choice by the size of the diagonal entries alone was wrong on a network-dynamic bus: the line and
    coupling currents have diagonal entries as large as the shunt-capacitor voltages, but they carry the
    slow modes near ``±jω`` of the series inductances; eliminating them removed these modes from the
    constraints, and the design made one of them unstable, measured on the 5-DG bus of
    benchmarks/bench_design_scale.py. ``tests/test_design_ssa.py`` checks that no mode below the cut is lost.)
    """
    split = qss_split(A)
    return None if split is None else split[0]


def _spectrum(A: np.ndarray):
    """``(λ, V, V⁻¹, |λ|, candidate cuts fastest first)`` of ``A`` for :func:`qss_split` and
    :func:`split_blocks` (one eigen-decomposition for both), or None (too small, not finite, singular ``V``).
    The cuts are the gaps (ratio ≥ :data:`QSS_CAND_GAP`) of the sorted ``|λ|`` whose upper side is above
    :data:`QSS_MIN`."""
    n = A.shape[0]
    if n < 2 or not np.all(np.isfinite(A)):
        return None
    try:
        lam, V = np.linalg.eig(A)
        W = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return None
    mag = np.abs(lam)
    r = np.sort(mag)
    cuts = [math.sqrt(max(r[i], 1e-300) * r[i + 1]) for i in range(r.size - 1)
            if r[i + 1] >= QSS_MIN and r[i + 1] / max(r[i], 1e-300) >= QSS_CAND_GAP]
    return lam, V, W, mag, cuts[::-1]


def qss_split(A: np.ndarray, spectrum=None) -> tuple[np.ndarray, Qss, np.ndarray] | None:
    """:func:`qss_states` with what its acceptance test computed: ``(mask, Qss(A, mask), eigenvalues of the
    slow block)``, or None (for a caller that decouples the slow block further: the same decoupling is not
    computed twice). ``spectrum``: :func:`_spectrum` of ``A`` where the caller has it."""
    sp = _spectrum(A) if spectrum is None else spectrum
    if sp is None:
        return None
    lam, V, W, mag, cuts = sp
    n = A.shape[0]
    for cut in cuts:
        fast_modes = mag > cut
        part = np.real(V[:, fast_modes] * W[fast_modes, :].T).sum(axis=1)
        mask = part > 0.5
        if not 0 < int(mask.sum()) < n or int(mask.sum()) != int(fast_modes.sum()):
            continue
        try:
            q = Qss(A, mask)
        except (np.linalg.LinAlgError, ValueError):
            continue
        ls = _accepted(A, lam, mag, cut, q)
        if ls is not None:
            return mask, q, ls
    return None


def _accepted(A: np.ndarray, lam: np.ndarray, mag: np.ndarray, cut: float, q: Qss) -> np.ndarray | None:
    """The acceptance test of a cut (:func:`qss_states`): converged, the fast block's eigenvalues all above
    ``cut``, the slow block's all below, and the slow eigenvalues of ``A`` matched both ways. Returns the
    slow block's eigenvalues where accepted, else None."""
    try:
        l22, ls = np.linalg.eigvals(q.F), np.linalg.eigvals(q.A)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not q.converged or np.min(np.abs(l22)) <= cut or np.max(np.abs(ls)) >= cut:
        return None
    slow = lam[mag <= cut]
    if slow.size != ls.size:
        return None
    err = np.array([np.min(np.abs(ls - z)) for z in slow] + [np.min(np.abs(slow - z)) for z in ls])
    # A_s has the slow eigenvalues of A exactly; what is compared is limited by the backward error of the
    # eigenvalues of the whole A (~1e-16·‖A‖, ‖A‖ ≥ max |λ|): 1e-6 relative plus 1e-12 of max |λ|
    ok = np.all(err <= 1e-6 * np.concatenate([np.abs(slow), np.abs(ls)]) + 1e-12 * float(np.max(mag)))
    return ls if ok else None


def split_blocks(A: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A_s, F)``: the slow and fast blocks of an exact block triangle similar to ``A`` (or None).

    First the states of :func:`qss_states`. Where no set of states carries the modes beyond a gap (a fast
    mode spread over many states: the voltage of a node held by an automatic shunt is the sum of the
    currents into it, ``v = R_sh·Σ i``, a mode near ``−R_sh/L`` in which each coupling current takes
    less than half the participation), the coordinates are rotated first: ``Q = [Q_f, Q_s]`` orthogonal
    with ``Q_f`` an orthonormal basis of the fast modes' left invariant subspace (real and imaginary parts
    of the rows of ``V⁻¹``), so that in ``Qᵀ·A·Q`` the fast coordinates are exactly those modes (the
    lower-left block is round-off only) and :class:`Qss` removes what is left; an orthogonal similarity
    loses nothing in conditioning. The same acceptance test as :func:`qss_states` (separation on both sides
    of the cut, converged decoupling, slow eigenvalues matched both ways); the fastest accepted cut.
    """
    import scipy.linalg as sla

    sp = _spectrum(A)
    if sp is None:
        return None
    split = qss_split(A, sp)
    if split is not None:
        q = split[1]
        return q.A, q.F
    lam, _V, W, mag, cuts = sp
    n = A.shape[0]
    for cut in cuts:
        fm = mag > cut
        k = int(fm.sum())
        rows = W[fm, :] / np.linalg.norm(W[fm, :], axis=1, keepdims=True)
        basis = np.vstack([rows.real, rows.imag]).T                 # n × 2k, rank k (conjugate pairs)
        try:
            # pivoted QR: Q orthogonal n × n, its first k columns an orthonormal basis of the rank-k span
            Q, R, _piv = sla.qr(basis, pivoting=True)
        except (np.linalg.LinAlgError, ValueError):
            continue
        d = np.abs(np.diag(R))
        if d.size <= k or d[k - 1] <= 1e-8 * d[0] or d[k] > 1e-8 * d[0]:
            continue                                              # not a clean rank-k fast subspace
        At = Q.T @ A @ Q
        mask = np.zeros(n, bool)
        mask[:k] = True
        try:
            q = Qss(At, mask)
        except (np.linalg.LinAlgError, ValueError):
            continue
        if _accepted(At, lam, mag, cut, q) is not None:
            return q.A, q.F
    return None

