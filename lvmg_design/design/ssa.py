"""Smoothed spectral abscissa constraints (Vanbiervliet, Vandereycken, Michiels, Vandewalle 2009).

For a square matrix ``M`` and ``s > α(M)`` (``α`` the spectral abscissa) let ``P(s)`` solve the
Lyapunov equation

    (M − sI)·P + P·(M − sI)ᴴ = −I,                 f(M, s) = trace P(s) = ‖(sI − M)⁻¹‖²_H2.

``f`` falls strictly from ``+∞`` (``s ↓ α``) to ``0`` (``s → ∞``), so ``f(M, s) = 1/ε`` has one
root ``α_ε(M)``: the *smoothed spectral abscissa*. Properties used here (all checked in
``tests/test_design_ssa.py``):

- an upper bound: ``α_ε(M) > α(M)`` (``f`` is finite only right of the spectrum), and
  ``α_ε(M) → α(M)`` as ``ε → 0``; for a normal ``M`` with one dominant mode ``α_ε − α ≈ ε/2``;
- smooth in ``M`` wherever it is defined, *also where eigenvalues coalesce*: ``P`` is an analytic
  function of the entries of ``M`` and ``s`` (no eigenvectors are involved), which is what the
  per-mode rows of :mod:`.spectral` lose when nearly identical units put their modes on the floor;
- an exact gradient from one adjoint Lyapunov equation ``(M − sI)ᴴ·Q + Q·(M − sI) = −I``:
  by the implicit function theorem on ``f(M, α_ε) = 1/ε``,

      dα_ε = Re trace(P·Q·dM) / trace(Q·P).

The constraints of one scenario, on the balanced, normalised reduced matrix ``A_n``:

- decay ``Re λ ≤ −σ_min``: ``α_ε(A_n) + σ_min/s ≤ 0`` (the shift commutes with ``α_ε``);
- damping ``ζ ≥ ζ_min``: ``α_ε(w·A_n) ≤ 0`` with ``w = √(1−ζ_min²) + j·ζ_min`` (rotation by
  ``asin ζ_min``, the Chilali–Gahinet sector of :mod:`.lmi` and :mod:`.spectral`; for
  ``λ = a + jb`` the pair gives ``Re(wλ) = c·a ∓ ζ_min·b``, the larger ``c·a + ζ_min|b| ≤ 0`` ⇔
  ``ζ ≥ ζ_min``). The complex ``n × n`` form has the spectrum of the real ``2n × 2n`` sector
  matrix of :func:`lvmg_design.certify.sector_matrix` at a quarter of its cost.

``ε`` is set per state: ``f/k = 1/ε_rel`` for ``k`` kept states, so one dominant mode sits
``≈ ε_rel/(2k)`` (in units of the median slow |λ|) below the constraint value whatever the size;
:data:`STAGES` is a continuation in ``ε_rel``, each stage warm-started from the previous one.

**Fast-mode projection.** Network-dynamic models carry shunt and line modes far left of the droop
modes (down to ``−1e10 1/s``) that no floor can bind. At the start point, the modes beyond the
widest gap of ``|Re λ|`` above :data:`FAST_MIN` (ratio at least :data:`FAST_GAP`, all of them well
damped) are split off by an ordered real Schur form ``A = Z·[[T11, T12], [0, T22]]·Zᵀ``; the
constraints use ``α_ε(T11)``, the restriction of ``A`` to its slow invariant subspace in an
orthonormal basis. ``α_ε`` with ``trace`` weighting is invariant under unitary similarity, so this
is independent of the basis, and smooth while the gap stays open. Its gradient: with
``G = ∂α_ε/∂T11`` and ``Y`` the solution of the Sylvester equation ``T22ᵀY − YT11ᵀ = T12ᵀG``,

    ∂α_ε/∂A = Z_s·G·Z_sᵀ − Z_f·Y·Z_sᵀ

(first-order perturbation of the invariant subspace, ``dT11 = Z_sᵀ·dA·Z_s + T12·X`` with
``T22X − XT11 = −Z_fᵀ·dA·Z_s``). The fast modes are still checked by the exact verification.

**Damping rule.** With ``constraints.damping_modes: droop`` (the default) on a network model, a damping
row acts on the droop modes only, as in :mod:`.spectral` and the numeric check: ``α_ε`` of the restriction
of the slow matrix to the invariant subspace of the modes selected by participation (:func:`droop_split`,
an ordered Schur form, with the gradient of :func:`lift`; the selection is
:func:`lvmg_design.constraints.damping_selection`, every mode where none is droop-dominated); the decay
row keeps every slow mode. With
``all``, or the simplified model (every state a droop state), the damping row covers every slow mode.
With ``network-dynamic`` the fast states are first
decoupled exactly (:class:`Qss`, chosen by :func:`qss_states`), so the slow block carries every mode
a floor can bind (README, "Design at fleet scale").

**Cost.** Per scenario and evaluation: one real Schur form (``n³``), one complex Schur form of
``T11``, and for each row a few triangular Lyapunov solves (LAPACK ``ztrsyl``, ``k³``) for the
root in ``s`` (safeguarded Newton, warm-started from the previous root and proposed by the modal
trace of :class:`ModalTrace`, ``O(n²)`` per step, so usually one ``P`` and one ``Q`` solve);
the parameter gradient is one reverse-mode sweep of CasADi through ``A_n(X)`` per row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..decouple import QSS_CAND_GAP, QSS_MIN, Qss, qss_states  # noqa: F401 (re-exported)
from .callback import vector_callback
from .rows import Row
from .rows import scenario_rows as rows_of
from .ssa_stages import REFINE_MAX_ITER, STAGES, WARM_MULTIPLIERS, Problem, StageOptions, solve  # noqa: F401

#: modes faster than this (1/s) may be split off as fast modes (network shunt and line modes)
FAST_MIN = 1e4
#: ... when a gap of at least this ratio in |Re λ| separates them from the rest
FAST_GAP = 10.0
#: ... and every one of them has at least this damping ratio (a floor could not bind on it)
FAST_ZETA = 0.5


# -- the smoothed abscissa of a triangular matrix -----------------------------------------------


def _lyap(Tm: np.ndarray, adjoint: bool) -> np.ndarray:
    """``Tm·X + X·Tmᴴ = −I`` (or ``Tmᴴ·X + X·Tm = −I``) for upper-triangular complex ``Tm``."""
    from scipy.linalg import lapack

    n = Tm.shape[0]
    x, scale, info = lapack.ztrsyl(Tm, Tm, -np.eye(n, dtype=complex), trana="C" if adjoint else "N",
                                   tranb="N" if adjoint else "C")
    if info < 0:
        raise ValueError(f"ztrsyl argument {-info}")
    return x / scale


def _trace_p(Tc: np.ndarray, s: float) -> tuple[float, np.ndarray]:
    P = _lyap(Tc - s * np.eye(Tc.shape[0]), adjoint=False)
    return float(np.trace(P).real), P


class ModalTrace:
    """``trace P(s)`` in ``O(n²)`` per ``s`` from an eigendecomposition ``T = X·Λ·X⁻¹`` (for the root search).

    With ``P = X·P̃·Xᴴ``: ``P̃_ij = C_ij/(2s − λ_i − λ̄_j)``, ``C = X⁻¹X⁻ᴴ``, so
    ``trace P(s) = Σ_ij M_ij/(2s − λ_i − λ̄_j)`` with ``M = C ∘ (XᴴX)ᵀ``, and its derivative in ``s``
    in closed form. Its accuracy falls with the condition of ``X`` (nearly defective modes), so it only
    proposes the root: :func:`abscissa_triangular` accepts it by the exact triangular Lyapunov solve.
    The eigenvectors of ``w·T`` are those of ``T``: one decomposition serves every row of a block.
    """

    def __init__(self, T: np.ndarray):
        lam, X = np.linalg.eig(T)
        Xi = np.linalg.inv(X)
        self.lam = lam
        self.M = (Xi @ Xi.conj().T) * (X.conj().T @ X).T
        # ‖X‖_F·‖X⁻¹‖_F ≥ cond₂(X): a bound without an SVD (measured 10 % of the 20-DG NLP with it)
        self.cond = float(np.linalg.norm(X) * np.linalg.norm(Xi))

    def root(self, w: complex, eps: float, s: float, alpha: float) -> float | None:
        """Newton on ``1/trace P − ε`` for ``w·T`` from ``s`` (None when it does not converge)."""
        lam = w * self.lam
        mu = lam[:, None] + lam.conj()[None, :]
        for _ in range(60):
            d = 2.0 * s - mu
            f = float(np.real(np.sum(self.M / d)))
            df = float(np.real(np.sum(-2.0 * self.M / d**2)))
            if not (f > 0 and df < 0 and math.isfinite(f)):
                return None
            phi, dphi = 1.0 / f - eps, -df / f**2
            step = s - phi / dphi
            if step <= alpha:
                step = 0.5 * (s + alpha)
            if abs(step - s) <= 1e-13 * max(abs(s - alpha), 1e-300):
                return step
            s = step
        return None


#: the modal root search (:class:`ModalTrace`) proposes the root when the eigenvector matrix of the block
#: is conditioned better than this (its trace then has ~1e-16·cond² ≤ 1e-8 relative error, near the
#: 1e-9 root tolerance); the exact solves accept or refine it either way, so this only decides cost
MODAL_MAX_COND = 1e4


def abscissa_triangular(Tc: np.ndarray, eps: float, s0: float | None = None, tol: float = 1e-10,
                        modal: tuple[ModalTrace, complex] | None = None
                        ) -> tuple[float, np.ndarray, np.ndarray]:
    """``α_ε`` of an upper-triangular complex ``Tc`` (its Schur form), with ``P`` and ``Q`` at the root.

    Safeguarded Newton on ``φ(s) = 1/trace P(s) − ε`` (``φ`` rises from ``−ε`` at ``s = α``; for one
    normal mode it is exactly linear), bracketed in ``(α, hi]``; ``s0`` a warm start. ``modal``
    (the :class:`ModalTrace` of the unrotated block and the rotation ``w``) proposes the start: the
    root of the modal trace, then the exact triangular solves check it (usually one ``P`` and one ``Q``).
    """
    n = Tc.shape[0]
    alpha = float(np.max(Tc.diagonal().real))
    if modal is not None and modal[0].cond <= MODAL_MAX_COND:
        guess = s0 if s0 is not None and s0 > alpha else alpha + 0.5 * eps * n
        r = modal[0].root(modal[1], eps, guess, alpha)
        if r is not None and r > alpha:
            s0 = r
    # the last diagonal entry of P in a Schur form ending in α is 1/(2(s − α)) ≤ trace P: φ(lo) ≤ 0
    lo, hi = alpha + 0.5 * eps, math.inf
    s = s0 if s0 is not None and s0 > lo else alpha + 0.5 * eps * n
    for _ in range(100):
        tr, P = _trace_p(Tc, s)
        phi = 1.0 / tr - eps
        if phi > 0:
            hi = s
        else:
            lo = s
        Q = _lyap(Tc - s * np.eye(n), adjoint=True)
        if abs(phi) <= tol * eps or hi - lo <= tol * (s - alpha):
            break
        tqp = float(np.real(np.sum(Q.T * P)))              # trace(QP) > 0
        step = s - phi / (2.0 * tqp / tr**2)
        if hi == math.inf:
            step = min(step, alpha + 10.0 * (s - alpha))   # φ < 0 here: the step goes right, capped
        elif not lo < step < hi:
            step = 0.5 * (lo + hi)
        s = step
    return s, P, Q


def abscissa(M: np.ndarray, eps: float) -> float:
    """``α_ε(M)`` of a square (real or complex) matrix: ``trace P = 1/ε`` (no per-state scaling)."""
    import scipy.linalg as sla

    Tc, _U = sla.schur(np.asarray(M, complex), output="complex")
    return abscissa_triangular(Tc, eps)[0]


def abscissa_gradient(M: np.ndarray, eps: float) -> tuple[float, np.ndarray]:
    """``α_ε(M)`` and ``∂α_ε/∂M`` (real ``M``: ``dα = Σ G_ij·dM_ij``) via the adjoint Lyapunov equation."""
    import scipy.linalg as sla

    Tc, U = sla.schur(np.asarray(M, complex), output="complex")
    s, P, Q = abscissa_triangular(Tc, eps)
    PQ = U @ (P @ Q) @ U.conj().T
    return s, (PQ.T / np.real(np.trace(PQ))).real


#: propose each root by the modal trace (:class:`ModalTrace`) before the exact solves (False: exact Newton alone)
MODAL = True


# -- the fast/slow split --------------------------------------------------------------------------


def fast_cut(lam: np.ndarray) -> float | None:
    """``|Re λ|`` threshold splitting off the fast, well-damped modes, or None when there are none.

    The widest gap (ratio ≥ :data:`FAST_GAP`) between consecutive ``|Re λ|`` with the faster side
    above :data:`FAST_MIN`; every mode faster than the cut must have ``ζ ≥`` :data:`FAST_ZETA`.
    """
    r = np.sort(-np.asarray(lam).real)
    if r.size < 2 or r[-1] < FAST_MIN:
        return None
    zeta = -lam.real / np.maximum(np.abs(lam), 1e-300)
    best, cut = FAST_GAP, None
    for i in range(r.size - 1):
        lo, hi = max(r[i], 1e-300), r[i + 1]
        if hi < FAST_MIN or hi / lo < best:
            continue
        c = math.sqrt(lo * hi)
        if np.all(zeta[-lam.real > c] >= FAST_ZETA):
            best, cut = hi / lo, c
    return cut


@dataclass
class _Split:
    """Schur split of one ``A_n``: ``T11`` (slow) with its complex Schur form, the coupling pieces."""

    k: int
    Zs: np.ndarray
    Zf: np.ndarray
    T11: np.ndarray
    T12: np.ndarray
    T22: np.ndarray
    Tc: np.ndarray
    U: np.ndarray


def complex_schur(T: np.ndarray, Z: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(Tc, U)``: the complex Schur form ``T = U·Tc·Uᴴ`` of a real Schur form ``T`` (quasi-triangular, as
    LAPACK returns it), times ``Z`` when given (``A = Z·T·Zᵀ = (Z·U)·Tc·(Z·U)ᴴ``), by the Givens rotations of
    ``scipy.linalg.rsf2csf`` instead of a second Schur decomposition in complex arithmetic (measured on
    149 states, one BLAS thread: 17 ms against 123 ms for the complex Schur form from scratch)."""
    import scipy.linalg as sla

    return sla.rsf2csf(T, np.eye(T.shape[0]) if Z is None else Z)


