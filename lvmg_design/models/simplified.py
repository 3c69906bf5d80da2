"""The published simplified small-signal method, eqs. (1)-(30) of METHOD.md part A.

Every DG ``i`` feeds one common load bus through its coupling impedance
``Z_i∠θ_i`` (static, reactance at ``w_n``); all loads merge into one
constant-impedance load (1)-(2). Equations are written once and take an
array back-end ``xp`` (:data:`lvmg_design.ops.NP` for numbers,
:data:`lvmg_design.ops.CA` for CasADi expressions), so the design NLP uses
the very definitions that analysis uses.

Units are SI; phasors are peak phase-to-neutral; ``p`` is 3/2 (three-phase)
or 1/2 (single-phase).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..core import OperatingPoint  # noqa: F401  (re-exported: its old home)
from ..errors import InfeasibleOperatingPoint
from ..linear import StateMatrix, SymbolicLinearisation
from ..newton import damped_newton
from ..ops import CA, NP
from ..spec import Spec


@dataclass(frozen=True)
class CommonBus:
    """Parameters of the common-bus network of one scenario (eqs. (1)-(2)).

    Per-unit arrays (numpy 1-D, or CasADi column vectors in the design NLP)
    have one entry per unit: a spec DG with ``count = k`` appears k times.
    ``G_L`` and ``B_L`` are the merged load conductance and susceptance
    (``Y_L = G_L - jB_L``, so ``B_L > 0`` for an inductive load): of the constant-impedance
    parts only where loads have a ``model`` (docs/loads.md); the other parts are ``ni``, drawn
    at the bus as powers that depend on ``V_L`` (:mod:`lvmg_design.loadmodel`).
    """

    names: tuple[str, ...]
    Z: Any
    theta: Any
    m: Any
    n: Any
    w_f: Any
    p: float
    V_n: float
    E_s: float
    w_s: float
    w_n: float
    G_L: Any
    B_L: Any
    scenario: str = "nominal"
    ni: tuple = ()          # non-impedance load parts (lvmg_design.loadmodel.LoadPart), at scale 1
    ni_scale: Any = 1.0     # their load_scale (G_L, B_L are already scaled)
    dw_s: Any = None        # per-unit offsets of the set-points (secondary control, lvmg_design.secondary)
    dE_s: Any = None

    @property
    def has_offsets(self) -> bool:
        return self.dw_s is not None or self.dE_s is not None

    def setpoints(self):
        """``(w_s, E_s)`` per unit: the system's plus the secondary offsets (scalars without them)."""
        w_s = self.w_s if self.dw_s is None else self.w_s + self.dw_s
        E_s = self.E_s if self.dE_s is None else self.E_s + self.dE_s
        return w_s, E_s

    @property
    def N(self) -> int:
        return len(self.names)

    @classmethod
    def from_spec(cls, spec: Spec, load_scale: float = 1.0, scenario: str = "nominal") -> CommonBus:
        names, Z, theta, m, n, w_f = [], [], [], [], [], []
        w_n = spec.system.nominal_frequency
        for d in spec.dgs:
            z = d.coupling.impedance(w_n)
            for k in range(d.count):
                names.append(d.name if d.count == 1 else f"{d.name}#{k + 1}")
                Z.append(abs(z))
                theta.append(float(np.angle(z)))
                m.append(d.m)
                n.append(d.n)
                w_f.append(spec.w_f(d))
        from ..loadmodel import gfl_parts, impedance_share, parts

        ni = tuple(parts(spec)) + gfl_parts(spec)
        if ni:
            Y = load_scale * sum((impedance_share(ld) * ld.admittance(spec.system) for ld in spec.loads), 0j)
        else:
            Y = spec.load_admittance(load_scale)
        s = spec.system
        return cls(
            names=tuple(names), Z=np.array(Z), theta=np.array(theta), m=np.array(m),
            n=np.array(n), w_f=np.array(w_f), p=s.p, V_n=s.nominal_voltage, E_s=s.E_s,
            w_s=s.w_s, w_n=w_n, G_L=Y.real, B_L=-Y.imag, scenario=scenario,
            ni=ni, ni_scale=float(load_scale),
        )

    def load_power(self, V_L, xp=NP):
        """``(P_L, Q_L)`` drawn at the bus at voltage ``V_L``: (21)-(22) plus the non-impedance parts."""
        P, Q = self.p * V_L**2 * self.G_L, self.p * V_L**2 * self.B_L
        if self.ni:
            from ..loadmodel import bus_power

            P_ni, Q_ni = bus_power(self.ni, V_L, self.V_n, self.ni_scale, xp)
            P, Q = P + P_ni, Q + Q_ni
        return P, Q

    def with_(self, **changes: Any) -> CommonBus:
        return replace(self, **changes)


# -- eqs. (8)-(14) ---------------------------------------------------------------------------


def powers(E, phi, V_L, phi_L, Z, theta, p, xp=NP):
    """Active and reactive power delivered to the load bus, eqs. (8)-(9).

    ``δ_i = θ_i + φ_L − φ_i``;
    ``P_i = p·[E_i·V_L/Z_i·cos δ_i − V_L²/Z_i·cos θ_i]``,
    ``Q_i = p·[E_i·V_L/Z_i·sin δ_i − V_L²/Z_i·sin θ_i]``.
    """
    delta = theta + phi_L - phi
    P = p * (E * V_L / Z * xp.cos(delta) - V_L**2 / Z * xp.cos(theta))
    Q = p * (E * V_L / Z * xp.sin(delta) - V_L**2 / Z * xp.sin(theta))
    return P, Q


