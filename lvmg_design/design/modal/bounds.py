"""Error bounds of the modal evaluator's slow eigenvalues, and the violations they decide alone.

The driver's evidence (the 1 % single-DG steps, the retreat onto the verification, the one-parameter brackets)
asks of a design point only whether it breaks a constraint. Where the decoupled rows of
:class:`lvmg_design.design.modal.evaluator.ModalEvaluator` put a violation inside
:data:`~lvmg_design.design.modal.evaluator.EXACT_BAND`, the exact measure of 701 states used to decide it (4.0 s
a step at 100 DGs); :func:`supported_breach` decides it from the row's eigenvalue and its a posteriori bound
(:func:`eig_bounds`) where the arithmetic supports the verdict, and leaves the rest to the exact measure.
:func:`supported_meets` does the same for a point that meets every constraint (the feasible side of the polish,
the evidence and the brackets, where the exact measure still cost 3.6 s a point at 100 DGs): the bound is the
one the verification's accuracy resolution uses (:func:`lvmg_design.accuracy.posterior_errors`), so a point the
rows call inside is one the verification gives a verdict on, not one it refuses as ill-conditioned.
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


def eig_bounds(A_r: np.ndarray, modes, ks) -> np.ndarray:
    """Error bounds of the slow eigenvalues ``modes.lam[ks]`` (``modes``: the evaluator's ``_SlowModes`` of
    ``A_r``) as eigenvalues of ``A_r``, a posteriori (``inf`` where first order is not to be trusted): the
    bound of the verification's accuracy resolution, :func:`lvmg_design.accuracy.posterior_errors` (one
    definition), on the evaluator's own decoupling and eigenvectors (the fast part of the left vectors from
    :meth:`lvmg_design.design.modal.slow._SlowModes.vectors`)."""
    from ...accuracy import posterior_errors

    ks = np.asarray(ks, int)
    if modes.q is None or not ks.size:
        return np.full(ks.size, np.inf)
    vl, _vr = modes.vectors(ks)
    return posterior_errors(A_r, modes.q, modes.lam, ks, modes.vs[:, ks], modes.yl[:, ks], vl[modes.q.f])


def _row_bounds(A_r: np.ndarray, modes, rows: list, c) -> list[float]:
    """The error bound of each row ``(value, kind, mode)`` in the row's own units (:func:`eig_bounds` over the
    margin's natural size, :func:`lvmg_design.constraints.margin_scale`): ``|δλ|/σ_n`` for decay,
    ``|δλ|/(|λ|·ζ_n)`` for damping, since ``|dζ/dλ| ≤ 1/|λ|``."""
    from ...constraints import margin_scale

    ks = sorted({k for _v, _kind, k in rows})
    bound = dict(zip(ks, eig_bounds(A_r, modes, ks), strict=True))
    sig_n, zeta_n = margin_scale("decay (1/s)", c), margin_scale("damping (-)", c)
    return [bound[k] / sig_n if kind == "decay" else bound[k] / (abs(modes.lam[k]) * zeta_n)
            for _v, kind, k in rows]


def supported_breach(A_r: np.ndarray, modes, rows: list, n_coupled: int, c) -> bool:
    """Some violated row (value > 0) of the coupled modes exceeds :data:`SUPPORT` times its error bound
    (:func:`_row_bounds`). A damping row counts only where its mode's droop share is clear of the threshold by
    :data:`SHARE_CLEAR` (the whole matrix classifies it the same) or the floor applies to every mode."""
    from ...constraints import DROOP_SHARE

    if modes.q is None:
        return False
    cand = [(val, kind, k) for kind, val, k in rows if val > 0 and k < n_coupled
            and (kind == "decay" or c.damping_modes == "all" or abs(modes.share[k] - DROOP_SHARE) > SHARE_CLEAR)]
    return any(val > SUPPORT * b for (val, _kind, _k), b in zip(cand, _row_bounds(A_r, modes, cand, c), strict=True))


#: a mode's droop share this close to :data:`lvmg_design.constraints.DROOP_SHARE` may be classified the other way
#: by the whole matrix (the slow block's share differs from it by ≤ 4e-6, the whole matrix's vectors of
#: :meth:`~lvmg_design.design.modal.slow._SlowModes.vectors` by round-off): its damping verdict is left to
#: the exact measure
SHARE_CLEAR = 1e-3


def supported_meets(A_r: np.ndarray, modes, rows: list, n_coupled: int, c, band: float) -> bool:
    """Every row within ``band`` of its floor (relative value above ``−band``) meets it by more than
    :data:`SUPPORT` times its error bound (:func:`eig_bounds`, carried to the row as in
    :func:`supported_breach`), no mode near the damping floor has a droop share within :data:`SHARE_CLEAR` of
    the threshold (the whole matrix then exempts or keeps the same modes), and the fast block's modes meet the
    decay floor by more than ``band``: the point meets the constraints of the whole matrix too. (Rows farther
    inside than ``band`` are decided by their values alone, :meth:`ModalEvaluator.margin`.) False where any
    row is violated, belongs to a class's differential block (no bound here) or its bound does not hold."""
    from ...constraints import DROOP_SHARE, margin_scale

    if modes.q is None or any(val > 0 for _kind, val, _k in rows):
        return False
    near = [(val, kind, k) for kind, val, k in rows if val > -band]
    if any(k >= n_coupled for _v, _kind, k in near):
        return False
    sig_n, zeta_n = margin_scale("decay (1/s)", c), margin_scale("damping (-)", c)
    lam = modes.lam
    if c.damping_modes != "all" and c.min_damping_ratio > 0:
        damp = (c.min_damping_ratio + lam.real / np.abs(lam)) / zeta_n
        unclear = (lam.imag < 0) & (damp > -band) & (np.abs(modes.share - DROOP_SHARE) <= SHARE_CLEAR)
        if unclear.any():
            return False
    if not all(-val > SUPPORT * b for (val, _kind, _k), b in zip(near, _row_bounds(A_r, modes, near, c), strict=True)):
        return False
    phi = modes.fast_eigenvalues()
    return bool(phi.size == 0 or np.max(phi.real + c.min_decay_rate) / sig_n < -band)
