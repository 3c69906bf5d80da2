"""Verification of a design, independent of the NLP that produced it.

A design answer is re-analysed from its spec with the numeric path of the
model (operating point, linearisation, reduced ``A_r``; METHOD.md A5), and
three independent pieces of evidence are gathered for every scenario:

1. **Exact eigenvalues** of ``A_r`` (numpy/scipy): every one must satisfy
   ``Re λ ≤ −σ_min`` and ``ζ ≥ ζ_min`` (:func:`lvmg_design.constraints.evaluate`,
   with margins).
2. **Lyapunov-equation certificates** for any size: ``M = A_b + σ_min·I`` (decay)
   and the real form ``[[c·A_b, −s·A_b], [s·A_b, c·A_b]]``, ``c = √(1 − ζ_min²)``,
   ``s = ζ_min`` (the Chilali–Gahinet conic sector: every ``ζ ≥ ζ_min`` ⇔ this
   matrix is Hurwitz) are Hurwitz iff ``MᵀP + PM = −I`` has a solution
   ``P ≻ 0``. ``P`` comes from :func:`scipy.linalg.solve_continuous_lyapunov`;
   the certificate holds when a Cholesky factorisation succeeds both for ``P``
   and for the recomputed ``−(MᵀP + PM)``, so round-off in the solver cannot
   fake it. ``A_b = T⁻¹·A_r·T`` is ``A_r`` balanced by a diagonal similarity
   (same eigenvalues, far better conditioned).
3. **An SDP certificate** (cvxpy + Clarabel) of the same LMIs
   ``P ⪰ I``, ``MᵀP + PM ⪯ −I`` where the matrix is small enough to be cheap
   (:data:`SDP_MAX_STATES`); the solver's ``P`` is checked by Cholesky too.

A one-parameter answer (a common scale, a proportional droop factor) is also
bracketed with :func:`scipy.optimize.brentq` on the worst constraint margin
(:func:`bracket`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

#: largest matrix (rows) for which the cvxpy/Clarabel SDP certificate is run. Measured on balanced
#: matrices by benchmarks/bench_design.py: 0.25 s at 28-29 rows, 6.6 s at 58, 15 s at 59, 450 s at 118
#: (the Lyapunov-equation certificate takes milliseconds at every size), so the SDP stops at 30 rows.
SDP_MAX_STATES = 30


# -- matrices ----------------------------------------------------------------------------------


def balance(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A_b, t)`` with ``A_b = T⁻¹·A·T``, ``T = diag(t)`` (no permutation); same eigenvalues."""
    import scipy.linalg as sla

    A_b, (t, _perm) = sla.matrix_balance(np.asarray(A, float), permute=False, separate=True)
    return A_b, np.asarray(t, float)


def decay_matrix(A: np.ndarray, sigma: float) -> np.ndarray:
    """``A + σ·I``: Hurwitz ⇔ every eigenvalue of ``A`` has ``Re λ < −σ``."""
    return np.asarray(A, float) + sigma * np.eye(A.shape[0])


def sector_matrix(A: np.ndarray, zeta: float) -> np.ndarray:
    """Real form of ``(√(1−ζ²) + j·ζ)·A``: Hurwitz ⇔ every eigenvalue of ``A`` has damping > ζ.

    Rotating the plane by ``asin ζ`` maps the sector ``ζ(λ) > ζ_min`` onto the
    open left half plane (Chilali–Gahinet); the real ``2n × 2n`` form
    ``[[cA, −sA], [sA, cA]]`` has the eigenvalues of the rotated matrix and of
    its conjugate.
    """
    c, s = math.sqrt(1.0 - zeta**2), zeta
    A = np.asarray(A, float)
    return np.block([[c * A, -s * A], [s * A, c * A]])


# -- Lyapunov-equation certificate ------------------------------------------------------------


@dataclass(frozen=True)
class LyapunovCertificate:
    """``MᵀP + PM = −I``: ``passed`` when ``P`` and ``−(MᵀP + PM)`` both pass Cholesky."""

    passed: bool
    min_eig_P: float          # smallest eigenvalue of P (P normalised to trace 1)
    size: int