def k_coefficients(P, Q, E, V_L, Z, theta, p, xp=NP):
    """Linearisation coefficients ``k_i1..k_i8`` of (10)-(11), written as in (14).

    They are the partial derivatives (12) of (8)-(9) expressed with the
    equilibrium powers instead of angles. ``k_i7`` carries ``sin θ_i`` (the
    derivative of (9)); the published text misprints ``cos θ_i``.

    Returns
    -------
    tuple
        ``(k1, k2, k3, k4, k5, k6, k7, k8)``, each per unit.
    """
    c, s = xp.cos(theta), xp.sin(theta)
    k1 = P / E + p * V_L**2 / (Z * E) * c
    k2 = Q + p * V_L**2 / Z * s
    k3 = P / V_L - p * V_L / Z * c
    k4 = -k2
    k5 = Q / E + p * V_L**2 / (Z * E) * s
    k6 = -(P + p * V_L**2 / Z * c)
    k7 = Q / V_L - p * V_L / Z * s
    k8 = -k6
    return k1, k2, k3, k4, k5, k6, k7, k8


# -- eqs. (15)-(20): the analytic equilibrium ------------------------------------------------


def analytic_equilibrium(bus: CommonBus, xp=NP) -> dict[str, Any]:
    """Equilibrium from droop sharing instead of a load flow, eqs. (15)-(20).

    - (15) ``m_i·P_ie`` equal for all DGs and ``Σ P_ie = P_L``;
    - (16) ``E_ie ≈ V_Le ≈ V_n``;
    - (17)/(20) ``δ_ie = acos(P_ie·Z_i/(p·V_Le²) + cos θ_i)``;
    - (19) ``Q_ie·(Z_i/(p·V_Le·sin δ_ie) + n_i) + V_Le·sin θ_i/sin δ_ie = c``,
      with the common constant ``c`` fixed by ``Σ Q_ie = Q_L``;
    - (21)-(22) ``P_L = p·V²·G_L``, ``Q_L = p·V²·B_L`` (constant impedance).

    The result holds ``acos_arg`` (the argument of (17)); it must lie in
    [−1, 1] for the point to exist. The numeric caller checks it
    (:func:`check_feasible`); the design NLP constrains it.
    """
    V = bus.V_n
    P_L, Q_L = bus.load_power(V, xp)   # at V_L = V_n (16) every load draws its nominal power
    inv_m = 1.0 / bus.m
    P = P_L * inv_m / xp.sum(inv_m)                     # (15)
    arg = P * bus.Z / (bus.p * V**2) + xp.cos(bus.theta)  # (17)
    with np.errstate(invalid="ignore"):  # numeric: outside [-1, 1] gives NaN, reported by check_feasible
        delta = xp.arccos(arg)
    sin_d = xp.sin(delta)
    a = 1.0 / (bus.Z / (bus.p * V * sin_d) + bus.n)      # (19): Q_i = a_i·c + b_i
    b = -a * V * xp.sin(bus.theta) / sin_d
    c = (Q_L - xp.sum(b)) / xp.sum(a)
    Q = a * c + b
    w_e = bus.w_s - bus.m * P                           # (3), equal for every DG
    return {
        "P": P, "Q": Q, "E": V + 0.0 * P, "V_L": V, "delta": delta, "acos_arg": arg,
        "c": c, "w_e": w_e, "P_L": P_L, "Q_L": Q_L, "E_droop": bus.E_s - bus.n * Q,
    }


def check_feasible(bus: CommonBus, eq: dict[str, Any]) -> None:
    """Raise :class:`InfeasibleOperatingPoint` where (17) has no solution."""
    arg = np.asarray(eq["acos_arg"], dtype=float)
    bad = np.flatnonzero((arg > 1.0) | (arg < -1.0))
    if bad.size:
        i = int(bad[0])
        P, Z, th = float(np.asarray(eq["P"])[i]), float(bus.Z[i]), float(bus.theta[i])
        V = bus.V_n
        # limit of (17): cos δ = 1 gives the largest P through Z at E = V = V_n
        P_max = bus.p * V**2 / Z * (1.0 - np.cos(th))
        raise InfeasibleOperatingPoint(
            f"scenario {bus.scenario!r}: {bus.names[i]} cannot deliver its droop share "
            f"P = {P:.4g} W through its coupling ({Z:.4g} ohm at {np.degrees(th):.1f} deg) "
            f"with E = V = {V:g} V: eq. (17) needs P·Z/(p·V²) + cos θ <= 1 "
            f"(P <= {P_max:.4g} W); use the exact equilibrium (--equilibrium exact)",
            dg=bus.names[i], scenario=bus.scenario,
        )


# -- A4: the exact equilibrium of the simplified network -------------------------------------


@dataclass(frozen=True)
class Unknowns:
    """Layout of the unknowns of the exact equilibrium (A4): ``u = [E_1..E_N, φ_1..φ_N, V_L, w_e]``.

    The one place that knows the order (``exact_residual``, ``exact_result``, ``initial_guess``,
    the symbolic linearisation and the class equilibrium use it); works on numpy arrays and
    CasADi columns.

    Parameters
    ----------
    N
        Units (or classes).
    """

    N: int

    @property
    def size(self) -> int:
        return 2 * self.N + 2

    def unpack(self, u) -> tuple[Any, Any, Any, Any]:
        """``(E, φ, V_L, w_e)``: two vectors of length N and two scalars."""
        N = self.N
        return u[0:N], u[N:2 * N], u[2 * N], u[2 * N + 1]

    def pack(self, E, phi, V_L, w_e) -> np.ndarray:
        """The numeric vector ``u`` (scalars ``V_L``, ``w_e``)."""
        return np.concatenate([np.asarray(E, float), np.asarray(phi, float), [float(V_L), float(w_e)]])


