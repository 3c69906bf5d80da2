"""The slow modes of a design point's reduced matrix: the exact slow/fast decoupling warm-started from the previous
point (:func:`_decouple`), the slow block's eigenvalues with their droop shares, and the whole matrix's eigenvectors
on demand (:class:`_SlowModes`); the small class blocks in stacked calls (:func:`_eig_batch`). Used by
:class:`lvmg_design.design.modal.evaluator.ModalEvaluator` and the rows' error bounds
(:mod:`lvmg_design.design.modal.bounds`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class _Decoupled:
    A: np.ndarray
    F: np.ndarray
    L: np.ndarray
    A12: np.ndarray
    s: np.ndarray
    f: np.ndarray
    converged: bool


def _decouple(A: np.ndarray, fast: np.ndarray, L0: np.ndarray | None) -> _Decoupled:
    """The decoupling of :class:`lvmg_design.decouple.Qss` (the same Riccati fixed point
    ``L ← A22⁻¹·(L·A_s − A21)``), started from the previous design point's ``L`` where its shape fits
    (one or two steps instead of several from the quasi-steady state ``−A22⁻¹·A21``)."""
    import scipy.linalg as sla

    from ...decouple import Qss

    f, sl = fast, ~fast
    A11, A12 = A[np.ix_(sl, sl)], A[np.ix_(sl, f)]
    A21, A22 = A[np.ix_(f, sl)], A[np.ix_(f, f)]
    lu = sla.lu_factor(A22)
    L = L0 if L0 is not None and L0.shape == A21.shape else -sla.lu_solve(lu, A21)
    converged = False
    for _ in range(Qss.MAX_STEPS):
        L_new = sla.lu_solve(lu, L @ (A11 + A12 @ L) - A21)
        change = np.max(np.abs(L_new - L)) / max(np.max(np.abs(L_new)), 1e-300)
        L = L_new
        if change <= Qss.TOL:
            converged = True
            break
    return _Decoupled(A11 + A12 @ L, A22 - L @ A12, L, A12, sl, f, converged)


#: shares this close to :data:`lvmg_design.constraints.DROOP_SHARE` are taken from the whole matrix's
#: eigenvectors: the slow block's own ones leave out the fast states' participation, measured ≤ 4e-6 (10-DG
#: feeder; 1e-7 on the 20-DG bus), so farther than this band their selection is the same
SHARE_BAND = 1e-2


class _SlowModes:
    """The slow modes of ``A_r`` (:func:`_slow_eig`): ``lam``, the droop ``share`` of each, and the right and
    left eigenvectors of the whole ``A_r`` (columns, ``vlᴴ·A_r = λ·vlᴴ``) built on demand for chosen modes
    (:meth:`vectors`: the rows' gradients need them for the modes near their floor only)."""

    def __init__(self, lam, yl, vs, q, droop):
        from ...constraints import DROOP_SHARE, droop_shares

        self.lam, self.yl, self.vs, self.q = lam, yl, vs, q
        self._UF = None
        if q is None:                       # no decoupling: yl, vs are the whole matrix's
            self.share = droop_shares(yl, vs, droop)
            return
        self.share = droop_shares(yl, vs, droop[q.s])
        near = np.flatnonzero(np.abs(self.share - DROOP_SHARE) < SHARE_BAND)
        if near.size:                       # on the threshold: the whole matrix's participation decides
            vl, vr = self.vectors(near)
            self.share[near] = droop_shares(vl, vr, droop)

    def _fast(self):
        """``(φ, U, U⁻¹)``: the eigen-decomposition of the fast block ``F`` (once per point, on first use)."""
        from ...decouple import fast_eig

        if self._UF is None:
            self._UF = fast_eig(self.q.F)
        return self._UF

    def fast_eigenvalues(self) -> np.ndarray:
        """The eigenvalues of the fast block (none without a decoupling)."""
        return np.zeros(0, complex) if self.q is None else self._fast()[0]

    def vectors(self, ks) -> tuple[np.ndarray, np.ndarray]:
        """``(vl, vr)`` of the whole ``A_r`` for the modes ``ks`` (:func:`lvmg_design.decouple.whole_vectors`; the
        fast block's eigen-decomposition once per point, on first use)."""
        from ...decouple import whole_vectors

        ks = np.asarray(ks, int)
        if self.q is None:
            return self.yl[:, ks], self.vs[:, ks]
        return whole_vectors(self.q, self.lam[ks], self.yl[:, ks], self.vs[:, ks], self._fast())


def _slow_eig(s, A_r: np.ndarray) -> _SlowModes:
    """(``s``: the evaluator's ``_Scenario``: its chosen fast states, last decoupling and droop states.)

    The eigenvalues of ``A_r`` with their droop shares and (on demand) left and right eigenvectors, the very
    fast states decoupled exactly first (:class:`lvmg_design.decouple.Qss`, chosen once per scenario by
    :func:`lvmg_design.decouple.qss_states`): a dense eigen-decomposition of the stiff network-dynamic matrix
    has a backward error ``~1e-16·‖A‖`` that moves the droop modes by ~1e-3 1/s (measured on the 5-DG bus),
    the decoupled slow block has them to its own precision. Only the slow modes are returned (the fast ones,
    beyond the cut of ``qss_states`` above 1e8 1/s, are far from any floor); their eigenvectors of ``A_r``
    are those of :meth:`_SlowModes.vectors`.
    """
    import scipy.linalg as sla

    from ...decouple import qss_states

    q = None
    if not s.fast_chosen or s.fast is not None:
        if not s.fast_chosen:
            s.fast, s.fast_chosen = qss_states(A_r), True
        if s.fast is not None:
            try:
                q = _decouple(A_r, s.fast, s.L)
            except (np.linalg.LinAlgError, ValueError):
                q = None
            if q is not None and not q.converged:
                q = None
            if q is None:                       # the split moved: choose it again here
                s.fast, s.L = qss_states(A_r), None
                if s.fast is not None:
                    q = _decouple(A_r, s.fast, None)
                    q = q if q.converged else None
    if q is None:
        lam, vl, vr = sla.eig(A_r, left=True, right=True)
        return _SlowModes(lam, vl, vr, None, s.droop)
    s.L = q.L
    lam, yl, vs = sla.eig(q.A, left=True, right=True)
    return _SlowModes(lam, yl, vs, q, s.droop)


def _eig_batch(mats: list) -> list:
    """``[(λ, vl, vr)]`` of small dense blocks (columns, ``vlᴴ·A = λ·vlᴴ``, ``vlᴴ·vr = I``), the blocks of one
    size in one stacked LAPACK call: the left eigenvectors are the rows of ``vr⁻¹`` (simple eigenvalues)."""
    out: list = [None] * len(mats)
    for n in sorted({M.shape[0] for M in mats}):
        idx = [i for i, M in enumerate(mats) if M.shape[0] == n]
        lam, V = np.linalg.eig(np.stack([mats[i] for i in idx]))
        Yh = np.linalg.inv(V)
        for b, i in enumerate(idx):
            out[i] = (lam[b], Yh[b].conj().T, V[b])
    return out
