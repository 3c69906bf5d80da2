"""Error bounds of the modal evaluator's slow eigenvalues, and the violations they decide alone.

The driver's evidence (the 1 % single-DG steps, the retreat onto the verification, the one-parameter brackets)
asks of a design point only whether it breaks a constraint. Where the decoupled rows of
:class:`lvmg_design.design.modal.evaluator.ModalEvaluator` put a violation inside
:data:`~lvmg_design.design.modal.evaluator.EXACT_BAND`, the exact measure of 701 states used to decide it (4.0 s
a step at 100 DGs); :func:`supported_breach` decides it from the row's eigenvalue and its a posteriori bound
(:func:`eig_bounds`) where the arithmetic supports the verdict, and leaves the rest to the exact measure.
"""

from __future__ import annotations

import numpy as np

#: inside :data:`~lvmg_design.design.modal.evaluator.EXACT_BAND` a violated row decides "breaks" alone where its
#: eigenvalue's error bound (:func:`eig_bounds`: a posteriori, first order) times this factor is smaller than
#: its value: a 1 % step of the evidence typically lands ~1e-4-5e-3 outside, the bound is ~1e-9 relative on
#: the droop modes and at most 2e-7 on any slow mode (measured on the 8- and 20-DG buses;
#: tests/test_design_modal.py), so the factor costs nothing where it holds, and a first-order bound that is
#: off by less than 10x stays safe
SUPPORT = 10.0
#: a bound larger than this share of the distance to the nearest other slow eigenvalue does not decide: first
#: order holds only while the perturbation is small against that gap (near a coalescence it is not)
GAP_SHARE = 0.1