def exact_residual(u, bus: CommonBus, xp=NP, S_ref=1.0):
    """Residual of the exact equilibrium of the common-bus network (A4).

    Unknowns ``u = [E_1..E_N, φ_1..φ_N, V_L, w_e]`` with ``φ_L = 0``. Equations:
    ``w_s − m_i·P_i − w_e = 0`` (equal frequency, (3)), ``E_s − n_i·Q_i − E_i = 0``
    (voltage droop, (4)), and power balance at the load bus with the
    constant-impedance load: ``Σ P_i = p·V_L²·G_L``, ``Σ Q_i = p·V_L²·B_L``.
    Each block is divided by its natural scale (``w_s``, ``E_s``, ``S_ref`` in VA)
    so that Newton's tolerance is relative.
    """
    E, phi, V_L, w_e = Unknowns(bus.N).unpack(u)
    P, Q = powers(E, phi, V_L, 0.0, bus.Z, bus.theta, bus.p, xp)
    if bus.has_offsets:
        w_s, E_s = bus.setpoints()
        r_w = (w_s - bus.m * P - w_e) / bus.w_s
        r_E = (E_s - bus.n * Q - E) / bus.E_s
    else:
        r_w = (bus.w_s - bus.m * P - w_e) / bus.w_s
        r_E = (bus.E_s - bus.n * Q - E) / bus.E_s
    P_L, Q_L = bus.load_power(V_L, xp)
    r_P = (xp.sum(P) - P_L) / S_ref
    r_Q = (xp.sum(Q) - Q_L) / S_ref
    return r_w, r_E, r_P, r_Q


@dataclass
class _ResidualFunctions:
    F: Any
    J: Any


_RESIDUAL_CACHE: dict[tuple, _ResidualFunctions] = {}


def _residual_functions(N: int, ni: tuple = (), offsets: bool = False) -> _ResidualFunctions:
    """CasADi residual and Jacobian of (A4) for N units, built once per N (and load parts) and kept.

    With non-impedance load parts ``ni`` their scale is one more input, ``ni_scale``; with
    set-point offsets (secondary control) ``dw_s``, ``dE_s`` per unit are two more.
    """
    key = (N, ni, offsets) if (ni or offsets) else (N,)
    if key not in _RESIDUAL_CACHE:
        import casadi as ca

        u = ca.SX.sym("u", Unknowns(N).size)
        par = {k: ca.SX.sym(k, N) for k in ("Z", "theta", "m", "n") + (("dw_s", "dE_s") if offsets else ())}
        sc = {k: ca.SX.sym(k) for k in ("p", "V_n", "E_s", "w_s", "G_L", "B_L", "S_ref")
              + (("ni_scale",) if ni else ())}
        bus = CommonBus(
            names=tuple(str(i) for i in range(N)), Z=par["Z"], theta=par["theta"], m=par["m"],
            n=par["n"], w_f=ca.DM.ones(N), p=sc["p"], V_n=sc["V_n"], E_s=sc["E_s"],
            w_s=sc["w_s"], w_n=1.0, G_L=sc["G_L"], B_L=sc["B_L"], ni=ni,
            ni_scale=sc.get("ni_scale", 1.0), dw_s=par.get("dw_s"), dE_s=par.get("dE_s"),
        )
        r = ca.vertcat(*exact_residual(u, bus, CA, sc["S_ref"]))
        args = [u, *par.values(), *sc.values()]
        names = ["u", *par, *sc]                   # named inputs and outputs (do-mpc practice)
        F = ca.Function("F", args, [r], names, ["residual"])
        J = ca.Function("J", args, [ca.jacobian(r, u)], names, ["jacobian"])
        _RESIDUAL_CACHE[key] = _ResidualFunctions(F, J)
    return _RESIDUAL_CACHE[key]


def exact_equilibrium(bus: CommonBus, guess: np.ndarray | None = None,
                      tol: float = 1e-12, max_iter: int = 60) -> dict[str, Any]:
    """Solve (A4) by damped Newton (CasADi residual and exact Jacobian).

    Started from the analytic equilibrium where it exists, else from
    ``E = E_s``, ``V_L = V_n``, angles from (17) clipped to its domain.

    Raises
    ------
    InfeasibleOperatingPoint
        No convergence; the message gives the final residual. With constant-power or
        constant-current load shares (docs/loads.md), the message names the load bus and the
        voltage at the nose of its P-V curve (:func:`lvmg_design.loadmodel.collapse`).
    """
    try:
        return _exact_equilibrium(bus, guess, tol, max_iter)
    except InfeasibleOperatingPoint:
        if not bus.ni:
            raise
    from ..loadmodel import collapse

    def at(f: float, start):
        b = bus.with_(G_L=f * bus.G_L, B_L=f * bus.B_L, ni_scale=f * bus.ni_scale)
        eq = _exact_equilibrium(b, start, tol, max_iter)
        return eq["V_L"], "load bus", Unknowns(bus.N).pack(eq["E"], eq["phi"], eq["V_L"], np.ravel(eq["w_e"])[0])

    raise collapse(at, bus.scenario, bus.V_n)


def _exact_equilibrium(bus: CommonBus, guess, tol: float, max_iter: int) -> dict[str, Any]:
    N = bus.N
    if guess is None:
        guess = initial_guess(bus)
    fun = _residual_functions(N, bus.ni, bus.has_offsets)
    S_ref = bus.p * bus.V_n**2 / float(np.min(bus.Z))
    offsets = [np.zeros(N) if v is None else v for v in (bus.dw_s, bus.dE_s)] if bus.has_offsets else []
    args = [bus.Z, bus.theta, bus.m, bus.n, *offsets, bus.p, bus.V_n, bus.E_s, bus.w_s,
            bus.G_L, bus.B_L, S_ref] + ([bus.ni_scale] if bus.ni else [])
    u, norm = damped_newton(lambda v: fun.F(v, *args), lambda v: fun.J(v, *args), guess, tol, max_iter)
    return exact_result(bus, u, norm)