def split(A: np.ndarray, cut: float | None) -> _Split:
    """Ordered real Schur form: the modes with ``Re λ > −cut`` first (all of them when ``cut`` is None)."""
    import scipy.linalg as sla

    n = A.shape[0]
    if cut is None:
        T11, Zs = A, np.eye(n)
        k = n
        Zf = np.zeros((n, 0))
        T12, T22 = np.zeros((n, 0)), np.zeros((0, 0))
        Tc, U = complex_schur(*sla.schur(A, output="real"))
    else:
        T, Z, k = sla.schur(A, output="real", sort=lambda re, im: re > -cut)
        Zs, Zf = Z[:, :k], Z[:, k:]
        T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
        Tc, U = complex_schur(T11)
    return _Split(k=int(k), Zs=Zs, Zf=Zf, T11=T11, T12=T12, T22=T22, Tc=Tc, U=U)


def lift(sp: _Split, G: np.ndarray) -> np.ndarray:
    """``∂/∂A`` from ``G = ∂/∂T11``: ``Z_s·G·Z_sᵀ − Z_f·Y·Z_sᵀ`` with ``T22ᵀY − YT11ᵀ = T12ᵀG``."""
    out = sp.Zs @ G @ sp.Zs.T
    if sp.Zf.shape[1]:
        from scipy.linalg import lapack

        # dtrsyl: op(A)·Y + isgn·Y·op(B) = scale·C with A = T22 (trans), B = T11 (trans), isgn = −1
        Y, scale, info = lapack.dtrsyl(sp.T22, sp.T11, sp.T12.T @ G, trana="T", tranb="T", isgn=-1)
        if info < 0:
            raise ValueError(f"dtrsyl argument {-info}")
        out = out - sp.Zf @ (Y / scale) @ sp.Zs.T
    return out


