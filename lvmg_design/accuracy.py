"""How accurate each computed eigenvalue is, and verdicts only where the arithmetic supports them.

A backward-stable eigensolver returns the exact eigenvalues of ``A + E`` with ``‖E‖ ≈ eps·‖A‖``
(LAPACK balances first: ``‖A_b‖`` of the balanced matrix ``A_b = D⁻¹·A·D``). To first order an
eigenvalue then moves by at most

    |δλ_i| ≤ κ_i · eps · ‖A_b‖_F,        κ_i = ‖y_i‖·‖x_i‖ / |y_iᴴ·x_i|,

with ``x_i``, ``y_i`` the right and left eigenvectors (Wilkinson's condition number; Golub & Van
Loan, *Matrix Computations*, 4th ed., §7.2.2). :func:`eigen_errors` gives this bound, times
:data:`SAFETY`, for every eigenvalue.

A verdict -- stable, meets the decay floor ``σ_min``, meets the damping floor ``ζ_min`` -- is
*supported* by an eigenvalue when it lies farther from the boundary than its bound, or when the
eigenvalue is known to :data:`REL_RESOLVED` relative accuracy (then it sits on the boundary: a
margin of zero, as a design's boundary search produces by construction). Extreme but
accepted gains break this: with an inner voltage loop ``Kpv = 1e12`` the integrator modes sit at
``−Kiv/Kpv ≈ −4e-10 1/s`` while ``eps·‖A_b‖ ≈ 1e-5``, and a plain eigensolver reports ``+5.5e-7``
(unstable). So does an ordinary design answer in a stiff network model: it sits on its floor by construction,
and the droop modes of a 100-DG network-dynamic bus carry a priori bounds of ±0.13-0.34 1/s. Where the first-
order bound does not support a verdict, :func:`resolve_modal` first tries an a posteriori bound
(:func:`posterior_errors`): the decoupled slow block's eigenpairs (the same exact decoupling as below, one
level) with their residuals computed in extended precision bound the eigenvalues of the whole matrix to
~1e-7 1/s there, and the doubtful eigenvalues are replaced by the slow block's. Then the movement under
random backward perturbations (:func:`_observed_errors`: clusters, where first order fails). Then the
exact slow/fast decoupling of
:mod:`lvmg_design.decouple` (Chang transformation, repeated while a fast group separates): each block
has its own, much smaller norm, and the slow block's eigenvalues are accurate to its own bound
(measured on that spec: ``−3.900e-10 ± 5e-11`` against ``−3.9e-10`` from 60-digit arithmetic on the
same matrix). Where the decoupling resolves every doubtful eigenvalue, those eigenvalues are replaced
by the decoupled ones and a note says so; otherwise :class:`~lvmg_design.errors.IllConditioned` is
raised (exit 2) naming the DG parameter that makes the matrix so stiff and the accuracy reached.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from .errors import IllConditioned

EPS = float(np.finfo(float).eps)
#: factor on the first-order bound κ·eps·‖A_b‖_F. One: the bound is pessimistic already (the Frobenius
#: norm is at least the 2-norm, and LAPACK's backward error is in practice a fraction of eps·‖A_b‖_F):
#: measured against 60-digit arithmetic on the same matrices (Kpv = 1e12 and Kpc = 1e12 on the paper's
#: detailed microgrid), the actual errors of the decoupled eigenvalues are 1e-13 where the bound says 5e-11
SAFETY = 1.0
#: the accuracy estimate (one eigen-decomposition with left and right vectors) is made up to this many
#: states; above it the verdict carries a note that it was not estimated (cost O(n³), like the analysis)
MAX_STATES = 2000
#: levels of the repeated slow/fast decoupling
MAX_LEVELS = 4
#: an eigenvalue known to this relative accuracy is resolved, however near a boundary it lies: its
#: distance to the boundary is then a margin of (nearly) zero -- a design's own boundary search lands
#: there by construction (measured: −13.3+132j known to ±1.3e-13 at the damping floor, relative 1e-15);
#: the fault this module exists for is an eigenvalue not even known to one digit (+5.5e-7 ± 1.4e-5).
#: 1e-6: the network models' droop modes (±1e-5 on 80 1/s, 1.5e-7) stay as computed
REL_RESOLVED = 1e-6
#: a posteriori bounds (:func:`posterior_errors`) larger than this share of the distance to the nearest other
#: slow eigenvalue decide nothing: first order holds only while the perturbation is small against that gap
GAP_SHARE = 0.1


def eigen_errors(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues of ``A``, their first-order error bounds and participation weights.

    Returns
    -------
    tuple
        ``(lam, err, weight)``: eigenvalues (of the balanced matrix: the same spectrum), ``SAFETY·κ_i·
        eps·‖A_b‖_F`` and ``|y_ki·x_ki|`` normalised per mode (participation factors; a diagonal
        similarity leaves them unchanged), shape ``(n, modes)``.
    """
    import scipy.linalg as sla

    A = np.asarray(A, float)
    if A.shape[0] == 0:
        return np.zeros(0, complex), np.zeros(0), np.zeros((0, 0))
    Ab, _t = sla.matrix_balance(A, permute=False)
    lam, left, right = sla.eig(Ab, left=True, right=True)
    dot = np.abs(np.sum(left.conj() * right, axis=0))
    norms = np.linalg.norm(left, axis=0) * np.linalg.norm(right, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(dot > 0, norms / dot, np.inf)
        w = np.abs(left.conj() * right)
        w = w / np.where(w.sum(axis=0) > 0, w.sum(axis=0), 1.0)
    return lam, SAFETY * kappa * EPS * float(np.linalg.norm(Ab, "fro")), w


def boundary_distance(lam: np.ndarray, sigma: float = 0.0, zeta: float = 0.0) -> np.ndarray:
    """Distance of each eigenvalue to the nearest decision boundary: ``Re λ = 0``, ``Re λ = −σ``
    (when ``σ > 0``) and the damping sector's edge ``ζ(λ) = ζ_min`` (when ``ζ_min > 0``)."""
    lam = np.asarray(lam, complex)
    d = np.abs(lam.real)
    if sigma > 0:
        d = np.minimum(d, np.abs(lam.real + sigma))
    if zeta > 0:
        # the sector edge is the ray Re λ = −ζ/√(1−ζ²)·|Im λ|; distance of λ to that line through 0
        c, s = zeta, math.sqrt(max(1.0 - zeta * zeta, 0.0))
        d = np.minimum(d, np.abs(s * lam.real + c * np.abs(lam.imag)))
    return d


def _doubtful(lam: np.ndarray, err: np.ndarray, sigma: float, zeta: float) -> np.ndarray:
    """Eigenvalues whose verdict is round-off: nearer a boundary than their bound, and not known to
    :data:`REL_RESOLVED` relative accuracy."""
    return (err >= boundary_distance(lam, sigma, zeta)) & (err > REL_RESOLVED * np.abs(lam))


#: random backward perturbations of the balanced matrix tried by :func:`_observed_errors` (fixed seed:
#: the same matrix, the same estimate), and the factor on the largest eigenvalue movement they cause
OBSERVED_TRIALS = 3
OBSERVED_SAFETY = 10.0


def _observed_errors(A: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """An a posteriori error estimate of every eigenvalue: how far it moves under random perturbations of
    the size of the eigensolver's backward error (``eps·‖A_b‖_F`` on the balanced matrix), times
    :data:`OBSERVED_SAFETY`.

    Wilkinson's first-order bound of :func:`eigen_errors` treats each eigenvalue alone: in a cluster of
    nearly equal modes (many near-identical DGs on one feeder) the individual condition numbers are
    huge while the eigenvalues themselves move little (measured: a 120-DG network-dynamic feeder, a
    mode at −51.5+290j bounded by ±640 1/s moves by less than 1e-6 under such perturbations). Where the
    arithmetic really is at its end (``Kpv = 1e12``: the integrator modes at −3.9e-10 move by ~1e-6)
    the perturbations show it just as the bound does, and the decoupling or the refusal follows.
    """
    from scipy.linalg import eigvals, matrix_balance

    B, _T = matrix_balance(A, permute=True, scale=True)
    size = EPS * float(np.linalg.norm(B, "fro"))
    rng = np.random.default_rng(20261217)
    moved = np.zeros(lam.size)
    for _ in range(OBSERVED_TRIALS):
        E = rng.standard_normal(B.shape)
        l2 = eigvals(B + E * (size / float(np.linalg.norm(E, "fro"))))
        moved = np.maximum(moved, np.abs(lam - l2[_match(lam, l2)]))
    return OBSERVED_SAFETY * moved


def posterior_errors(A: np.ndarray, q: Any, lam: np.ndarray, ks, V: np.ndarray, Y: np.ndarray,
                     H: np.ndarray) -> np.ndarray:
    """A posteriori error bounds of slow eigenvalues ``lam[ks]`` of the decoupled block ``q.A`` as eigenvalues
    of ``A`` (``inf`` where first order is not to be trusted).

    ``q``: the exact slow/fast decoupling of ``A`` (:class:`lvmg_design.decouple.Qss` or the design evaluator's
    own; attributes ``s``, ``f``, ``L``, ``A12``, ``A``), ``lam`` every eigenvalue of ``q.A`` (the gaps), ``V``,
    ``Y`` the right and left eigenvectors of ``q.A`` of the modes ``ks`` (columns, ``Yᴴ·q.A = λ·Yᴴ``) and
    ``H`` the fast part of the whole matrix's left eigenvectors (columns: ``H = −η`` with
    ``ηᴴ·(λI − F) = −yᴴ·A12``).

    With ``T = [[I, 0], [L, I]]`` the decoupling gives ``T⁻¹·A·T = [[A_s, A12], [R, F]]``, ``A_s = A11 + A12·L``,
    ``R = A21 + A22·L − L·A_s`` (zero for the exact Riccati solution). The computed pair ``(λ, v)`` of ``A_s``
    with residual ``r = A_s·v − λ·v`` makes ``λ`` an exact eigenvalue of ``T⁻¹·A·T + E``,
    ``E = [[−r·vᴴ/‖v‖², 0], [−R, 0]]`` (block upper triangular, right vector ``[v; 0]``, left ``[y; η]``). The
    eigenvalue of ``A`` is then ``λ − (yᴴ·r + ηᴴ·R·v)/(yᴴ·v)`` to first order (Golub & Van Loan, *Matrix
    Computations*, 4th ed., §7.2.2), an expression that does not change under a diagonal scaling of the
    states. Bounded by

        ``e₁ = (|yᴴ·r| + |ηᴴ·R·v| + |y|ᵀ·ρ + |η|ᵀ·ρ_R) / |yᴴ·v|``

    with ``ρ``, ``ρ_R`` the componentwise rounding of ``r`` and ``R·v``, which are computed in extended
    precision (``numpy.longdouble``: the products of the stiff rows cancel, ~1e11 at 8 DGs, and in double their
    rounding bound ``n·eps·|A|·|v|`` is ~1e-4 1/s where the residuals themselves are ~1e-7; where the platform's
    ``longdouble`` is double, the bound is that of double and decides less often). The second-order term is
    bounded by ``e₂²/gap`` with ``e₂`` the same bound in norms after LAPACK's balancing of ``A_s`` (``κ·‖E‖``)
    and ``gap`` the distance to the nearest other slow eigenvalue; where ``e₂`` exceeds :data:`GAP_SHARE` of
    ``gap`` (a cluster, a coalescence) first order does not hold: ``inf``.

    Unlike :func:`eigen_errors` (a priori: ``κ·eps·‖A_b‖_F`` of a block whose norm the stiff rows keep
    ~1e10), this measures how far the computed pair is from exact: on the droop modes of a 100-DG
    network-dynamic bus ~1e-7 1/s against ±0.13-0.34 a priori.
    """
    import scipy.linalg as sla

    ks = np.asarray(ks, int)
    out = np.full(ks.size, np.inf)
    if not ks.size:
        return out
    s, f = q.s, q.f
    ld = np.longdouble
    A11, A21, A22 = A[np.ix_(s, s)], A[np.ix_(f, s)], A[np.ix_(f, f)]
    gamma = A.shape[0] * float(np.finfo(ld).eps)
    gamma_d = A.shape[0] * EPS                       # the double products with the small residuals
    mu = lam[ks]
    # r = A_s·v − λv = A11·v + A12·(L·v) − λv and R·v = A21·v + A22·(L·v) − L·(A_s·v), in extended precision
    Vx, Lx = V.astype(np.clongdouble), q.L.astype(ld)
    LV = Lx @ Vx
    AV = A11.astype(ld) @ Vx + q.A12.astype(ld) @ LV
    Rs = (AV - Vx * mu.astype(np.clongdouble)[None, :]).astype(complex)
    RV = (A21.astype(ld) @ Vx + A22.astype(ld) @ LV - Lx @ AV).astype(complex)
    aV, aL, aA12 = np.abs(V), np.abs(q.L), np.abs(q.A12)
    aLV = aL @ aV
    aAV = np.abs(A11) @ aV + aA12 @ aLV
    rho = gamma * (aAV + aV * np.abs(mu)[None, :])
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
        others = np.delete(lam, k)
        gap = float(np.min(np.abs(others - lam[k]))) if others.size else np.inf
        if e2[j] <= GAP_SHARE * gap:
            out[j] = e1[j] + e2[j] ** 2 / gap
    return out


def _posterior(A: np.ndarray, lam: np.ndarray, err: np.ndarray, doubt: np.ndarray):
    """``(lam, err)`` with the doubtful eigenvalues replaced by their partners in the slow block of the exact
    slow/fast decoupling and their a posteriori bounds (:func:`posterior_errors`), or None (no decoupling, a
    doubtful eigenvalue with no slow partner within its a priori bound)."""
    import scipy.linalg as sla

    from .decouple import fast_eig, qss_split, whole_vectors

    split = qss_split(A)
    if split is None:
        return None
    _mask, q, _ls = split
    try:
        ls, Y, V = sla.eig(q.A, left=True, right=True)
    except (np.linalg.LinAlgError, ValueError):
        return None
    idx = np.flatnonzero(doubt)
    if idx.size > ls.size:
        return None
    ks = _match(lam[idx], ls)
    if np.any(np.abs(lam[idx] - ls[ks]) > err[idx]):   # not the same eigenvalue (or a fast one)
        return None
    try:
        vl, _vr = whole_vectors(q, ls[ks], Y[:, ks], V[:, ks], fast_eig(q.F))
    except np.linalg.LinAlgError:
        return None
    e = posterior_errors(A, q, ls, ks, V[:, ks], Y[:, ks], vl[q.f])
    lam2, err2 = lam.copy(), err.copy()
    lam2[idx], err2[idx] = ls[ks], e
    return lam2, err2


def _decoupled(A: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Eigenvalues and error bounds from the repeated exact slow/fast decoupling, or ``None`` when no
    fast group separates (:func:`lvmg_design.decouple.qss_states`)."""
    from .decouple import qss_split

    lams, errs = [], []
    block, levels = A, 0
    while levels < MAX_LEVELS:
        split = qss_split(block)
        if split is None:
            break
        _mask, q, _ls = split                # the decoupling qss_states accepted (converged), not computed again
        lf, ef, _w = eigen_errors(q.F)
        lams.append(lf)
        errs.append(ef)
        block, levels = q.A, levels + 1
    if levels == 0:
        return None
    ls, es, _w = eigen_errors(block)
    return np.concatenate([*lams, ls]), np.concatenate([*errs, es])


def _match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index into ``b`` of the partner of each eigenvalue of ``a`` (the same spectrum, one to one)."""
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(a[:, None] - b[None, :])
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(a.size, dtype=int)
    out[rows] = cols
    return out


def _culprit(spec: Any, states: tuple[str, ...], weight: np.ndarray) -> str:
    """The spec path to name: the DG whose states carry the doubtful modes, and among its inner-loop
    gains the one farthest (in decades) from its default; ``dgs`` when no DG stands out."""
    share: dict[str, float] = {}
    for name, w in zip(states, weight, strict=False):
        dg = name.split(".")[1] if name.startswith("coupling.") else name.split(".")[0]
        share[dg] = share.get(dg, 0.0) + float(w)
    names = list(getattr(spec, "dg_names", []) or [d.name for d in spec.dgs])
    ranked = sorted((v, k) for k, v in share.items() if k in names)
    if not ranked:
        return "dgs"
    dg = ranked[-1][1]
    i = names.index(dg)
    inner = getattr(spec.dgs[i], "inner", None)
    if inner is not None:
        far, key = 0.0, None
        for k in ("Kpv", "Kiv", "Kpc", "Kic"):
            v, default = getattr(inner, k, None), type(inner).model_fields[k].default
            if v and default:
                dist = abs(math.log10(abs(v) / abs(default)))
                if dist > far:
                    far, key = dist, k
        if key is not None and far >= 3:           # three decades from the published set
            return f"dgs[{i}].inner.{key}"
    return f"dgs[{i}]"


def resolve_modal(sm: Any, modal: Any, spec: Any, scenario: str = "") -> Any:
    """``modal`` (a :class:`~lvmg_design.modal.ModalResult` of ``sm.A_r``) with every verdict supported.

    Eigenvalues within their error bound of a decision boundary (:func:`boundary_distance` with the
    spec's floors) are taken, in this order, from the decoupled slow block with their a posteriori bounds
    (:func:`posterior_errors`; the doubtful eigenvalues replaced, no note: they are the same eigenvalues,
    computed more accurately), kept where random backward perturbations move them less than their distance
    (:func:`_observed_errors`), or recomputed by the repeated exact slow/fast decoupling; if that resolves
    every one, the spectrum is taken from the decoupled blocks (a note says so), else
    :class:`~lvmg_design.errors.IllConditioned` is raised.

    Raises
    ------
    IllConditioned
        No arithmetic available here supports the verdict (exit 2 from the CLI, naming the field).
    """
    A = np.asarray(sm.A_r, float)
    n = A.shape[0]
    if n == 0 or n > MAX_STATES or not np.all(np.isfinite(A)):
        return modal
    c = spec.constraints
    sigma, zeta = float(c.min_decay_rate or 0.0), float(c.min_damping_ratio or 0.0)
    lam, err, weight = eigen_errors(A)
    doubt = _doubtful(lam, err, sigma, zeta)
    if not doubt.any():
        return modal
    # the first-order bound cannot support a verdict: a posteriori, first the residuals of the decoupled slow
    # block's pairs (accurate eigenvalues where the stiff rows make the whole matrix's inaccurate), then the
    # movement under random backward perturbations (clusters, where the first order does not hold)
    post = _posterior(A, lam, err, doubt)
    if post is not None and not _doubtful(*post, sigma, zeta).any():
        return _replaced(modal, post[0][doubt], old=lam[doubt])
    err = np.where(doubt, np.minimum(err, _observed_errors(A, lam)), err)
    doubt = _doubtful(lam, err, sigma, zeta)
    if not doubt.any():
        return modal
    where = f"scenario {scenario!r}: " if scenario else ""
    dec = _decoupled(A)
    if dec is not None and dec[0].size == n:
        lam2, err2 = dec
        if not _doubtful(lam2, err2, sigma, zeta).any():
            worst = float(np.max(err2[_match(lam[doubt], lam2)]))
            note = (f"{int(doubt.sum())} eigenvalue(s) near a decision boundary were not resolved by the whole "
                    f"matrix (accuracy ±{float(np.max(err[doubt])):.2g} 1/s); the spectrum is that of the exact "
                    f"slow/fast decoupling (accuracy ±{worst:.2g} 1/s there)")
            return _replaced(modal, lam2, note)
    worst = int(np.argmax(np.where(doubt, err, -np.inf)))
    field = _culprit(spec, tuple(sm.reduced_states), weight[:, doubt].sum(axis=1))
    z = lam[worst]
    raise IllConditioned(
        f"{where}the eigenvalue {z.real:.3g}{z.imag:+.3g}j is known only to ±{err[worst]:.2g} 1/s, which "
        "straddles the stability or constraint boundary, also after the exact slow/fast decoupling (state "
        f"matrix norm {np.linalg.norm(A, 'fro'):.3g}): double precision cannot support a verdict; bring this "
        "parameter nearer the range of the others (the model's time scales span more than 16 digits resolve)",
        field=field)


def _replaced(modal: Any, new: np.ndarray, note: str | None = None, old: np.ndarray | None = None) -> Any:
    """``modal`` with its eigenvalues replaced by partners in ``new`` (participation kept), and ``note`` added where
    given: every eigenvalue by its partner among ``new``, or with ``old``, the eigenvalue nearest each of ``old`` by
    the ``new`` one at the same place (one to one; the rest as computed)."""
    from .modal import ModalResult

    reduced = [m for m in modal.eigenvalues if not m.structural]
    red = np.array([m.eigenvalue for m in reduced], complex)
    if old is None:
        at, values = np.arange(red.size), new[_match(red, new)]
    else:
        at, values = _match(np.asarray(old, complex), red), new
    out = list(reduced)
    for k, z in zip(at, values, strict=True):
        out[k] = replace(reduced[k], eigenvalue=complex(z))
    return ModalResult.from_modes(out, modal.states, modal.notes if note is None else (*modal.notes, note))