def exact_result(bus: CommonBus, u: np.ndarray, norm: float) -> dict[str, Any]:
    """The equilibrium dictionary of a Newton solution ``u`` of (A4), or the reason it is none.

    Raises
    ------
    InfeasibleOperatingPoint
        Not converged (relative residual ≥ 1e-9) or a non-physical root (a voltage ≤ 0).
    """
    E, phi, V_L, w_e = Unknowns(bus.N).unpack(u)
    # with constant-power shares a second, low-voltage root exists: the high-voltage one only
    # (the half-voltage floor of the network power flow)
    low = bool(bus.ni) and V_L < 0.5 * bus.V_n
    if not (norm < 1e-9) or np.any(E <= 0) or V_L <= 0 or low:
        raise InfeasibleOperatingPoint(
            f"scenario {bus.scenario!r}: the exact equilibrium of the common-bus network did "
            f"not converge (largest relative residual {norm:.2e}); the load may exceed what the "
            f"DGs can deliver through their couplings",
            scenario=bus.scenario,
        )
    V_L, w_e = float(V_L), float(w_e)
    P, Q = powers(E, phi, V_L, 0.0, bus.Z, bus.theta, bus.p)
    P_L, Q_L = bus.load_power(V_L)
    return {
        "P": P, "Q": Q, "E": E, "V_L": V_L, "phi": phi, "delta": bus.theta - phi,
        "w_e": w_e + 0.0 * P, "P_L": P_L, "Q_L": Q_L,
        "residual": norm, "E_droop": E,
    }


def initial_guess(bus: CommonBus) -> np.ndarray:
    """Start of Newton for (A4): the analytic point where it exists, else E = E_s.

    Angles come from (17) with its argument clipped to [−1, 1] (so a resistive
    coupling starts at δ = 0), the frequency from the droop sharing (15).
    """
    with np.errstate(invalid="ignore"):
        eq = analytic_equilibrium(bus)
    arg = np.asarray(eq["acos_arg"], dtype=float)
    phi = bus.theta - np.arccos(np.clip(arg, -1.0, 1.0))
    feasible = bool(np.all(np.abs(arg) <= 1.0))
    E = np.asarray(eq["E_droop"], dtype=float) if feasible else np.full(bus.N, bus.E_s)
    w_e = float(np.mean(eq["w_e"]))
    if bus.has_offsets:                   # secondary set-point offsets: shift the start with them
        E = E + (0.0 if bus.dE_s is None else np.asarray(bus.dE_s, float))
        w_e += 0.0 if bus.dw_s is None else float(np.mean(bus.dw_s))
    return Unknowns(bus.N).pack(E, phi, bus.V_n, w_e)


# -- eqs. (24)-(30): the state matrix --------------------------------------------------------


def state_matrix(P, Q, E, V_L, bus: CommonBus, xp=NP):
    """State matrix ``A`` (3N × 3N) of (29)-(30), ``x = [ΔE, Δφ, Δω]``.

    Per DG (24): ``dΔE_i/dt = −w_fi·ΔE_i − n_i·w_fi·ΔQ_i``,
    ``dΔφ_i/dt = Δω_i``, ``dΔω_i/dt = −w_fi·Δω_i − m_i·w_fi·ΔP_i``, with
    ``ΔP_i, ΔQ_i`` from (10)-(11). The load-bus variables are eliminated with
    the power balance (25): ``[ΔV_L, Δφ_L]ᵀ = α⁻¹·β·x`` (26), α from (27),
    β from (28); ``P_Le = Σ P_ie`` and ``Q_Le = Σ Q_ie``.

    The load's voltage sensitivity in (27) is ``∂P_L/∂V_L = 2·P_Le/V_Le`` for a constant impedance
    (23); with non-impedance parts (docs/loads.md) it is ``2·(P_Le − P_ni)/V_Le + dP_ni/dV``, the
    impedance share plus the slope of the rest (:func:`lvmg_design.loadmodel.bus_slope`).
    """
    N = bus.N
    k1, k2, k3, k4, k5, k6, k7, k8 = k_coefficients(P, Q, E, V_L, bus.Z, bus.theta, bus.p, xp)
    P_L, Q_L = xp.sum(P), xp.sum(Q)
    dP_L, dQ_L = 2 * P_L / V_L, 2 * Q_L / V_L
    if bus.ni:
        from ..loadmodel import bus_power, bus_slope

        P_ni, Q_ni = bus_power(bus.ni, V_L, bus.V_n, bus.ni_scale, xp)
        s_P, s_Q = bus_slope(bus.ni, V_L, bus.V_n, bus.ni_scale, xp)
        dP_L, dQ_L = 2 * (P_L - P_ni) / V_L + s_P, 2 * (Q_L - Q_ni) / V_L + s_Q
    # (27)
    a11 = dP_L - xp.sum(k3)
    a12 = -xp.sum(k4)
    a21 = dQ_L - xp.sum(k7)
    a22 = -xp.sum(k8)
    det = a11 * a22 - a12 * a21
    g11, g12, g21, g22 = a22 / det, -a12 / det, -a21 / det, a11 / det  # α⁻¹
    # rows of α⁻¹β (28): ΔV_L and Δφ_L as functions of ΔE and Δφ
    rV_E, rV_phi = g11 * k1 + g12 * k5, g11 * k2 + g12 * k6
    rL_E, rL_phi = g21 * k1 + g22 * k5, g21 * k2 + g22 * k6
    nw, mw = bus.n * bus.w_f, bus.m * bus.w_f
    A_EE = xp.diag(-bus.w_f - nw * k5) + xp.outer(-nw * k7, rV_E) + xp.outer(-nw * k8, rL_E)
    A_Ep = xp.diag(-nw * k6) + xp.outer(-nw * k7, rV_phi) + xp.outer(-nw * k8, rL_phi)
    A_wE = xp.diag(-mw * k1) + xp.outer(-mw * k3, rV_E) + xp.outer(-mw * k4, rL_E)
    A_wp = xp.diag(-mw * k2) + xp.outer(-mw * k3, rV_phi) + xp.outer(-mw * k4, rL_phi)
    Z0 = xp.zeros(N, N)
    return xp.block([
        [A_EE, A_Ep, Z0],
        [Z0, Z0, xp.eye(N)],
        [A_wE, A_wp, xp.diag(-bus.w_f)],
    ])