def _is_pd(S: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(0.5 * (S + S.T))
    except np.linalg.LinAlgError:
        return False
    return True


def lyapunov_certificate(M: np.ndarray) -> LyapunovCertificate:
    """Certify that ``M`` is Hurwitz via the Lyapunov equation and two Cholesky tests."""
    import scipy.linalg as sla

    M = np.asarray(M, float)
    scale = float(np.linalg.norm(M, 2)) or 1.0
    Mn = M / scale                                   # Hurwitz-ness is scale invariant
    n = Mn.shape[0]
    try:
        P = sla.solve_continuous_lyapunov(Mn.T, -np.eye(n))
    except (np.linalg.LinAlgError, ValueError):
        return LyapunovCertificate(False, float("nan"), n)
    if not np.all(np.isfinite(P)):
        return LyapunovCertificate(False, float("nan"), n)
    P = 0.5 * (P + P.T)
    R = -(Mn.T @ P + P @ Mn)
    passed = _is_pd(P) and _is_pd(R)
    tr = float(np.trace(P))
    lam_min = float(np.linalg.eigvalsh(P)[0] / tr) if tr > 0 else float("nan")
    return LyapunovCertificate(passed, lam_min, n)


# -- SDP certificate ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SdpCertificate:
    """LMI ``P ⪰ I``, ``MᵀP + PM ⪯ −I`` solved by Clarabel; ``passed`` only if P checks out."""

    passed: bool | None       # None: not run (too large)
    status: str
    seconds: float
    size: int


def sdp_certificate(M: np.ndarray, max_states: int = SDP_MAX_STATES) -> SdpCertificate:
    """Solve the Lyapunov LMI of ``M`` (balanced first) with cvxpy/Clarabel and check its ``P``."""
    import time

    M = np.asarray(M, float)
    n = M.shape[0]
    if max_states < 0:
        return SdpCertificate(None, "skipped (the SDP certificate was not requested)", 0.0, n)
    if n > max_states:
        return SdpCertificate(None, f"skipped ({n} states, above the {max_states} the SDP is run for: "
                                    "its cost grows as n^6; the Lyapunov certificate decides)", 0.0, n)
    if n == 0:                # no mode under this constraint (every one exempt): nothing to certify
        return SdpCertificate(True, "optimal (no states: nothing to certify)", 0.0, n)
    if n == 1:
        # one state: the LMI P >= 1, 2·m·P <= -1 has the closed-form answer P = max(1, -1/(2m)), feasible
        # exactly when m < 0 (cvxpy cannot canonicalise a 1x1 PSD constraint: zero-sized index arrays)
        m = float(M[0, 0])
        return SdpCertificate(bool(np.isfinite(m) and m < 0), "optimal (one state: closed form)", 0.0, n)
    import cvxpy as cp

    Mb, _t = balance(M)
    Mb = Mb / (float(np.linalg.norm(Mb, 2)) or 1.0)
    P = cp.Variable((n, n), symmetric=True)
    eye = np.eye(n)
    prob = cp.Problem(cp.Minimize(cp.trace(P)), [P >> eye, Mb.T @ P + P @ Mb << -eye])
    t0 = time.perf_counter()
    try:
        import warnings

        with warnings.catch_warnings():   # "solution may be inaccurate" is judged below from P itself
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        return SdpCertificate(False, f"solver error: {exc}", time.perf_counter() - t0, n)
    seconds = time.perf_counter() - t0
    from . import _signals

    _signals.checkpoint()         # an interrupt the conic solver turned into a status ends the run here
    if P.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        return SdpCertificate(False, str(prob.status), seconds, n)
    Pv = np.asarray(P.value)
    passed = _is_pd(Pv) and _is_pd(-(Mb.T @ Pv + Pv @ Mb))
    return SdpCertificate(passed, str(prob.status), seconds, n)


# -- one matrix against the floors -------------------------------------------------------------


@dataclass(frozen=True)
class MatrixCertificate:
    """Certificates of one reduced state matrix against ``σ_min`` and ``ζ_min``."""

    decay: LyapunovCertificate
    damping: LyapunovCertificate | None        # None when ζ_min = 0 (implied by decay)
    sdp_decay: SdpCertificate
    sdp_damping: SdpCertificate | None

    @property
    def passed(self) -> bool:
        return self.decay.passed and (self.damping is None or self.damping.passed)

    @property
    def sdp_passed(self) -> bool | None:
        runs = [c.passed for c in (self.sdp_decay, self.sdp_damping) if c is not None]
        if any(r is None for r in runs):
            return None
        return all(runs)


def damped_subspace(A: np.ndarray, damped) -> np.ndarray:
    """The block of ``A`` on the invariant subspace of the eigenvalues ``damped`` (ordered real Schur form).

    ``A = Z·T·Zᵀ`` with the selected eigenvalues first; ``T[:k, :k]`` has exactly those eigenvalues,
    so a certificate of the damping sector on it certifies the modes the damping floor applies to
    (:func:`lvmg_design.constraints.damping_modes`) and no others.
    """
    import scipy.linalg as sla

    targets = np.array([complex(v.real, abs(v.imag)) for v in damped])
    # eigenvalues of the same matrix from two factorisations differ by ~eps·‖A‖ (stiff network models), so
    # an absolute tolerance of that size can also take an exempt mode close to a target (measured on a
    # 10-DG bus in network-dynamic: ‖A‖ ~ 1e13 made it 30 1/s and took the exempt network mode at
    # −28 ± j374 with a subject one at −57 ± j370). Instead each target marks the nearest eigenvalue of
    # this matrix, and the Schur form takes an eigenvalue when its nearest one is marked.
    ev = np.linalg.eigvals(np.asarray(A, float))
    ev = ev[ev.imag >= 0]                            # one member of each pair, as the targets
    marked = np.zeros(ev.size, bool)
    for t in targets:                                # nearest unmarked: coalescing modes mark one each
        d = np.where(marked, np.inf, np.abs(ev - t))
        if np.isfinite(d).any():
            marked[int(np.argmin(d))] = True

    def pick(x, y=0.0):
        lam = complex(x, abs(y))
        if not marked.any():
            return False
        d = np.abs(ev - lam)
        return bool(np.min(d[marked]) <= (np.min(d[~marked]) if (~marked).any() else np.inf))

    T, _Z, k = sla.schur(np.asarray(A, float), output="real", sort=pick)
    return T[:k, :k]


def decoupled_decay_certificate(A: np.ndarray, sigma: float, depth: int = 4) -> LyapunovCertificate | None:
    """The decay certificate of a stiff matrix on its exactly decoupled blocks (or None).

    In network-dynamic the shunt-capacitor modes sit near ``−1e10 1/s`` and the droop modes near
    ``−10``: the Lyapunov solution ``P`` of the whole ``A + σI`` then spans ~18 decades and fails its
    Cholesky test by round-off alone (measured on a 10-DG bus: ``λ_min(P)/trace P`` of 1e-18 to −7e-21 at
    designs whose exact eigenvalues meet the floor with relative margin 1e-5 to 1e-4). With the Chang
    decoupling of :func:`lvmg_design.decouple.split_blocks` (the fast states of
    :func:`lvmg_design.decouple.qss_states`, or the fast modes' left invariant subspace after an
    orthogonal rotation; converged to 1e-14), ``A`` is similar to the block triangle
    ``[[A_s, A12], [0, F]]``, whose spectrum is that of ``A_s`` and of ``F``: one certificate per block
    is the certificate of ``A`` (up to the decoupling's residual). Each block is balanced again and split
    again where it can be (``depth`` levels at most), the certificate taken on the leaves: a matrix can
    have several well-separated fast groups, e.g. shunt capacitors near 1e12 and the common mode of the
    couplings at a shunt-held node near 1e10 1/s; where a GFL unit's PLL and voltage filter read that
    node's voltage, a slow block that keeps the 1e10 modes has ``λ_min(P)/trace P`` of 1e-17 (measured,
    docs/gfl.md), its next split 1e-5. None where no split is found (the whole-matrix result stands).
    """
    leaves = _leaves(A, depth)
    if leaves is None:
        return None
    parts = [lyapunov_certificate(decay_matrix(B, sigma)) for B in leaves]
    return LyapunovCertificate(all(c.passed for c in parts), min(c.min_eig_P for c in parts), A.shape[0])


def _leaves(A: np.ndarray, depth: int) -> list[np.ndarray] | None:
    """The balanced diagonal blocks of the recursive exact block triangle of ``A`` (None: no split)."""
    from .decouple import split_blocks

    try:
        blocks = split_blocks(A) if depth > 0 and A.shape[0] > 1 else None
    except (np.linalg.LinAlgError, ValueError):
        blocks = None
    if blocks is None:
        return None
    out = []
    for B in blocks:
        B_b, _t = balance(B)
        out.extend(_leaves(B_b, depth - 1) or [B_b])
    return out


def certify_matrix(A_r: np.ndarray, sigma: float, zeta: float, sdp: bool = True,
                   damped=None) -> MatrixCertificate:
    """Lyapunov (and, where cheap, SDP) certificates that ``A_r`` meets ``σ_min``, ``ζ_min``.

    ``damped``: the eigenvalues (``Im ≥ 0`` members) the damping floor applies to, when the rule of
    ``constraints.damping_modes`` exempts some; the sector certificate is then taken on their
    invariant subspace (:func:`damped_subspace`). None: every mode.
    """
    A_b, _t = balance(A_r)
    Md = decay_matrix(A_b, sigma)
    decay = lyapunov_certificate(Md)
    if not decay.passed:
        decay = decoupled_decay_certificate(A_b, sigma) or decay
    limit = SDP_MAX_STATES if sdp else -1
    sdp_decay = sdp_certificate(Md, limit)
    damping = sdp_damping = None
    if zeta > 0:
        A_s = A_b if damped is None else damped_subspace(A_b, damped)
        Ms = sector_matrix(A_s, zeta)
        damping = lyapunov_certificate(Ms)
        sdp_damping = sdp_certificate(Ms, limit)
    return MatrixCertificate(decay, damping, sdp_decay, sdp_damping)


# -- verification of a designed spec ----------------------------------------------------------


@dataclass(frozen=True)
class ScenarioVerification:
    scenario: str
    check: object                    # constraints.ScenarioCheck (exact eigenvalues, margins)
    certificate: MatrixCertificate


@dataclass(frozen=True)
class Verification:
    """Independent evidence that a designed spec meets its constraints in every scenario."""

    analysis: object                 # analysis.AnalysisResult of the designed spec
    scenarios: tuple[ScenarioVerification, ...]
    bracket: BracketResult | None = None

    @property
    def eigenvalues(self) -> bool:
        return all(s.check.passed for s in self.scenarios)

    @property
    def certificate(self) -> bool:
        return all(s.certificate.passed for s in self.scenarios)

    @property
    def sdp(self) -> bool | None:
        runs = [s.certificate.sdp_passed for s in self.scenarios]
        if any(r is None for r in runs):
            return None
        return all(runs)

    @property
    def sdp_note(self) -> str | None:
        """Why the SDP certificate was skipped or did not confirm (per scenario), or ``None``."""
        notes = []
        for s in self.scenarios:
            c = s.certificate
            for what, run in (("decay", c.sdp_decay), ("damping", c.sdp_damping)):
                if run is not None and run.passed is not True:
                    notes.append(f"{s.scenario} ({what}): {run.status}")
        return "; ".join(dict.fromkeys(notes)) or None

    @property
    def passed(self) -> bool:
        ok = self.eigenvalues and self.certificate
        if self.bracket is not None:
            ok = ok and self.bracket.agrees
        return ok

    def to_dict(self) -> dict:
        out: dict = {"eigenvalues": self.eigenvalues, "certificate": self.certificate, "sdp": self.sdp,
                     "sdp_note": self.sdp_note}
        if self.bracket is not None:
            out["bracketing"] = self.bracket.to_dict()
        out["scenarios"] = [
            {"name": s.scenario, "pass": s.check.passed, "margins": dict(s.check.margins),
             "binding": s.check.binding, "critical": dict(s.check.critical),
             "lyapunov_decay": s.certificate.decay.passed,
             "lyapunov_damping": None if s.certificate.damping is None else s.certificate.damping.passed,
             "sdp": s.certificate.sdp_passed}
            for s in self.scenarios
        ]
        return out


def verify(spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
           bracket: BracketResult | None = None) -> Verification:
    """Re-analyse ``spec`` numerically and certify every scenario against ``spec.constraints``."""
    from .analysis import analyze
    from .constraints import damping_modes, evaluate, floor_on_every_mode

    # with participation factors: the design report shows them for the designed system
    result = analyze(spec, model=model, equilibrium=equilibrium, participation=True)
    c = spec.constraints
    out = []
    for s in result.scenarios:
        check = evaluate(s, c, spec.system.E_s, spec.system.w_s, spec=spec)
        damped = None
        if c.min_damping_ratio > 0:
            subject, exempt = damping_modes(s.modal, s.state_matrix, c.damping_modes)
            if exempt or not floor_on_every_mode(s.state_matrix.reduced_states, "droop"):
                # network models: the sector certificate on the invariant subspace of the oscillatory subject
                # modes. Modes with ζ ≥ 0.99 are inside every sector ζ_min < 0.99 by their exact eigenvalues, and
                # the stiff ones (|λ| ~ 1e10 in network-dynamic) make a whole-matrix certificate fail at small
                # margins (measured: ζ − ζ_min = 9e-8 fails it on the paper microgrid, the subspace one passes)
                damped = [m.eigenvalue for m in subject if m.damping_ratio < max(0.99, c.min_damping_ratio)]
        A_cert = s.state_matrix.A_r
        blocks = [b.A for b in getattr(s.state_matrix, "differential", ())]
        if blocks:          # a class network (models/network_fleet.py): the differential blocks are certified too
            import scipy.linalg as sla

            A_cert = sla.block_diag(A_cert, *blocks)
        cert = certify_matrix(A_cert, c.min_decay_rate, c.min_damping_ratio, sdp=sdp, damped=damped)
        out.append(ScenarioVerification(s.name, check, cert))
    return Verification(result, tuple(out), bracket)


#: margin key of :func:`lvmg_design.constraints.evaluate` -> the spec field it comes from (the operating
#: limits of :mod:`lvmg_design.oplimits` included)
CONSTRAINT_FIELD = {
    "decay (1/s)": "constraints.min_decay_rate",
    "damping (-)": "constraints.min_damping_ratio",
    "frequency (rad/s)": "constraints.max_frequency_deviation",
    "voltage (V)": "constraints.max_voltage_deviation",
}


@dataclass(frozen=True)
class Worst:
    """The worst constraint of a spec over every scenario (:func:`worst_constraint`).

    Attributes
    ----------
    margin
        Smallest relative constraint margin (negative: violated; ``-inf``: no operating point).
    field
        The spec field of that constraint (``constraints.min_damping_ratio``), or
        ``operating point (<why>)`` where none exists.
    scenario
        The scenario where it is smallest (``?`` where unknown).
    reached
        The value the design reaches on that constraint (the smallest damping ratio, the decay rate,
        the limit's value), NaN where it has none.
    undecided
        The eigenvalues could not decide the verdict there (:class:`lvmg_design.errors.IllConditioned`: an
        eigenvalue known only to ``±err`` straddles a floor). The margin is ``-inf`` as for a missing
        operating point (a search treats the point as outside), but no violation was shown: the optimality
        evidence reports such a step as undecided.

    Unpacks and indexes as ``(margin, field, scenario, reached)``, the tuple the modal evaluator's measure
    used to return.
    """

    margin: float
    field: str
    scenario: str
    reached: float
    undecided: bool = False

    def __iter__(self):
        return iter((self.margin, self.field, self.scenario, self.reached))

    def __getitem__(self, i):
        return tuple(self)[i]

    @property
    def feasible(self) -> bool:
        return self.margin >= 0


def worst_constraint(spec, model: str | None = None, equilibrium: str | None = None) -> Worst:
    """The one definition of the worst margin (issue 20): smallest relative constraint margin of ``spec``.

    Margins are compared relative to their natural sizes (:func:`lvmg_design.constraints.relative_margins`,
    as ``check`` does); the sign, and so every zero crossing a bracketing search locates, is that of the
    smallest margin in its own unit. A point without an operating point (or whose equilibrium solver fails)
    has margin ``-inf`` (:data:`lvmg_design.design.search.NO_POINT`), the one failure value.
    """
    from .analysis import analyze
    from .constraints import evaluate, relative_margins
    from .errors import IllConditioned, InfeasibleOperatingPoint, SolverFailure
    from .oplimits import FIELDS

    try:
        result = analyze(spec, model=model, equilibrium=equilibrium, participation=False)
    except IllConditioned as exc:               # no verdict: outside for a search, but nothing shown violated
        return Worst(-math.inf, f"operating point ({exc})", getattr(exc, "scenario", None) or "?", math.nan,
                     undecided=True)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        return Worst(-math.inf, f"operating point ({exc})", getattr(exc, "scenario", None) or "?", math.nan)
    c = spec.constraints
    worst, at = math.inf, None
    for s in result.scenarios:
        chk = evaluate(s, c, spec.system.E_s, spec.system.w_s, spec=spec)
        for k, rel in relative_margins(chk.margins, c).items():
            if rel < worst:
                worst, at = rel, (k, s, chk)
    if at is None:
        return Worst(worst, "", "", math.nan)
    k, s, chk = at
    if k == "damping (-)":
        # min ζ over the modes under the floor: evaluate's critical mode where damping binds (its relative
        # margin is below decay's), the same minimum over the same damping_modes, not computed again
        reached = float(chk.critical["damping_ratio"])
    elif k in chk.limits:
        reached = chk.limits[k].value
    else:
        reached = {"decay (1/s)": -max(m.re for m in s.modal.modes)}.get(k, math.nan)
    return Worst(worst, {**CONSTRAINT_FIELD, **FIELDS}[k], s.name, reached)


def worst_margin(spec, model: str | None = None, equilibrium: str | None = None) -> float:
    """Smallest relative constraint margin over every scenario (negative: violated; ``-inf``: no operating
    point): the margin of :func:`worst_constraint`."""
    return worst_constraint(spec, model, equilibrium).margin


# -- bracketing of one-parameter answers ------------------------------------------------------


@dataclass(frozen=True)
class BracketResult:
    """brentq root of the worst margin along one parameter, compared with the NLP answer."""

    answer: float                    # the NLP's value
    root: float | None               # brentq's value (None: the answer sits on a bound)
    at_bound: bool
    relative_difference: float
    tolerance: float
    seconds: float
    evaluations: int
    note: str = ""
    agrees: bool = field(default=False)

    def to_dict(self) -> dict:
        return {"answer": self.answer, "root": self.root, "at_bound": self.at_bound,
                "relative_difference": self.relative_difference, "tolerance": self.tolerance,
                "agrees": self.agrees, "seconds": self.seconds, "evaluations": self.evaluations,
                "note": self.note}


def bracket(margin: Callable[[float], float], answer: float, lower: float, upper: float,
            feasible_above: bool, tolerance: float = 1e-3) -> BracketResult:
    """Locate the constraint boundary along one parameter with brentq and compare with ``answer``.

    Parameters
    ----------
    margin
        Worst constraint margin as a function of the parameter (≥ 0 feasible).
    answer
        The NLP's optimal value of the parameter.
    lower, upper
        Bounds of the parameter.
    feasible_above
        True for a minimisation (feasible for values above the boundary, min-Z),
        False for a maximisation (max-droop).
    tolerance
        Relative difference accepted between ``answer`` and the root.
    """
    import time

    from .design import search

    t0 = time.perf_counter()
    count = 0

    def g(x: float) -> float:
        nonlocal count
        count += 1
        return search.finite(margin(x))

    def done(root, at_bound, note=""):
        rel = 0.0 if root is None else abs(answer - root) / abs(root)
        agrees = (rel <= tolerance) if root is not None else at_bound
        return BracketResult(answer, root, at_bound, rel, tolerance, time.perf_counter() - t0,
                             count, note, agrees)

    # the feasible side just beyond the answer, then step towards the infeasible side
    inside = answer * (1 + 1e-4) if feasible_above else answer * (1 - 1e-4)
    inside = min(max(inside, lower), upper)
    if g(inside) < 0:
        return done(None, False, "the answer (nudged 1e-4 into the feasible side) violates a constraint")
    bound = lower if feasible_above else upper
    if abs(answer - bound) <= 1e-6 * abs(bound):
        return done(None, True, "the answer is on its bound")
    outside = None
    for f in (0.999, 0.99, 0.95, 0.8, 0.5, 0.25, 0.1):
        x = answer * f if feasible_above else answer / f
        x = max(x, lower) if feasible_above else min(x, upper)
        if g(x) < 0:
            outside = x
            break
        inside = x
        if x == bound:
            break
    if outside is None:
        return done(None, False, "no violation between the answer and its bound: the answer is not a boundary")
    lo, hi = sorted((inside, outside))
    root = search.root(g, lo, hi, xtol=1e-12, rtol=1e-10)
    return done(root, False) if root is not None else done(None, False, "no sign change: no boundary located")
