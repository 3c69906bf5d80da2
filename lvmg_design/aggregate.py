"""Fleets at scale: exact class aggregation and the structured (rank-2) state matrix.

The simplified state matrix (24)-(30) has a structure that the dense form hides::

    A = blkdiag(D_1, ..., D_N) + U · α⁻¹ · β

Each ``D_i`` (3 × 3, states ``ΔE_i, Δφ_i, Δω_i``) is the unit's own dynamics at a
frozen load bus, ``U`` (3N × 2) says how ``ΔV_L, Δφ_L`` enter every unit (through
``k_i3, k_i4, k_i7, k_i8``), and ``β`` (2 × 3N, eq. (28)) how every unit moves the
load bus. The load bus therefore couples the units only through a rank-2 term.

**Exact class aggregation.** ``k`` identical units (a spec DG with ``count: k``) have
identical ``D_c, U_c, β_c``. Any state vector whose ``k`` copies sum to zero is not
seen by ``β`` (``β·x = β_c·Σ_j x_j = 0``), so on that ``3(k − 1)``-dimensional
subspace ``A`` acts as ``D_c``: the *differential modes* are the three eigenvalues of
``D_c``, each of multiplicity ``k − 1``. On the symmetric subspace (every copy equal)
the class moves as one 3-state unit that loads the bus ``k`` times:

    A_agg = blkdiag(D_c) + U · α⁻¹ · β · K,      K = diag(count_c)

with ``α`` of (27) built from count-weighted sums. ``A_agg`` (3C states for C
classes) and the differential blocks together give all 3N eigenvalues exactly; the
structural zero (a common angle shift) is a mode of ``A_agg``.

**Structured eigenvectors.** For an eigenvalue ``λ`` of ``A`` that is not one of
``D``: ``x = (λ − D)⁻¹·U·w`` and ``yᵀ = zᵀ·α⁻¹·β·K·(λ − D)⁻¹``, where ``w`` and ``z``
span the right and left null spaces of the 2 × 2 matrix
``M(λ) = I − α⁻¹·Σ_c count_c·β_c·(λ − D_c)⁻¹·U_c``. That costs O(N) per mode, so
participation factors of a large fleet cost O(N²) instead of a dense
eigen-decomposition with vectors (and, see :mod:`lvmg_design.secular`, the
eigenvalues themselves are the roots of ``det M(λ)·Π det(λ − D_c)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from .linear import StateMatrix, reduce
from .modal import ModalResult, Mode
from .models.simplified import (
    CommonBus,
    OperatingPoint,
    Unknowns,
    analytic_equilibrium,
    exact_residual,
    exact_result,
    k_coefficients,
    solve_operating_point,
    state_names,
    structural_vector,
)
from .newton import damped_newton
from .ops import NP
from .rank2 import RankTwo, resolvent_entries, resolvent_products  # noqa: F401  (re-exported)
from .results import FleetScenarioResult
from .spec import Spec

#: fleets with more units than this take the structured path even when every count is 1
LARGE_FLEET = 100
#: above this many states, participation factors come from the structured eigenvectors
#: (O(N) per mode) and only the largest few per mode are reported
DENSE_PARTICIPATION_LIMIT = 300
#: participation factors kept per mode on the structured path
TOP_PARTICIPATION = 5
#: from this many states on, eigenvalues come from the secular equation (:mod:`lvmg_design.secular`),
#: verified, with LAPACK as the fallback; below it dense LAPACK is as fast
SECULAR_MIN_STATES = 600


# -- the class-level common bus --------------------------------------------------------------


def class_bus(spec: Spec, load_scale: float = 1.0, scenario: str = "nominal") -> tuple[CommonBus, np.ndarray]:
    """The common bus with one entry per spec DG (class) and the class sizes.

    Returns ``(bus, counts)``; ``bus.names`` are the spec DG names.
    """
    single = spec.model_copy(update={"dgs": [d.model_copy(update={"count": 1}) for d in spec.dgs]})
    bus = CommonBus.from_spec(single, load_scale, scenario)
    counts = np.array([d.count for d in spec.dgs], dtype=float)
    return bus, counts


def weighted(counts: np.ndarray, xp: Any = NP) -> SimpleNamespace:
    """The back-end ``xp`` whose ``sum`` counts every class ``count`` times.

    Every sum over units in (15)-(30) (``Σ 1/m_i``, ``Σ P_i``, ``Σ k_i3`` ...) runs over
    identical units of a class, so with this back-end the published equations, written
    per unit, evaluate the fleet per class. Works on batches: per-class arrays of shape
    ``(..., C)`` sum over the last axis (kept as a length-1 axis for broadcasting).
    """
    w = counts

    if xp is NP:
        def wsum(v):
            s = np.sum(np.asarray(v) * w, axis=-1)
            return s[..., None] if np.ndim(s) else s
    else:
        def wsum(v):
            return xp.sum(w * v)
    return SimpleNamespace(**{**_namespace(xp), "sum": wsum})


def _namespace(xp: Any) -> dict:
    if isinstance(xp, SimpleNamespace):
        return dict(vars(xp))
    names = ("name", "cos", "sin", "arccos", "sqrt", "sum", "diag", "outer", "block", "zeros",
             "eye", "mtimes", "vec")
    return {k: getattr(xp, k) for k in names}


# -- the structured state matrix ---------------------------------------------------------------


def rank_two(P, Q, E, V_L, bus: CommonBus, counts: np.ndarray) -> RankTwo:
    """Structured form of (24)-(30) from the equilibrium of every class.

    Per unit (24) with (10)-(11): ``dΔE/dt = −w_f·ΔE − n·w_f·ΔQ``, ``dΔφ/dt = Δω``,
    ``dΔω/dt = −w_f·Δω − m·w_f·ΔP``. The terms in ``ΔE, Δφ`` of the unit itself form
    ``D``; those in ``ΔV_L, Δφ_L`` form ``U``; (25)-(28) give ``[ΔV_L, Δφ_L]ᵀ =
    α⁻¹·β·K·x`` with the count-weighted ``α`` of (27). Arrays may carry leading batch
    axes ``(..., C)``.
    """
    xp = weighted(counts)
    k1, k2, k3, k4, k5, k6, k7, k8 = k_coefficients(P, Q, E, V_L, bus.Z, bus.theta, bus.p)
    P_L, Q_L = xp.sum(P), xp.sum(Q)
    a11 = 2 * P_L / V_L - xp.sum(k3)                                     # (27)
    a12 = -xp.sum(k4)
    a21 = 2 * Q_L / V_L - xp.sum(k7)
    a22 = -xp.sum(k8)
    alpha = np.stack([np.stack(np.broadcast_arrays(a11, a12), -1),
                      np.stack(np.broadcast_arrays(a21, a22), -1)], -2)
    alpha = alpha[..., 0, :, :] if alpha.ndim > 2 and alpha.shape[-3] == 1 else alpha
    G = np.linalg.inv(alpha)
    w_f, nw, mw = bus.w_f, bus.n * bus.w_f, bus.m * bus.w_f
    zero = np.zeros_like(np.asarray(k1, dtype=float))
    one = zero + 1.0
    wf = zero + w_f
    D = np.stack([
        np.stack([-wf - nw * k5, -nw * k6, zero], -1),
        np.stack([zero, zero, one], -1),
        np.stack([-mw * k1, -mw * k2, -wf], -1),
    ], -2)
    U = np.stack([
        np.stack([-nw * k7, -nw * k8], -1),
        np.stack([zero, zero], -1),
        np.stack([-mw * k3, -mw * k4], -1),
    ], -2)
    B = np.stack([np.stack([k1, k2, zero], -1), np.stack([k5, k6, zero], -1)], -2)
    return RankTwo(D=D, U=U, G=G, B=B, counts=np.asarray(counts, dtype=float))


def reduce_batch(A: np.ndarray, v: np.ndarray, k: int) -> np.ndarray:
    """:func:`lvmg_design.linear.reduce` on a stack of matrices ``(..., n, n)`` (the same code)."""
    return reduce(A, v, k)


# -- structured eigenvectors and participation ------------------------------------------------


def structured_eigenvectors(lam: np.ndarray, rt: RankTwo) -> tuple[np.ndarray, np.ndarray]:
    """Right and left eigenvectors of ``A_agg`` for eigenvalues ``lam`` (not eigenvalues of any D_c).

    Returns ``(x, y)`` of shape ``(M, C, 3)``, component ``[mode, class, state]`` with states
    ``(ΔE, Δφ, Δω)``; ``A·x = λ·x`` and ``yᵀ·A = λ·yᵀ`` up to normalisation.
    """
    r = resolvent_entries(lam, rt)
    uE, uW = rt.U[:, 0, :], rt.U[:, 2, :]                  # U has rows E and ω only
    bE, bP = rt.B[:, :, 0], rt.B[:, :, 1]                  # β has columns E and φ only
    RU = [r[i][0][..., None] * uE + r[i][2][..., None] * uW for i in range(3)]   # (M, C, 2) each
    S = (rt.counts[:, None] * bE).T @ RU[0] + (rt.counts[:, None] * bP).T @ RU[1]   # Σ k·β·R·U
    Mmat = np.eye(2) - rt.G @ S
    # null vectors of a (numerically) singular 2 × 2: the larger of the two cofactor columns
    w1 = np.stack([-Mmat[:, 0, 1], Mmat[:, 0, 0]], -1)
    w2 = np.stack([Mmat[:, 1, 1], -Mmat[:, 1, 0]], -1)
    w = np.where((np.abs(w1).sum(-1) >= np.abs(w2).sum(-1))[:, None], w1, w2)
    z1 = np.stack([-Mmat[:, 1, 0], Mmat[:, 0, 0]], -1)
    z2 = np.stack([Mmat[:, 1, 1], -Mmat[:, 0, 1]], -1)
    zz = np.where((np.abs(z1).sum(-1) >= np.abs(z2).sum(-1))[:, None], z1, z2)
    x = np.stack([RU[i][..., 0] * w[:, None, 0] + RU[i][..., 1] * w[:, None, 1] for i in range(3)], -1)
    zG = zz @ rt.G                                          # (M, 2)
    fE, fP = (zG @ bE.T) * rt.counts, (zG @ bP.T) * rt.counts   # (M, C): zᵀ·G·β_c·count_c per column
    y = np.stack([fE * r[0][k] + fP * r[1][k] for k in range(3)], -1)
    return x, y


def structured_participation(lam: np.ndarray, rt: RankTwo, chunk: int = 256) -> np.ndarray:
    """Participation factors ``|y_k·x_k| / Σ|y·x|`` per mode ``(M, 3C)``, states in (29) order."""
    out = np.empty((len(lam), 3 * rt.C))
    for s in range(0, len(lam), chunk):
        x, y = structured_eigenvectors(lam[s:s + chunk], rt)
        wgt = np.abs(x * y)                                              # (m, C, 3)
        wgt = np.swapaxes(wgt, 1, 2).reshape(len(wgt), -1)               # (29) order
        total = wgt.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[s:s + chunk] = np.where(total > 0, wgt / total, 0.0)
    return np.nan_to_num(out, nan=0.0)


# -- class-level equilibrium ---------------------------------------------------------------------


def class_analytic(bus: CommonBus, counts: np.ndarray) -> dict[str, Any]:
    """Analytic equilibrium (15)-(20) of a fleet of classes (count-weighted sums)."""
    return analytic_equilibrium(bus, weighted(counts))


_CLASS_RESIDUAL: dict[int, Any] = {}


def _class_residual_functions(C: int):
    """CasADi residual and Jacobian of (A4) for C classes with count-weighted balance."""
    if C not in _CLASS_RESIDUAL:
        import casadi as ca

        from .ops import CA

        u = ca.SX.sym("u", Unknowns(C).size)
        par = {k: ca.SX.sym(k, C) for k in ("Z", "theta", "m", "n", "counts")}
        sc = {k: ca.SX.sym(k) for k in ("p", "V_n", "E_s", "w_s", "G_L", "B_L", "S_ref")}
        bus = CommonBus(
            names=tuple(str(i) for i in range(C)), Z=par["Z"], theta=par["theta"], m=par["m"],
            n=par["n"], w_f=ca.DM.ones(C), p=sc["p"], V_n=sc["V_n"], E_s=sc["E_s"],
            w_s=sc["w_s"], w_n=1.0, G_L=sc["G_L"], B_L=sc["B_L"],
        )
        r = ca.vertcat(*exact_residual(u, bus, weighted(par["counts"], CA), sc["S_ref"]))
        args = [u, *par.values(), *sc.values()]
        names = ["u", *par, *sc]
        _CLASS_RESIDUAL[C] = (ca.Function("F", args, [r], names, ["residual"]),
                              ca.Function("J", args, [ca.jacobian(r, u)], names, ["jacobian"]))
    return _CLASS_RESIDUAL[C]


def class_exact(bus: CommonBus, counts: np.ndarray, tol: float = 1e-12, max_iter: int = 60) -> dict[str, Any]:
    """Exact equilibrium (A4) of a fleet of classes by damped Newton.

    Identical units carry identical solutions (the equations are symmetric in them and
    Newton from a symmetric start stays symmetric), so the unknowns are per class and the
    load-bus balance counts every class ``count`` times.
    """
    C = bus.N
    F, J = _class_residual_functions(C)
    eq0 = class_analytic(bus, counts)
    arg = np.asarray(eq0["acos_arg"], dtype=float)
    phi0 = bus.theta - np.arccos(np.clip(arg, -1.0, 1.0))
    E0 = np.where(np.abs(arg) <= 1.0, eq0["E_droop"], bus.E_s)
    u = Unknowns(C).pack(E0, phi0, bus.V_n, np.mean(eq0["w_e"]))
    S_ref = bus.p * bus.V_n**2 / float(np.min(bus.Z))
    args = [bus.Z, bus.theta, bus.m, bus.n, counts, bus.p, bus.V_n, bus.E_s, bus.w_s,
            bus.G_L, bus.B_L, S_ref]
    u, norm = damped_newton(lambda v: F(v, *args), lambda v: J(v, *args), u, tol, max_iter)
    return exact_result(bus, u, norm)


def class_operating_point(spec: Spec, scenario, equilibrium: str) -> tuple[OperatingPoint, CommonBus, np.ndarray]:
    """Equilibrium of one scenario per class (the same rules as ``SimplifiedModel.operating_point``)."""
    bus, counts = class_bus(spec, scenario.load_scale, scenario.name)
    op = solve_operating_point(bus, equilibrium, lambda: class_analytic(bus, counts),
                               lambda: class_exact(bus, counts))
    return op, bus, counts


# -- fleet analysis ------------------------------------------------------------------------------


@dataclass(frozen=True)
class FleetStateMatrix(StateMatrix):
    """Class-level state matrix ``A_agg`` (3C states) with its structured form.

    ``A``/``A_r`` are those of the coupled class model; the differential modes of every
    class with ``count > 1`` are the eigenvalues of ``structured.D[c]``.
    """

    structured: RankTwo | None = None
    counts: np.ndarray = field(default_factory=lambda: np.ones(0))

    def expanded(self) -> StateMatrix:
        """The full 3N-state matrix of the expanded fleet (small fleets: tests, certificates)."""
        rt = self.structured
        reps = self.counts.astype(int)
        idx = np.repeat(np.arange(rt.C), reps)
        full = RankTwo(D=rt.D[idx], U=rt.U[idx], G=rt.G, B=rt.B[idx], counts=np.ones(idx.size))
        classes = [s.split(".")[0] for s in self.states[:rt.C]]
        names = tuple(c if k == 1 else f"{c}#{j + 1}" for c, k in zip(classes, reps, strict=True)
                      for j in range(k))
        return StateMatrix.with_structural_zero(full.dense(), state_names(names), structural_vector(idx.size),
                                                ref=idx.size)


def _modes(lam: np.ndarray, part: np.ndarray | None, states: tuple[str, ...], top: int | None) -> list[Mode]:
    """Modes with their ``top`` largest participation factors (all of them when ``top`` is None)."""
    if part is None:
        return [Mode(complex(lv)) for lv in lam]
    k = part.shape[1] if not top or top >= part.shape[1] else top
    order = np.argpartition(-part, k - 1, axis=1)[:, :k] if k < part.shape[1] else np.tile(np.arange(k), (len(lam), 1))
    vals = np.take_along_axis(part, order, axis=1)
    srt = np.argsort(-vals, axis=1, kind="stable")
    order, vals = np.take_along_axis(order, srt, axis=1), np.take_along_axis(vals, srt, axis=1)
    return [Mode(complex(lv), {states[j]: float(v) for j, v in zip(o, vr, strict=True)})
            for lv, o, vr in zip(lam, order.tolist(), vals.tolist(), strict=True)]


def _differential_modes(rt: RankTwo, names: tuple[str, ...], participation: bool) -> list[Mode]:
    """Eigenvalues of ``D_c`` with multiplicity ``count_c − 1`` (classes with count > 1)."""
    out = []
    for c, name in enumerate(names):
        k = int(rt.counts[c])
        if k < 2:
            continue
        lam, vr = np.linalg.eig(rt.D[c])
        vl = np.linalg.inv(vr)                                          # rows: left eigenvectors
        for i in range(3):
            p: dict[str, float] = {}
            if participation:
                w = np.abs(vl[i] * vr[:, i])
                p = {f"{name}.{s}": float(x / w.sum()) for s, x in zip(("E", "phi", "w"), w, strict=True)}
            out.append(Mode(complex(lam[i]), p, multiplicity=k - 1))
    return out


def modal_fleet(sm: FleetStateMatrix, participation: bool = True) -> tuple[ModalResult, tuple[str, ...]]:
    """Modes of the coupled class model plus the differential modes (with multiplicity).

    Small models: the foundation's dense analysis (:func:`lvmg_design.modal.analyse`).
    Above :data:`DENSE_PARTICIPATION_LIMIT` states: LAPACK eigenvalues of ``A_r`` and, when
    asked, participation factors from the structured eigenvectors, the
    :data:`TOP_PARTICIPATION` largest per mode.
    """
    from .modal import analyse

    rt, notes = sm.structured, []
    names = tuple(s.split(".")[0] for s in sm.states[:rt.C])
    if sm.A_r.shape[0] <= DENSE_PARTICIPATION_LIMIT:
        base = analyse(sm, participation)
        coupled = [m for m in base.eigenvalues if not m.structural]
    else:
        lam = None
        if sm.A_r.shape[0] >= SECULAR_MIN_STATES:
            from .secular import eigenvalues

            lam = eigenvalues(rt, sm.A_r)
            notes.append("eigenvalues from the rank-2 secular equation (Aberth), checked by power sums"
                         if lam is not None else "secular solver did not verify; eigenvalues from LAPACK")
        if lam is None:
            lam = np.linalg.eigvals(sm.A_r)
        lam = lam[np.lexsort((-lam.imag, -lam.real))]
        part = structured_participation(lam, rt) if participation else None
        coupled = _modes(lam, part, sm.states, TOP_PARTICIPATION)
        if participation:
            notes.append(f"participation factors from the structured eigenvectors, the {TOP_PARTICIPATION} "
                         f"largest per mode ({sm.A_r.shape[0]} states > {DENSE_PARTICIPATION_LIMIT})")
    diff = _differential_modes(rt, names, participation)      # both members of a conjugate pair
    if any(c > 1 for c in rt.counts):
        notes.append("exact class aggregation: identical units of a class share their differential modes "
                     "(multiplicity count − 1); the coupled model has 3 states per class")
    return ModalResult.from_modes([*coupled, *diff], sm.states, tuple(notes)), tuple(notes)


def fleet_state_matrix(op: OperatingPoint, bus: CommonBus, counts: np.ndarray) -> FleetStateMatrix:
    rt = rank_two(op.P, op.Q, op.E, op.V_L, bus, counts)
    A = rt.dense()
    base = StateMatrix.with_structural_zero(A, state_names(bus.names), structural_vector(bus.N), ref=bus.N)
    return FleetStateMatrix(A=base.A, A_r=base.A_r, states=base.states, reduced_states=base.reduced_states,
                            null_vector=base.null_vector, ref=base.ref, structured=rt, counts=counts)


def analyze_fleet_scenario(spec: Spec, scenario, equilibrium: str | None = None,
                           participation: bool = True) -> FleetScenarioResult:
    """One scenario of the simplified model, per class (exact aggregation, structured path)."""
    from .safety import check_operating_point, check_spectrum

    op, bus, counts = class_operating_point(spec, scenario, equilibrium or spec.analysis.equilibrium)
    check_operating_point(op, spec.system.nominal_voltage, counts)
    sm = fleet_state_matrix(op, bus, counts)
    modal, notes = modal_fleet(sm, participation)
    check_spectrum([m.eigenvalue for m in modal.eigenvalues], None, op.scenario)
    return FleetScenarioResult(op=op, state_matrix=sm, modal=modal, counts=counts, notes=notes)


def uses_fleet_path(spec: Spec, model: str | None = None) -> bool:
    """The structured path serves the simplified model of fleets with classes or many units.

    :func:`lvmg_design.models.build_model` then returns :class:`lvmg_design.models.fleet.FleetModel`.
    """
    if (model or spec.analysis.model) != "simplified":
        return False
    if spec.secondary is not None or any(not ld.is_impedance for ld in spec.loads) or spec.gfls:
        return False             # voltage-dependent loads, secondary control, GFL injections: the per-unit model
    units = sum(d.count for d in spec.dgs)
    return any(d.count > 1 for d in spec.dgs) or units > LARGE_FLEET