def state_names(names: tuple[str, ...]) -> list[str]:
    """State names in the order of (29)."""
    return [f"{d}.E" for d in names] + [f"{d}.phi" for d in names] + [f"{d}.w" for d in names]


def structural_vector(N: int) -> np.ndarray:
    """Null vector of ``A``: every angle shifted by the same constant (A5)."""
    v = np.zeros(3 * N)
    v[N:2 * N] = 1.0
    return v


# -- the model -------------------------------------------------------------------------------


class SimplifiedModel:
    """Common-bus model of the published method, one entry per unit (:class:`lvmg_design.core.Model`).

    ``operating_point(scenario)`` -> :class:`OperatingPoint`,
    ``linearise(op)`` -> :class:`lvmg_design.linear.StateMatrix`, ``modal(sm)`` ->
    :class:`lvmg_design.modal.ModalResult`, ``symbolic`` and ``nonlinear``. Fleets with classes
    take :class:`lvmg_design.models.fleet.FleetModel` (``build_model`` chooses).
    """

    name = "simplified"

    def __init__(self, spec: Spec, equilibrium: str | None = None):
        from .gfl import refuse_support_in_simplified

        refuse_support_in_simplified(spec)
        self.spec = spec
        self.equilibrium = equilibrium or spec.analysis.equilibrium
        self.offsets: tuple | None = None     # (dw_s, dE_s) per unit: secondary control (lvmg_design.secondary)

    def bus(self, scenario) -> CommonBus:
        bus = CommonBus.from_spec(self.spec, scenario.load_scale, scenario.name)
        if self.offsets is not None:
            bus = bus.with_(dw_s=np.asarray(self.offsets[0], float), dE_s=np.asarray(self.offsets[1], float))
        return bus

    def operating_point(self, scenario) -> OperatingPoint:
        from .gfl import require_grid_forming

        require_grid_forming(self.spec, scenario.name)
        bus = self.bus(scenario)
        return solve_operating_point(bus, self.equilibrium, lambda: analytic_equilibrium(bus),
                                     lambda: exact_equilibrium(bus))

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        bus = self.bus(scenario_named(self.spec, op.scenario))
        A = state_matrix(op.P, op.Q, op.E, op.V_L, bus)
        return StateMatrix.with_structural_zero(
            A, state_names(bus.names), structural_vector(bus.N), ref=bus.N
        )

    def modal(self, sm: StateMatrix, participation: bool = True):
        """Dense modal analysis of ``sm`` (:func:`lvmg_design.modal.analyse`)."""
        from ..modal import analyse

        return analyse(sm, participation)

    def nonlinear(self, scenario):
        """The nonlinear ODE of eqs. (3)-(9) for simulation (:func:`nonlinear_model`)."""
        return nonlinear_model(self.spec, scenario, self.offsets)

    def symbolic(self, scenario, params: dict) -> SymbolicLinearisation:
        """The reduced state matrix of ``scenario`` as a CasADi expression of ``params``.

        Built from the same xp-generic equations as the numeric path:
        analytic equilibrium (15)-(20) in closed form (no unknowns; the
        argument of (17) must stay in [−1, 1], given as the inequality
        ``1 − acos_arg² ≥ 0``), or the exact equilibrium (A4) as equality
        constraints ``residual(u) = 0`` in the unknowns
        ``u = [E_1..E_N, φ_1..φ_N, V_L, w_e]``; then the state matrix
        (24)-(30) and its reduction (A5).

        ``equilibrium: auto`` picks analytic where (17) is feasible at the
        spec's own parameters in this scenario, else exact.

        Parameters
        ----------
        scenario
            A scenario of the spec.
        params
            ``"Z"``, ``"theta"``, ``"m"``, ``"n"``: CasADi column vectors (or
            numbers), one entry per unit in :class:`CommonBus` order; a key
            left out keeps the spec's value.
        """
        import casadi as ca

        from ..linear import reduce

        base = self.bus(scenario)
        N = base.N

        def column(value):
            if isinstance(value, ca.SX | ca.MX | ca.DM):
                return value if value.shape != (1, 1) else value * ca.DM.ones(N)
            return ca.DM(np.broadcast_to(np.asarray(value, dtype=float), (N,)).copy())

        vals = {k: column(params.get(k, getattr(base, k))) for k in ("Z", "theta", "m", "n")}
        for k in ("dw_s", "dE_s"):        # secondary control: symbolic set-point offsets per unit
            if k in params:
                vals[k] = column(params[k])
        bus = base.with_(w_f=ca.DM(np.asarray(base.w_f, float)), **vals)
        method = self.equilibrium
        if (method == "auto" and any(t.scaled for t in base.ni)) or bus.has_offsets:
            method = "exact"
        if method == "auto":
            eq = analytic_equilibrium(base)
            feasible = bool(np.all(np.abs(np.asarray(eq["acos_arg"], float)) <= 1.0))
            method = "analytic" if feasible else "exact"
        pt = symbolic_equilibrium(base, bus, method, CA, lambda: _exact_start(base))
        P, Q, E, V_L = pt.P, pt.Q, pt.E, pt.V_L
        A = state_matrix(P, Q, E, V_L, bus, CA)
        A_r = reduce(A, structural_vector(N), N, CA)
        return SymbolicLinearisation(
            unknowns=pt.unknowns, residual=pt.residual, guess=pt.guess, A_r=A_r, inequalities=pt.inequalities,
            outputs=pt.outputs, method=pt.method, inequality_names=pt.inequality_names,
        )