def eig_bounds(A_r: np.ndarray, modes, ks) -> np.ndarray:
    """Error bounds of the slow eigenvalues ``modes.lam[ks]`` (``modes``: the evaluator's ``_SlowModes`` of
    ``A_r``) as eigenvalues of ``A_r``, a posteriori (``inf``
    where first order is not to be trusted).

    With ``T = [[I, 0], [L, I]]`` the decoupling gives ``T⁻¹·A_r·T = [[A_s, A12], [R, F]]``, ``A_s = A11 + A12·L``,
    ``R = A21 + A22·L − L·A_s`` (zero for the exact Riccati solution). The computed pair ``(λ, v)`` of ``A_s``
    with residual ``r = A_s·v − λ·v`` makes ``λ`` an exact eigenvalue of ``T⁻¹·A_r·T + E``,
    ``E = [[−r·vᴴ/‖v‖², 0], [−R, 0]]`` (block upper triangular, right vector ``[v; 0]``, left ``[y; η]`` with
    ``ηᴴ = yᴴ·A12·(λI − F)⁻¹``: :meth:`lvmg_design.design.modal.evaluator._SlowModes.vectors`). The eigenvalue
    of ``A_r`` is then ``λ − (yᴴ·r + ηᴴ·R·v)/(yᴴ·v)`` to first order (Golub & Van Loan, *Matrix
    Computations*, 4th ed., §7.2.2), an expression that does not change under a diagonal scaling of the
    states. Bounded by

        ``e₁ = (|yᴴ·r| + |ηᴴ·R·v| + |y|ᵀ·ρ + |η|ᵀ·ρ_R) / |yᴴ·v|``

    with ``ρ``, ``ρ_R`` the componentwise rounding of ``r`` and ``R·v``, which are computed in extended
    precision (``numpy.longdouble``: the products of the stiff rows cancel, ~1e11 at 8 DGs, and in double their
    rounding bound ``n·eps·|A|·|v|`` is ~1e-4 1/s where the residuals themselves are ~1e-7; where the platform's
    ``longdouble`` is double, the bound is that of double and decides less often). The second-order term is
    bounded by ``e₂²/gap`` with ``e₂`` the same bound in norms after LAPACK's balancing of ``A_s`` (``κ·‖E‖``)
    and ``gap`` the distance to the nearest other slow eigenvalue; where ``e₂`` exceeds :data:`GAP_SHARE` of
    ``gap`` (a cluster, a coalescence) first order does not hold: ``inf``."""
    import scipy.linalg as sla

    from ...accuracy import EPS

    q = modes.q
    ks = np.asarray(ks, int)
    out = np.full(ks.size, np.inf)
    if q is None or not ks.size:
        return out
    s, f = q.s, q.f
    ld = np.longdouble
    A11, A21, A22 = A_r[np.ix_(s, s)], A_r[np.ix_(f, s)], A_r[np.ix_(f, f)]
    gamma = A_r.shape[0] * float(np.finfo(ld).eps)
    gamma_d = A_r.shape[0] * EPS                     # the double products with the small residuals
    lam, V, Y = modes.lam[ks], modes.vs[:, ks], modes.yl[:, ks]
    vl, _vr = modes.vectors(ks)
    H = vl[f]                                        # −η, columns
    # r = A_s·v − λv = A11·v + A12·(L·v) − λv and R·v = A21·v + A22·(L·v) − L·(A_s·v), in extended precision
    Vx, Lx = V.astype(np.clongdouble), q.L.astype(ld)
    LV = Lx @ Vx
    AV = A11.astype(ld) @ Vx + q.A12.astype(ld) @ LV
    Rs = (AV - Vx * lam.astype(np.clongdouble)[None, :]).astype(complex)
    RV = (A21.astype(ld) @ Vx + A22.astype(ld) @ LV - Lx @ AV).astype(complex)
    aV, aL, aA12 = np.abs(V), np.abs(q.L), np.abs(q.A12)
    aLV = aL @ aV
    aAV = np.abs(A11) @ aV + aA12 @ aLV
    rho = gamma * (aAV + aV * np.abs(lam)[None, :])
    rho_r = gamma * (np.abs(A21) @ aV + np.abs(A22) @ aLV + aL @ aAV)
    den = np.abs(np.sum(Y.conj() * V, axis=0))
    e1 = (np.abs(np.sum(Y.conj() * Rs, axis=0)) + np.abs(np.sum(H.conj() * RV, axis=0))
          + np.sum(np.abs(Y) * (rho + gamma_d * np.abs(Rs)), axis=0)
          + np.sum(np.abs(H) * (rho_r + gamma_d * np.abs(RV)), axis=0)) / den
    _B, (dsc, _perm) = sla.matrix_balance(q.A, permute=False, separate=True)
    nrm = np.linalg.norm
    e2 = (nrm(Y * dsc[:, None], axis=0) * nrm((np.abs(Rs) + rho) / dsc[:, None], axis=0)
          + nrm(H, axis=0) * nrm(np.abs(RV) + rho_r, axis=0)) / den
    for j, k in enumerate(ks):
        others = np.delete(modes.lam, k)
        gap = float(np.min(np.abs(others - modes.lam[k]))) if others.size else np.inf
        if e2[j] <= GAP_SHARE * gap:
            out[j] = e1[j] + e2[j] ** 2 / gap
    return out


def supported_breach(A_r: np.ndarray, modes, rows: list, n_coupled: int, c) -> bool:
    """Some violated row (value > 0) of the coupled modes exceeds :data:`SUPPORT` times its error bound
    (:func:`eig_bounds`, carried to the row: ``|δλ|/σ_n`` for decay, ``|δλ|/(|λ|·ζ_n)`` for damping, since
    ``|dζ/dλ| ≤ 1/|λ|``). A damping row counts only where its mode's droop share is clear of the threshold by
    1e-3 (the whole matrix classifies it the same) or the floor applies to every mode."""
    from ...constraints import DROOP_SHARE

    cand = [(val, kind, k) for kind, val, k in rows if val > 0 and k < n_coupled]
    if not cand or modes.q is None:
        return False
    ks = sorted({k for _v, _kind, k in cand})
    bound = dict(zip(ks, eig_bounds(A_r, modes, ks), strict=True))
    sig_n, zeta_n = max(c.min_decay_rate, 1.0), max(c.min_damping_ratio, 0.05)
    for val, kind, k in cand:
        if kind == "decay":
            b = bound[k] / sig_n
        elif c.damping_modes == "all" or abs(modes.share[k] - DROOP_SHARE) > 1e-3:
            b = bound[k] / (abs(modes.lam[k]) * zeta_n)
        else:
            continue
        if val > SUPPORT * b:
            return True
    return False