# -- rows, evaluation, CasADi callbacks -----------------------------------------------------------


#: one constraint ``α_ε(w·T11) + shift ≤ 0`` (``w = 1`` for the decay floor): the one row type of the per-mode
#: formulations (:class:`lvmg_design.design.rows.Row`); a damping row with a ``droop_mask`` acts on the droop
#: modes' invariant subspace only (:func:`droop_split`)
SsaRow = Row


def droop_split(S: np.ndarray, mask: np.ndarray, cut: float | None) -> _Split | None:
    """Ordered real Schur split of ``S`` with the modes under the damping floor first (``damping_modes: droop``).

    The modes are those :func:`lvmg_design.constraints.damping_selection` selects from their droop shares
    (:func:`lvmg_design.constraints.droop_shares`, the participation measure of the numeric rule and of
    :mod:`.spectral`): the droop-dominated ones, every mode where none is; of those, the ones slower than
    ``cut``. ``T11`` of the split is the restriction of ``S`` to their invariant subspace, so
    ``α_ε(w·T11)`` bounds the damping of exactly the modes the rule puts the floor on, and :func:`lift`
    gives its gradient (a spectral projection, smooth while the selected set stays separated from the rest;
    the selection is redone at every point, as the spectral rows do). None when every selected mode is
    faster than ``cut`` (well damped, :data:`FAST_ZETA`: the row is then inactive); where the ordered
    Schur form does not reproduce the selection, the split of every slow mode (conservative).

    The shares are those of the slow matrix ``S`` (after the exact elimination of the fast states of
    :func:`qss_states`, whose participation they therefore leave out), not of the full reduced matrix
    the verification classifies: an eigen-decomposition of the full matrix at every evaluation would
    cost what the elimination saves; the verification (:func:`lvmg_design.constraints.damping_modes`)
    decides on the full one.
    """
    import scipy.linalg as sla

    from ..constraints import damping_selection, droop_shares

    lam, vl, vr = sla.eig(S, left=True, right=True)
    sel = damping_selection(droop_shares(vl, vr, mask))
    if cut is not None:
        sel &= -lam.real <= cut
    picked = lam[sel]
    if picked.size == 0:
        return None
    # an eigenvalue of the Schur form is "chosen" within half the distance from the picked set to the rest: a
    # tolerance relative to max |λ| (1e-8, before) took neighbours of the picked modes where fast ones remain in
    # S (max |λ| ~3e10 on a 3-DG cable feeder), so the split fell back to every slow mode
    rest = lam[~sel]
    gap = float(np.min(np.abs(picked[:, None] - rest[None, :]))) if rest.size else math.inf
    tol = 0.5 * gap

    def chosen(re, im=0.0):
        return bool(np.min(np.abs(picked - complex(re, im))) <= tol)

    T, Z, k = sla.schur(S, output="real", sort=chosen)
    if k != picked.size:
        return split(S, cut)
    Zs, Zf = Z[:, :k], Z[:, k:]
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    Tc, U = complex_schur(T11)
    return _Split(k=int(k), Zs=Zs, Zf=Zf, T11=T11, T12=T12, T22=T22, Tc=Tc, U=U)