def _exact_start(base: CommonBus) -> np.ndarray:
    """Start of the NLP's equilibrium unknowns: the exact equilibrium at the spec's values, else the Newton start."""
    try:
        sol = exact_equilibrium(base)
        return Unknowns(base.N).pack(sol["E"], sol["phi"], sol["V_L"], np.ravel(sol["w_e"])[0])
    except InfeasibleOperatingPoint:
        return initial_guess(base)


@dataclass(frozen=True)
class SymbolicPoint:
    """The equilibrium of a common bus as CasADi expressions of the design parameters (for the design NLP).

    ``unknowns``/``residual``/``guess`` as in :class:`lvmg_design.linear.SymbolicLinearisation`; ``P``,
    ``Q``, ``E``, ``V_L`` the expressions the state matrix is built from; ``inequalities`` with their names,
    ``outputs`` (``w_e``, ``E`` droop voltage, ``P``, ``Q``, ``V_L``, ``P_L``) and the method used.
    """

    unknowns: Any
    residual: Any
    guess: np.ndarray
    P: Any
    Q: Any
    E: Any
    V_L: Any
    inequalities: Any
    inequality_names: tuple[str, ...]
    outputs: dict
    method: str


def symbolic_equilibrium(base: CommonBus, bus: CommonBus, method: str, xp, exact_start) -> SymbolicPoint:
    """The one symbolic equilibrium of the simplified model, per unit or per class (``xp`` weighted by counts).

    ``analytic``: (15)-(20) in closed form (no unknowns; the argument of (17) must stay in [−1, 1], given as
    the inequality ``1 − acos_arg² ≥ 0``). ``exact``: (A4) as equality constraints ``residual(u) = 0`` in the
    unknowns ``u = [E_1..E_N, φ_1..φ_N, V_L, w_e]`` (:class:`Unknowns`), normalised by the largest power
    ``p·V_n²/min Z`` of ``base``, voltages positive.

    Parameters
    ----------
    base
        The bus at the spec's own values (names, scaling).
    bus
        The same bus with CasADi parameters (``Z``, ``theta``, ``m``, ``n``, ...).
    method
        ``analytic`` | ``exact`` (decided by the caller).
    xp
        :data:`lvmg_design.ops.CA`, or its class-weighted form (:func:`lvmg_design.aggregate.weighted`).
    exact_start
        ``() -> u``: the numeric start of the unknowns (exact method only).
    """
    import casadi as ca

    if method == "analytic":
        eq = analytic_equilibrium(bus, xp)
        P, Q, E, V_L = eq["P"], eq["Q"], eq["E"], eq["V_L"]
        u, residual, guess = ca.SX.zeros(0, 1), ca.SX.zeros(0, 1), np.zeros(0)
        inequalities = 1.0 - eq["acos_arg"] ** 2
        ineq_names = tuple(f"eq. (17) feasibility of {name}" for name in base.names)
        outputs = {"w_e": eq["w_e"][0], "E": eq["E_droop"], "P": P, "Q": Q, "V_L": V_L}
    else:
        lay = Unknowns(base.N)
        u = ca.SX.sym("u", lay.size)
        S_ref = base.p * base.V_n**2 / float(np.min(base.Z))
        residual = ca.vertcat(*exact_residual(u, bus, xp, S_ref))
        guess = exact_start()
        E, phi, V_L, w_e = lay.unpack(u)
        P, Q = powers(E, phi, V_L, 0.0, bus.Z, bus.theta, bus.p, CA)
        inequalities = ca.vertcat(E, V_L)          # voltages stay positive
        ineq_names = tuple(f"positive voltage of {name}" for name in base.names) + ("positive V_L",)
        outputs = {"w_e": w_e, "E": E, "P": P, "Q": Q, "V_L": V_L}
    outputs["P_L"] = bus.p * V_L**2 * bus.G_L        # the constant-impedance load (21)
    return SymbolicPoint(u, residual, guess, P, Q, E, V_L, inequalities, ineq_names, outputs, method)


NONIMPEDANCE_NOTE = ("loads with a constant-current or constant-power share: the closed form (15)/(19) "
                     "holds for constant-impedance loads only; used the exact equilibrium (A4)")


GFL_NOTE = ("simplified: the grid-following units are constant P/Q injections at the common bus (their PLL "
            "and current loop are not modelled); analyse or verify them in network-static, network-dynamic "
            "or detailed")


SECONDARY_NOTE = ("secondary control shifts each DG's set-points, which the closed form (15)/(19) does not "
                  "take; used the exact equilibrium (A4)")


def solve_operating_point(bus: CommonBus, method: str, analytic, exact) -> OperatingPoint:
    """The ``analysis.equilibrium`` policy: analytic (15)-(20), exact (A4), or ``auto``.

    ``auto`` takes the analytic point where (17) is feasible and otherwise the exact one, with a
    warning saying so. ``analytic`` and ``exact`` are callables returning the equilibrium
    dictionary (per unit, or per class for an aggregated fleet).
    """
    warnings: list[str] = []
    if method == "auto" and any(t.scaled for t in getattr(bus, "ni", ())):
        method = "exact"
        warnings.append(NONIMPEDANCE_NOTE)
    if method in ("auto", "analytic") and getattr(bus, "has_offsets", False):
        method = "exact"
        warnings.append(SECONDARY_NOTE)
    if method in ("analytic", "auto"):
        with np.errstate(invalid="ignore"):  # acos outside [-1, 1] is checked just below
            eq = analytic()
        try:
            check_feasible(bus, eq)
            method = "analytic"
        except InfeasibleOperatingPoint as exc:
            if method == "analytic":
                raise
            warnings.append(
                f"analytic equilibrium infeasible ({exc.dg} cannot deliver its share with "
                f"E = V = V_n); used the exact equilibrium"
            )
            method = "exact"
    if method == "exact":
        eq = exact()
    P_L, Q_L = float(np.asarray(eq["P_L"])), float(np.asarray(eq["Q_L"]))
    extra: dict = {}
    gfl = [t for t in getattr(bus, "ni", ()) if not t.scaled]
    if gfl:                  # the GFL units' constant injections: P_L, Q_L are the loads' own (docs/gfl.md)
        P_L -= sum(t.Pn for t in gfl)
        Q_L -= sum(t.Qn for t in gfl)
        extra["gfls"] = [{"name": t.name.removeprefix("gfl:"), "node": t.node, "count": t.count,
                          "P": -t.Pn / t.count, "Q": -t.Qn / t.count,
                          "V": float(eq["V_L"]), "w_pll": float(np.asarray(eq["w_e"]).ravel()[0])} for t in gfl]
        warnings.append(GFL_NOTE)
    return OperatingPoint(
        scenario=bus.scenario, method=method, names=bus.names,
        w_e=float(np.asarray(eq["w_e"]).ravel()[0]), V_L=float(eq["V_L"]),
        P=np.asarray(eq["P"], float), Q=np.asarray(eq["Q"], float), E=np.asarray(eq["E"], float),
        E_droop=np.asarray(eq["E_droop"], float), delta=np.asarray(eq["delta"], float),
        P_L=P_L, Q_L=Q_L, residual=eq.get("residual"), warnings=tuple(warnings), extra=extra,
    )