#: value of a damping row whose selected modes are all fast (:func:`droop_split` None): far inside, zero gradient
_PAD = -1.0


def scenario_rows(label: str, sigma_n: float, zeta: float, with_decay: bool) -> list[Row]:
    """Decay and/or damping sector rows of one scenario (:func:`lvmg_design.design.rows.scenario_rows`)."""
    return rows_of(label, sigma_n, zeta, with_decay)


@dataclass
class Block:
    """One scenario's normalised matrix ``A_n(X)`` (CasADi functions), its rows and fast-mode cut."""

    A_fun: object
    vjp_fun: object
    n: int
    rows: list[SsaRow]
    cut: float | None
    fast_states: np.ndarray | None = None
    _key: bytes | None = None
    _vals: np.ndarray | None = None
    _grads: list = field(default_factory=list)
    _warm: dict = field(default_factory=dict)

    def evaluate(self, X: np.ndarray, eps_rel: float) -> tuple[np.ndarray, list[np.ndarray]]:
        """Row values and their gradients with respect to ``A_n`` (cached per ``X`` and ``ε``)."""
        key = X.tobytes() + np.float64(eps_rel).tobytes()
        if key == self._key:
            return self._vals, self._grads
        A = np.asarray(self.A_fun(X), float).reshape((self.n, self.n), order="F")
        q = Qss(A, self.fast_states) if self.fast_states is not None else None
        S = q.A if q is not None else A
        sp = split(S, self.cut)
        eps = eps_rel / sp.k
        vals, grads = [], []
        modal = ModalTrace(sp.Tc) if MODAL else None
        for i, r in enumerate(self.rows):
            sp_r, modal_r = sp, modal
            if r.droop_mask is not None and r.w.imag > 0:
                mask = np.asarray(r.droop_mask, bool)
                sp_d = droop_split(S, mask[~self.fast_states] if self.fast_states is not None else mask, self.cut)
                if sp_d is None:          # every selected mode fast: the row is inactive (zero gradient)
                    vals.append(_PAD)
                    grads.append(np.zeros((self.n, self.n)))
                    continue
                sp_r, modal_r = sp_d, (ModalTrace(sp_d.Tc) if MODAL else None)
            Tc = r.w * sp_r.Tc
            # warm start: the previous root moved to first order by its gradient (error second order in
            # the step; measured: 2 Newton steps instead of 4-8 along IPOPT's iterates)
            warm = self._warm.get((i, eps_rel))
            if warm is not None:
                A_prev, G_prev, s_prev = warm
                warm = s_prev + float(np.sum(G_prev * (A - A_prev)))
            s, P, Q = abscissa_triangular(Tc, eps, warm, tol=1e-9, modal=None if modal_r is None else (modal_r, r.w))
            PQ = sp_r.U @ (P @ Q) @ sp_r.U.conj().T
            G = (r.w * PQ.T).real / float(np.real(np.trace(PQ)))
            vals.append(s + r.shift)
            grads.append(q.lift(lift(sp_r, G)) if q is not None else lift(sp_r, G))
            self._warm[(i, eps_rel)] = (A, grads[-1], s)
        self._key, self._vals, self._grads = key, np.array(vals), grads
        return self._vals, self._grads

    def jacobian(self, X: np.ndarray, eps_rel: float) -> np.ndarray:
        _v, grads = self.evaluate(X, eps_rel)
        return np.vstack([np.asarray(self.vjp_fun(X, g.ravel(order="F")), float).ravel() for g in grads])