def scenario_named(spec: Spec, name: str):
    for s in spec.scenarios:
        if s.name == name:
            return s
    raise KeyError(name)


# -- the nonlinear model of (3)-(9), for simulation ------------------------------------------


def load_bus_phasor(E, phi, Z, theta, online, G_L, B_L, xp=CA):
    """Load-bus voltage ``V_L∠φ_L`` of the common-bus network for given source voltages.

    The bus is linear in its phasor (KCL with the constant-impedance load (21)-(22), which is
    the power balance (25) of A4): ``V_L = Σ o_i·E_i·e^{jφ_i}/z_i / (Σ o_i/z_i + Y_L)`` with
    ``z_i = Z_i∠θ_i``, ``Y_L = G_L − jB_L`` and ``o_i`` 1 for a connected unit, 0 otherwise.

    Returns
    -------
    tuple
        ``(V_L, φ_L)``: magnitude (V) and angle (rad).
    """
    yr, yi = online * xp.cos(theta) / Z, -online * xp.sin(theta) / Z     # o_i/z_i
    er, ei = E * xp.cos(phi), E * xp.sin(phi)
    num_r, num_i = xp.sum(yr * er - yi * ei), xp.sum(yr * ei + yi * er)
    den_r, den_i = xp.sum(yr) + G_L, xp.sum(yi) - B_L
    den2 = den_r**2 + den_i**2
    v_r = (num_r * den_r + num_i * den_i) / den2
    v_i = (num_i * den_r - num_r * den_i) / den2
    return xp.sqrt(v_r**2 + v_i**2), _atan2(v_i, v_r, xp)


def _load_bus_phasor_ni(bus: CommonBus, E, phi, Z, theta, online, G_L, B_L, pv, x, p):
    """Load-bus phasor with non-impedance load parts (docs/loads.md): KCL solved by Newton in the graph.

    ``Σ o_i·(e_i − v)/z_i − Y_L·v − conj(S_ni(|v|))·v/(p·|v|²) = 0`` (the power balance (25) with
    the load of :meth:`CommonBus.load_power`), started from the linear bus of
    :func:`load_bus_phasor` with the non-impedance parts at the admittance that draws their nominal
    power; CasADi's rootfinder gives the derivatives by the implicit-function theorem.
    """
    import casadi as ca

    from ..loadmodel import nonimpedance_power

    # a GFL unit's constant injection (not a load: no parameter, no load_scale)
    terms = [(pv[f"load.{t.name}.Pn"], pv[f"load.{t.name}.Qn"], t) if t.scaled else (t.Pn, t.Qn, t) for t in bus.ni]
    S_nom = [nonimpedance_power(t.kind, Pn, Qn, t.a, t.b, 1.0, CA) for Pn, Qn, t in terms]
    c_nom = [pv["load_scale"] if t.scaled else 1.0 for t in bus.ni]
    G0 = G_L + sum((c * P for c, (P, _) in zip(c_nom, S_nom, strict=True)), ca.SX(0)) / (bus.p * bus.V_n**2)
    B0 = B_L + sum((c * Q for c, (_, Q) in zip(c_nom, S_nom, strict=True)), ca.SX(0)) / (bus.p * bus.V_n**2)
    V0, a0 = load_bus_phasor(E, phi, Z, theta, online, G0, B0, CA)
    v = ca.SX.sym("v", 2)
    vr, vi = v[0], v[1]
    yr, yi = online * ca.cos(theta) / Z, -online * ca.sin(theta) / Z
    er, ei = E * ca.cos(phi), E * ca.sin(phi)
    i_r = ca.sum1(yr * (er - vr) - yi * (ei - vi)) - (G_L * vr + B_L * vi)
    i_i = ca.sum1(yr * (ei - vi) + yi * (er - vr)) - (G_L * vi - B_L * vr)
    V2 = vr**2 + vi**2
    for Pn, Qn, t in terms:
        P, Q = nonimpedance_power(t.kind, Pn, Qn, t.a, t.b, ca.sqrt(V2) / bus.V_n, CA)
        if t.scaled:
            P, Q = pv["load_scale"] * P, pv["load_scale"] * Q
        i_r -= (P * vr + Q * vi) / (bus.p * V2)
        i_i -= (P * vi - Q * vr) / (bus.p * V2)
    scale = bus.p * bus.V_n / float(np.min(bus.Z))         # current scale (A)
    g = ca.Function("kcl", [v, ca.vertcat(x, p)], [ca.vertcat(i_r, i_i) / scale])
    rf = ca.rootfinder("load_bus", "newton", g, {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False})
    sol = rf(ca.vertcat(V0 * ca.cos(a0), V0 * ca.sin(a0)), ca.vertcat(x, p))
    return ca.sqrt(sol[0] ** 2 + sol[1] ** 2), ca.atan2(sol[1], sol[0])


def _atan2(y, x, xp):
    if xp is NP:
        return np.arctan2(y, x)
    import casadi as ca

    return ca.atan2(y, x)


def nonlinear_model(spec: Spec, scenario, offsets: tuple | None = None):
    """Nonlinear common-bus model, eqs. (3)-(9) with the low-pass power filters (5)-(6).

    States per unit (the order of (29)): ``E_i`` (V), ``φ_i`` (rad, in the frame rotating at
    the equilibrium frequency ``w_e``), ``ω_i`` (rad/s). With ``P_if``, ``Q_if`` the filtered
    powers, ``ω_i = ω_s − m_i·P_if`` (3) and ``E_i = E_s − n_i·Q_if`` (4), so

    - ``dE_i/dt = −w_fi·(E_i − E_s) − n_i·w_fi·Q_i``
    - ``dφ_i/dt = ω_i − w_e``  (7)
    - ``dω_i/dt = −w_fi·(ω_i − ω_s) − m_i·w_fi·P_i``

    with ``P_i, Q_i`` from (8)-(9) (:func:`powers`) and the load-bus phasor solved exactly
    at every instant (:func:`load_bus_phasor`), so the ODE is explicit. The coupling is static
    with its reactance at ``w_n`` (A1). Its Jacobian at the exact equilibrium (A4) is the state
    matrix (24)-(30). A disconnected unit (``online = 0``) delivers no power.

    Returns
    -------
    lvmg_design.dynamics.NonlinearModel
        Starting at the exact equilibrium (A4) of ``scenario`` (the analytic one (15)-(20) is
        an approximation and not a fixed point of these equations).
    """
    import casadi as ca

    from ..dynamics import NonlinearModel, parameter_vector, unit_names

    bus = CommonBus.from_spec(spec, scenario.load_scale, scenario.name)
    if offsets is not None:                 # secondary control's set-point offsets, held constant here
        bus = bus.with_(dw_s=np.asarray(offsets[0], float), dE_s=np.asarray(offsets[1], float))
    eq = exact_equilibrium(bus)
    units = [u for u, _ in unit_names(spec)]
    N = len(units)
    loads = [ld.name for ld in spec.loads]
    params = tuple(["load_scale", "E_s", "w_s"]
                   + [f"load.{name}.{k}" for name in loads for k in ("G", "B")]
                   + [f"{u}.{k}" for k in ("R", "L", "m", "n", "w_f", "online") for u in units]
                   + [f"load.{t.name}.{k}" for t in bus.ni if t.scaled for k in ("Pn", "Qn")])
    p = ca.SX.sym("p", len(params))
    pv = {name: p[i] for i, name in enumerate(params)}

    def per_unit(kind):
        return ca.vertcat(*[pv[f"{u}.{kind}"] for u in units])

    R, L, m, n, w_f, online = (per_unit(k) for k in ("R", "L", "m", "n", "w_f", "online"))
    X = bus.w_n * L
    Z, theta = ca.sqrt(R**2 + X**2), ca.atan2(X, R)
    if bus.ni:
        from ..loadmodel import impedance_share

        share = {ld.name: impedance_share(ld) for ld in spec.loads}
        G_L = pv["load_scale"] * sum((share[name] * pv[f"load.{name}.G"] for name in loads), ca.SX(0))
        B_L = pv["load_scale"] * sum((share[name] * pv[f"load.{name}.B"] for name in loads), ca.SX(0))
    else:
        G_L = pv["load_scale"] * sum((pv[f"load.{name}.G"] for name in loads), ca.SX(0))
        B_L = pv["load_scale"] * sum((pv[f"load.{name}.B"] for name in loads), ca.SX(0))

    x = ca.SX.sym("x", 3 * N)
    E, phi, w = x[0:N], x[N:2 * N], x[2 * N:3 * N]
    if bus.ni:
        V_L, phi_L = _load_bus_phasor_ni(bus, E, phi, Z, theta, online, G_L, B_L, pv, x, p)
    else:
        V_L, phi_L = load_bus_phasor(E, phi, Z, theta, online, G_L, B_L, CA)
    P, Q = powers(E, phi, V_L, phi_L, Z, theta, bus.p, CA)                 # (8)-(9)
    P, Q = online * P, online * Q
    w_e = float(np.asarray(eq["w_e"]).ravel()[0])
    E_s, w_s = pv["E_s"], pv["w_s"]
    if offsets is not None:
        E_s, w_s = E_s + ca.DM(np.asarray(offsets[1], float)), w_s + ca.DM(np.asarray(offsets[0], float))
    dE = -w_f * (E - E_s) - n * w_f * Q                                    # (4), (6)
    dphi = w - w_e                                                          # (7)
    dw = -w_f * (w - w_s) - m * w_f * P                                    # (3), (5)
    f = ca.Function("f", [x, p], [ca.vertcat(dE, dphi, dw)], ["x", "p"], ["ode"])
    outputs = ca.Function("outputs", [x, p], [w, E, P, Q, V_L], ["x", "p"], ["w", "E", "P", "Q", "V"])
    x0 = np.concatenate([np.asarray(eq["E"], float), np.asarray(eq["phi"], float),
                         np.full(N, w_e)])
    return NonlinearModel(
        model="simplified", scenario=scenario.name, f=f, outputs=outputs, x0=x0,
        p0=parameter_vector(spec, params, scenario.load_scale), states=tuple(state_names(tuple(units))),
        params=params, units=tuple(units), nodes=("load bus",), w_e=w_e,
        notes=("simplified model: one common load bus, lines neglected, static couplings at w_n",),
    )