def make_callback(name: str, blocks: list[Block], eps_rel: float, nX: int):
    """CasADi Callback ``g(X)`` (every row of every block) with an exact Jacobian callback."""
    m = sum(len(b.rows) for b in blocks)

    def values(x):
        return np.concatenate([b.evaluate(x, eps_rel)[0] for b in blocks])

    def jac(x):
        return np.vstack([b.jacobian(x, eps_rel) for b in blocks])

    return vector_callback(name, nX, m, values, jac)


def normalise(A_r, A0: np.ndarray) -> tuple[object, np.ndarray, float, float | None, object]:
    """The balanced, scaled matrix ``A_n = (T⁻¹·A_r·T)/s`` of one scenario and what its rows need.

    ``T`` is the diagonal balancing of the start matrix ``A0`` (:func:`lvmg_design.certify.balance`);
    the states to eliminate (:func:`qss_states`, decided on the balanced ``A0``), the fast-mode cut
    (:func:`fast_cut`) and ``s`` are all taken on the slow matrix after that elimination: ``s`` is the
    median ``|λ|`` of its nonzero modes slower than the cut (1 where there are none).

    Returns
    -------
    tuple
        ``(A_n, A0_n, s, cut, fast)``: the CasADi expression ``A_n`` of ``A_r``; ``A0`` scaled the same
        way; ``s``; the cut over ``s`` (None: no fast modes split off); the states to eliminate (None: none).
    """
    import casadi as ca

    from ..certify import balance

    A0b, t = balance(A0)
    fast = qss_states(A0b)
    lam = np.linalg.eigvals(Qss(A0b, fast).A if fast is not None else A0b)
    cut = fast_cut(lam)
    slow = lam if cut is None else lam[-lam.real <= cut]
    s = float(np.median(np.abs(slow[np.abs(slow) > 0]))) if np.any(np.abs(slow) > 0) else 1.0
    W = np.outer(1.0 / t, t) / s
    return A_r * ca.DM(W), A0 * W, s, None if cut is None else cut / s, fast


def make_block(X, A_n, rows: list[SsaRow], cut: float | None, k: int, fast_states=None) -> Block:
    """CasADi functions of one block: ``vec A_n(X)`` and its reverse-mode product ``Jᵀ·v``."""
    import casadi as ca

    vecA = ca.vec(A_n)
    v = ca.SX.sym("v", vecA.numel())
    A_fun = ca.Function(f"A{k}", [X], [vecA])
    vjp_fun = ca.Function(f"vjp{k}", [X, v], [ca.jtimes(vecA, X, v, True)])
    return Block(A_fun=A_fun, vjp_fun=vjp_fun, n=A_n.shape[0], rows=rows, cut=cut, fast_states=fast_states)
