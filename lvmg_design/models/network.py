"""Network models: the microgrid as built (METHOD.md part B).

Nodes, lines ``R + jωL`` (radial or meshed), DGs behind their coupling
impedance at nodes, constant-impedance loads at nodes (series R–L; a P/Q load
is the series impedance that draws P + jQ at nominal voltage). A spec without
nodes is one common bus.

Both fidelities come from ONE set of CasADi expressions (:func:`network_equations`),
written in a dq frame rotating at the equilibrium frequency ``ω_e`` (phasors as
``re + j·im`` pairs, peak phase-to-neutral):

- branch ``b`` from ``a`` to ``c`` (a DG source, a node or ground):
  ``drop_b = c_b·(v_a − v_c) − (R_b + jX_b)·i_b``, ``X_b = ω·L_b`` (``c_b`` a
  connection factor: a DG's online flag, the load scale, 1 for lines);
- Kirchhoff's current law at every node: ``Σ i_in − Σ i_out = 0``;
- DG ``i`` (eqs. (3)-(7), (24)): ``dE_i/dt = w_fi·(E_s − n_i·Q_i − E_i)``,
  ``dφ_i/dt = ω_i − ω_e``, ``dω_i/dt = w_fi·(ω_s − m_i·P_i − ω_i)``, with
  ``P_i + jQ_i = p·e_i·conj(i_ci)`` measured at the DG terminal (the source
  side of its coupling, where the inverter measures; ``power_at="node"`` takes
  the node side instead, which is what the simplified method (8)-(9) uses).

``network-static`` keeps every branch algebraic (``drop_b = 0``: the phasor network,
Kron-reduced onto the DG states when the state matrix is formed), with reactances at the
mean frequency of the connected DGs (``ω_e`` at any equilibrium); ``network-dynamic``
makes every inductor current a state, ``L_b·di_b/dt = drop_b``. So network-static is the
quasi-static limit of network-dynamic (its slow eigenvalues converge linearly as the
inductances shrink). A node whose branches are all inductive (more precisely: every node
of a group joined by resistive lines that has no resistive path to ground or to a
source) gets a large shunt resistance so that its voltage is defined; the shunt is part
of both fidelities (they share one equilibrium), and the output states its value and its
share of the load power.

The equilibrium is the islanded droop power flow (no slack bus): unknowns the
DG voltages and angles, the node voltages, the branch currents (auxiliary, one
per branch equation) and the common frequency ``ω_e``; one angle reference (the
first node's voltage is real). Newton with the exact CasADi Jacobian, started
from the simplified analytic equilibrium (15)-(20). The state matrix is
``A = f_x − f_z·g_z⁻¹·g_x`` with every block by CasADi's automatic
differentiation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InfeasibleOperatingPoint, SpecError
from ..linear import StateMatrix, SymbolicLinearisation, reduce
from ..newton import damped_newton
from ..ops import CA
from ..spec import Spec
from .kernel import Layout, dae, gfl_states, lag_states, layout, pf_residual, scales, split_u, unpack_xz, xz_of
from .simplified import CommonBus, OperatingPoint, analytic_equilibrium, initial_guess

GROUND = -1
DEFAULT_SHUNT_SHARE = 1e-5
SHUNT_SHARE_RANGE = (1e-7, 1e-4)   # tested: results do not depend on the share within it
COMMON_BUS = "bus"


# -- topology ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Branch:
    """A line, load or shunt: from node ``frm`` to node ``to`` (or :data:`GROUND`).

    A load's ``R``, ``L`` are its series impedance at ``load_scale = 1`` (``1/Y``); the
    network equations scale its admittance by :attr:`Network.load_scale`.
    """

    name: str
    kind: str        # "line" | "load" | "shunt"
    frm: int
    to: int
    R: float         # ohm
    L: float         # H
    share: float = 1.0   # a load's constant-impedance share (its admittance is share/(R + jX))


@dataclass(frozen=True)
class Network:
    """Numeric topology of one scenario.

    Units (a DG with ``count = k`` appears k times, in :class:`CommonBus`
    order) feed their node through a coupling branch; the branches of the
    network equations are the N couplings first, then :attr:`branches`.
    """

    names: tuple[str, ...]
    unit_node: tuple[int, ...]
    R_c: np.ndarray
    L_c: np.ndarray
    m: np.ndarray
    n: np.ndarray
    w_f: np.ndarray
    nodes: tuple[str, ...]
    branches: tuple[Branch, ...]
    p: float
    V_n: float
    E_s: float
    w_s: float
    w_n: float
    scenario: str = "nominal"
    load_scale: float = 1.0                      # factor on every load admittance
    merged: dict = field(default_factory=dict)   # node alias -> node kept (zero-impedance lines)
    injections: tuple = ()   # (node, LoadPart): non-impedance load parts drawn at nodes (docs/loads.md)
    dw_s: Any = None         # per-unit set-point offsets (secondary control, lvmg_design.secondary)
    dE_s: Any = None
    gfls: tuple = ()         # grid-following units (lvmg_design.models.gfl.GflUnit) at nodes

    @property
    def G(self) -> int:
        return len(self.gfls)

    @property
    def N(self) -> int:
        return len(self.names)

    @property
    def K(self) -> int:
        return len(self.nodes)

    @property
    def B(self) -> int:
        """All branches: couplings first."""
        return self.N + len(self.branches)

    @property
    def branch_names(self) -> list[str]:
        return [f"coupling.{u}" for u in self.names] + [b.name for b in self.branches]

    @property
    def L_all(self) -> np.ndarray:
        return np.concatenate([self.L_c, [b.L for b in self.branches]])

    @property
    def shunts(self) -> list[Branch]:
        return [b for b in self.branches if b.kind == "shunt"]

    def incidence(self) -> np.ndarray:
        """``M`` (K × B): +1 where a branch enters a node, −1 where it leaves."""
        M = np.zeros((self.K, self.B))
        for j, k in enumerate(self.unit_node):
            M[k, j] = 1.0
        for b, br in enumerate(self.branches, start=self.N):
            if br.frm != GROUND:
                M[br.frm, b] -= 1.0
            if br.to != GROUND:
                M[br.to, b] += 1.0
        return M

    @classmethod
    def from_spec(cls, spec: Spec, load_scale: float = 1.0, scenario: str = "nominal",
                  shunt_share: float = DEFAULT_SHUNT_SHARE) -> Network:
        s = spec.system
        w_n = s.nominal_frequency
        names_all = spec.nodes or [COMMON_BUS]
        # zero-impedance lines merge their nodes (union-find)
        parent = {k: k for k in names_all}

        def root(k: str) -> str:
            while parent[k] != k:
                k = parent[k]
            return k

        for ln in spec.lines:
            if ln.R == 0 and ln.inductance(w_n) == 0:
                a, b = root(ln.from_), root(ln.to)
                if a != b:
                    parent[b] = a
        nodes = [k for k in names_all if root(k) == k]
        index = {k: nodes.index(root(k)) for k in names_all}
        merged = {k: root(k) for k in names_all if root(k) != k}

        def node_of(name: str | None) -> int:
            return index[name or COMMON_BUS]

        names, unit_node, R_c, L_c, m, n, w_f = [], [], [], [], [], [], []
        for d in spec.dgs:
            z = d.coupling.impedance(w_n)
            for k in range(d.count):
                names.append(d.name if d.count == 1 else f"{d.name}#{k + 1}")
                unit_node.append(node_of(d.node))
                R_c.append(z.real)
                L_c.append(z.imag / w_n)
                m.append(d.m)
                n.append(d.n)
                w_f.append(spec.w_f(d))
        branches: list[Branch] = []
        for i, ln in enumerate(spec.lines):
            L = ln.inductance(w_n)
            a, b = index[ln.from_], index[ln.to]
            if a == b:
                if ln.R == 0 and L == 0:
                    continue
                raise SpecError([(f"lines[{i}]", f"line {ln.name!r} closes a loop of zero-impedance lines")])
            branches.append(Branch(ln.name, "line", a, b, ln.R, L))
        from ..loadmodel import impedance_share, part_of

        P_load = 0.0
        injections = []
        for i, ld in enumerate(spec.loads):
            Y = ld.admittance(s)
            if Y == 0:
                continue
            part = part_of(ld, spec)
            if part is not None:
                injections.append((node_of(ld.node), part))
            share = impedance_share(ld)
            if share == 0:
                continue
            Z = 1.0 / Y                  # at load_scale = 1; the equations scale the admittance
            X = Z.imag if abs(Z.imag) > 1e-12 * abs(Z) else 0.0
            if X < 0:
                raise SpecError([(f"loads[{i}]", f"load {ld.name!r} is capacitive; the network models take "
                                  "series R-L loads only")])
            branches.append(Branch(ld.name, "load", node_of(ld.node), GROUND, Z.real, X / w_n, share))
            P_load += s.p * s.nominal_voltage**2 * Y.real * load_scale * share
        # shunts: every node of a group joined by resistive lines that has no resistive path to
        # ground (a load with L = 0) or to a source (a coupling with L = 0)
        group = list(range(len(nodes)))

        def groot(k: int) -> int:
            while group[k] != k:
                k = group[k]
            return k

        for br in branches:
            if br.kind == "line" and br.L == 0:
                group[groot(br.to)] = groot(br.frm)
        grounded = {groot(br.frm) for br in branches if br.kind == "load" and br.L == 0 and load_scale > 0}
        grounded |= {groot(k) for k, L in zip(unit_node, L_c, strict=True) if L == 0}
        needs = [k for k in range(len(nodes)) if groot(k) not in grounded]
        if needs:
            if P_load <= 0:
                full = sum((ld.admittance(s).real for ld in spec.loads), 0.0) * s.p * s.nominal_voltage**2
                P_load = full if full > 0 else s.p * s.nominal_voltage**2 / min(abs(complex(r, w_n * x))
                                                                              for r, x in zip(R_c, L_c, strict=True))
            # the shunts together draw ``shunt_share`` of the load power at nominal voltage
            R_sh = s.p * s.nominal_voltage**2 * len(needs) / (shunt_share * P_load)
            for k in needs:
                branches.append(Branch(f"shunt.{nodes[k]}", "shunt", k, GROUND, R_sh, 0.0))
        from .gfl import units_from_spec

        return cls(
            names=tuple(names), unit_node=tuple(unit_node), R_c=np.array(R_c), L_c=np.array(L_c),
            m=np.array(m), n=np.array(n), w_f=np.array(w_f), nodes=tuple(nodes), branches=tuple(branches),
            p=s.p, V_n=s.nominal_voltage, E_s=s.E_s, w_s=s.w_s, w_n=w_n, scenario=scenario,
            load_scale=float(load_scale), merged=merged, injections=tuple(injections),
            gfls=units_from_spec(spec, node_of),
        )


# -- the equations, written once ----------------------------------------------------------------


def network_equations(net: Network, x_dg, v_re, v_im, i_re, i_im, w_frame, *, R_c=None, L_c=None,
                      m=None, n=None, w_f=None, online=None, R_b=None, L_b=None, load_scale=None,
                      E_s=None, w_s=None, power_at: str = "terminal", w_react=None,
                      source=None, injections=None, injections_linear: bool = False,
                      v_meas=None, x_gfl=None, gfl_params=None, gfl_current=None) -> dict[str, Any]:
    """The nonlinear network-and-droop equations of both fidelities (CasADi expressions).

    Every parameter defaults to the value in ``net`` and may be a CasADi expression instead
    (the design NLP passes symbolic couplings and droops, the simulation every parameter of
    the convention of :mod:`lvmg_design.dynamics`).

    Branch ``b`` (couplings first, then ``net.branches``) carries ``i_b`` from ``a`` to ``c``:
    ``drop_b = c_b·(v_a − v_c) − (R_b + jX_b)·i_b`` (``= L_b·di_b/dt``) with the connection factor
    ``c_b``: the unit's online flag for a coupling (0: no current, no power), ``load_scale`` for a
    load (``R_b``, ``L_b`` its impedance at scale 1, so ``c·Δv − Z·i`` is ``Δv − (Z/c)·i`` times
    ``c`` and stays regular at ``c = 0``), 1 for lines and shunts. A coupling current enters its
    node's KCL times the online flag (so a disconnection is instant in network-dynamic too).

    Parameters
    ----------
    x_dg
        ``[E_1..E_N, φ_1..φ_N, ω_1..ω_N]`` (the states of (29)).
    v_re, v_im
        Node voltages (K each); ``i_re, i_im``: branch currents (B each, couplings first).
    w_frame
        Angular frequency of the dq frame (``ω_e`` at the equilibrium).
    R_c, L_c, m, n, w_f, online
        Per unit (CommonBus order): coupling (ohm, H), droops, filter cut-off (rad/s),
        connection flag (1 or 0).
    R_b, L_b
        Per entry of ``net.branches`` (ohm, H; loads at ``load_scale = 1``).
    load_scale
        Factor on every load admittance (default ``net.load_scale``).
    E_s, w_s
        Droop set-points (V, rad/s).
    power_at
        ``"terminal"`` (source side of the coupling) or ``"node"`` (node side, as (8)-(9)).
    w_react
        Frequency at which reactances ``X = w·L`` are taken (default ``w_frame``; ``w_n`` only
        to compare with the simplified method, whose couplings are static at ``w_n``).
    source
        ``(re, im)`` of the voltages that feed the couplings (N each); default ``E_i∠φ_i`` of
        ``x_dg`` (the ``detailed`` model feeds them from the filter capacitors).
    injections
        ``(Pn, Qn, a, b)`` per entry of ``net.injections`` (numbers or CasADi expressions; default
        the spec's): the non-impedance load parts (:mod:`lvmg_design.loadmodel`), each drawing
        ``S(|v|)·load_scale`` at its node as the current ``i = conj(S)·v/(p·|v|²)`` (KCL).
    injections_linear
        Take each injection as the admittance that draws its nominal power at ``V_n`` (a linear
        network: the start of Newton).
    v_meas
        network-dynamic: per injection the state ``V_m``, the voltage magnitude its power follows
        through the lag ``τ·dV_m/dt = |v| − V_m`` (``f_inj``); the current is then
        ``conj(S(V_m))·v/(p·V_m²)``, an admittance on the time scale of the inductor currents (a
        constant-power load fed through inductors alone is otherwise a negative resistance with no
        capacitance: ill-posed). ``None``: ``V_m = |v|`` (network-static, the power flow).
    x_gfl
        The states ``[θ, ε, V_m]`` of the GFL units ``net.gfls`` (:mod:`lvmg_design.models.gfl`); ``None``:
        their equilibrium values at the node voltages and ``w_frame`` (the power flow).
    gfl_params
        Per GFL unit overrides ``{"P", "Q", "online"}`` (CasADi expressions: the simulation's parameters).
    gfl_current
        ``(i_d, i_q)`` per GFL unit in its PLL frame: the current injected (``detailed``'s filter current);
        default the ideal current source at the reference.

    Returns
    -------
    dict
        ``f_dg`` (3N: (3)-(7) with the filters of (24)), ``drop_re``, ``drop_im`` (B: the
        branch equations, equal to ``L·di/dt``), ``kcl_re``, ``kcl_im`` (K), ``P``, ``Q`` (N,
        measured at ``power_at``, 0 offline), ``e_re``, ``e_im``, ``L``, ``R`` (B); with GFL units
        ``f_gfl`` (3G), ``P_gfl``, ``Q_gfl`` (G, delivered at their nodes).
    """
    import casadi as ca

    def vec(value, default):
        value = default if value is None else value
        if isinstance(value, ca.SX | ca.MX | ca.DM):
            return value
        return ca.DM(np.asarray(value, dtype=float).reshape(-1, 1))

    N, nb = net.N, len(net.branches)
    R_c = vec(R_c, net.R_c)
    L_c = vec(L_c, net.L_c)
    m, n, w_f = vec(m, net.m), vec(n, net.n), vec(w_f, net.w_f)
    online = vec(online, np.ones(N))
    R_b = vec(R_b, [b.R for b in net.branches]) if nb else ca.DM(0, 1)
    L_b = vec(L_b, [b.L for b in net.branches]) if nb else ca.DM(0, 1)
    load_scale = net.load_scale if load_scale is None else load_scale
    E_s = net.E_s if E_s is None else E_s
    w_s = net.w_s if w_s is None else w_s
    if net.dE_s is not None:          # secondary control: per-unit offsets on the set-points
        E_s = E_s + vec(None, net.dE_s)
    if net.dw_s is not None:
        w_s = w_s + vec(None, net.dw_s)
    w_react = w_frame if w_react is None else w_react
    E, phi, w = x_dg[0:N], x_dg[N:2 * N], x_dg[2 * N:3 * N]
    e_re, e_im = (E * ca.cos(phi), E * ca.sin(phi)) if source is None else source
    R, L = ca.vertcat(R_c, R_b), ca.vertcat(L_c, L_b)
    X = w_react * L
    c_v = ca.vertcat(online, *[(load_scale if b.share == 1.0 else load_scale * b.share) if b.kind == "load"
                               else 1.0 for b in net.branches])
    c_i = ca.vertcat(online, ca.DM.ones(nb, 1))
    M = ca.DM(net.incidence())
    S = ca.DM(np.vstack([np.eye(N), np.zeros((nb, N))]))
    drop_re = c_v * (ca.mtimes(S, e_re) - ca.mtimes(M.T, v_re)) - (R * i_re - X * i_im)
    drop_im = c_v * (ca.mtimes(S, e_im) - ca.mtimes(M.T, v_im)) - (R * i_im + X * i_re)
    kcl_re, kcl_im = ca.mtimes(M, c_i * i_re), ca.mtimes(M, c_i * i_im)
    if net.injections:
        from ..loadmodel import nonimpedance_power

        terms = injections if injections is not None else [(t.Pn, t.Qn, t.a, t.b) for _, t in net.injections]
        d_re, d_im = [0.0] * net.K, [0.0] * net.K    # current drawn at each node
        f_inj = []
        for j, ((k, part), (Pn, Qn, a, b)) in enumerate(zip(net.injections, terms, strict=True)):
            V2 = v_re[k] ** 2 + v_im[k] ** 2
            if v_meas is not None:
                f_inj.append((ca.sqrt(V2) - v_meas[j]) / part.tau)
                V2 = v_meas[j] ** 2
            if injections_linear:       # the admittance that draws the nominal power at V_n
                P_k, Q_k, V2 = Pn, Qn, net.V_n**2
            else:
                P_k, Q_k = nonimpedance_power(part.kind, Pn, Qn, a, b, ca.sqrt(V2) / net.V_n, CA)
            P_k, Q_k = load_scale * P_k, load_scale * Q_k
            d_re[k] = d_re[k] + (P_k * v_re[k] + Q_k * v_im[k]) / (net.p * V2)
            d_im[k] = d_im[k] + (P_k * v_im[k] - Q_k * v_re[k]) / (net.p * V2)
        kcl_re, kcl_im = kcl_re - ca.vertcat(*d_re), kcl_im - ca.vertcat(*d_im)
    gfl = None
    if net.gfls:                      # grid-following units: currents injected at their nodes (G6)
        from . import gfl as gfl_mod

        x_gfl_given = x_gfl is not None
        if x_gfl is None:
            x_gfl = gfl_mod.equilibrium_states(net.gfls, v_re, v_im, w_frame, net.w_n)
        gfl = gfl_mod.equations(net.gfls, x_gfl, v_re, v_im, w_frame, K=net.K, p=net.p, V_n=net.V_n,
                                w_n=net.w_n, i_dq=gfl_current, **(gfl_params or {}))
        kcl_re, kcl_im = kcl_re + gfl["inj_re"], kcl_im + gfl["inj_im"]
    ic_re, ic_im = i_re[0:N], i_im[0:N]
    if power_at == "terminal":
        a_re, a_im = e_re, e_im
    elif power_at == "node":
        U = ca.DM(np.eye(net.K)[list(net.unit_node)])
        a_re, a_im = ca.mtimes(U, v_re), ca.mtimes(U, v_im)
    else:
        raise ValueError(f"power_at must be 'terminal' or 'node', got {power_at!r}")
    P = online * net.p * (a_re * ic_re + a_im * ic_im)
    Q = online * net.p * (a_im * ic_re - a_re * ic_im)
    f_dg = ca.vertcat(w_f * (E_s - n * Q - E), w - w_frame, w_f * (w_s - m * P - w))
    out = {"f_dg": f_dg, "drop_re": drop_re, "drop_im": drop_im, "kcl_re": kcl_re, "kcl_im": kcl_im,
           "P": P, "Q": Q, "e_re": e_re, "e_im": e_im, "L": L, "R": R}
    if v_meas is not None and net.injections:
        out["f_inj"] = ca.vertcat(*f_inj)
    if gfl is not None:
        out.update(f_gfl=gfl["f"], P_gfl=gfl["P"], Q_gfl=gfl["Q"], gfl=gfl, gfl_from_states=x_gfl_given)
    return out


def load_power(net: Network, i_abs2):
    """``P_L = p·Σ_loads R_b/ls·|i_b|²``: the active power the loads absorb (the load part of
    :meth:`NetworkModel.operating_point`'s branch powers), from the squared branch currents (couplings
    first, as the power-flow unknowns), numpy or CasADi."""
    ls = net.load_scale
    total = 0.0
    for b, br in enumerate(net.branches, start=net.N):
        if br.kind == "load" and ls > 0:
            total = total + net.p * br.R / ls * i_abs2[b]
    return total


# -- the model ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class NetworkOperatingPoint(OperatingPoint):
    """An :class:`OperatingPoint` that also keeps the full power-flow solution (not in the JSON).

    ``V_L`` is the voltage magnitude of the reference node (the first); ``extra`` holds every
    node voltage, the losses, the shunts and where the powers are measured.
    """

    power_flow: dict = field(default_factory=dict, repr=False, compare=False)


class NetworkModel:
    """``network-static`` / ``network-dynamic``: the interface of every model.

    ``operating_point(scenario) -> OperatingPoint`` (the islanded droop power flow),
    ``linearise(op) -> StateMatrix`` (AD Jacobian, Kron-reduced algebraic network),
    ``symbolic(scenario, params) -> SymbolicLinearisation`` (design NLP),
    ``nonlinear(scenario) -> NonlinearModel`` (simulation).

    Parameters
    ----------
    power_at
        ``"terminal"`` (default, where the inverter measures) or ``"node"`` (receiving end of
        the coupling, as the simplified method (8)-(9)).
    reactance_at
        ``"w_e"`` (default: the equilibrium frequency; in network-static's time response the mean
        frequency of the connected DGs, see :meth:`_w_react`) or ``"w_n"`` (static couplings as
        in the simplified method; only with ``dynamic=False``, for comparison).
    shunt_share
        Shunt resistances at nodes without a non-inductive branch, as the share of the load
        power they draw together at nominal voltage (results are independent of it within
        :data:`SHUNT_SHARE_RANGE`).
    """

    def __init__(self, spec: Spec, dynamic: bool, power_at: str = "terminal", reactance_at: str = "w_e",
                 shunt_share: float = DEFAULT_SHUNT_SHARE):
        if reactance_at not in ("w_e", "w_n"):
            raise ValueError("reactance_at must be 'w_e' or 'w_n'")
        if dynamic and reactance_at != "w_e":
            raise ValueError("network-dynamic takes reactances at the frame frequency w_e")
        self.spec = spec
        self.dynamic = dynamic
        self.name = "network-dynamic" if dynamic else "network-static"
        self.power_at = power_at
        self.reactance_at = reactance_at
        self.shunt_share = shunt_share
        self._cache: dict[str, Any] = {}

    # -- building blocks ----------------------------------------------------------------------
    offsets: tuple | None = None        # (dw_s, dE_s) per unit: secondary control (lvmg_design.secondary)

    def network(self, scenario) -> Network:
        return self._offset(Network.from_spec(self.spec, scenario.load_scale, scenario.name, self.shunt_share))

    def _offset(self, net: Network) -> Network:
        if self.offsets is None:
            return net
        from dataclasses import replace

        return replace(net, dw_s=np.asarray(self.offsets[0], float), dE_s=np.asarray(self.offsets[1], float))

    def _w_react(self, w_frame, net: Network, x_dg=None, online=None):
        """Frequency of the reactances ``X = w·L``.

        network-dynamic: the frame's (its currents rotate with the frame, so at any equilibrium the
        reactances act at the equilibrium frequency). network-static: the mean frequency of the
        connected DGs of ``x_dg`` (``Σ o_i·ω_i / Σ o_i``): the common frequency ``ω_e`` at every
        equilibrium, so the static time-domain model settles at the power flow after an event that
        moves the frequency (reactances fixed at the frame's would miss it by ``Δω/ω``).
        ``reactance_at="w_n"``: the nominal frequency (static couplings as in the simplified method).
        """
        if self.reactance_at == "w_n":
            return net.w_n
        if self.dynamic or x_dg is None:
            return w_frame
        import casadi as ca

        N = net.N
        o = ca.DM.ones(N) if online is None else online
        return ca.dot(o, x_dg[2 * N:3 * N]) / ca.sum1(o)

    def w_react(self, w_frame, net: Network, x_dg=None, online=None):
        """The frequency of the reactances ``X = w·L`` (:meth:`_w_react`; the accessor for other modules)."""
        return self._w_react(w_frame, net, x_dg, online)

    def power_flow_residual(self, net: Network, u, **kw):
        """``(r, eqs)``: the islanded droop power flow ``r(u) = 0`` of ``net`` in the power-flow unknowns ``u``
        (a CasADi symbol of ``layout(net, False).nu``) with the DG parameters ``kw`` of
        :func:`network_equations` (symbolic or numeric), residuals scaled as
        :func:`lvmg_design.models.kernel.pf_residual`: the one build of the residual for the power flow, the
        symbolic linearisation (:meth:`symbolic`), the batched evaluators
        (:mod:`lvmg_design.models.network_batch`) and the modal formulation."""
        import casadi as ca

        lay_pf = layout(net, dynamic=False)
        E, phi, w_e, v_re, v_im, i_re, i_im = split_u(u, lay_pf)
        x_dg = ca.vertcat(E, phi, w_e * ca.DM.ones(net.N))
        eqs = network_equations(net, x_dg, v_re, v_im, i_re, i_im, w_e, w_react=self.w_react(w_e, net, x_dg),
                                **kw)
        I_ref, _V_ref = scales(net)
        return pf_residual(eqs, net, lay_pf, I_ref), eqs

    def _pf_functions(self, net: Network, lay: Layout):
        key = f"pf:{net.scenario}"
        if key not in self._cache:
            import casadi as ca

            u = ca.SX.sym("u", lay.nu)
            r, eqs = self.power_flow_residual(net, u, power_at=self.power_at)
            F = ca.Function("pf", [u], [r, ca.jacobian(r, u), eqs["P"], eqs["Q"],
                                        eqs.get("P_gfl", ca.SX(0, 1)), eqs.get("Q_gfl", ca.SX(0, 1))])
            self._cache[key] = F
        return self._cache[key]

    def _lin_functions(self, net: Network, dynamic: bool, linear: bool = False):
        lay = layout(net, dynamic)
        linear = linear and bool(net.injections)
        key = f"lin:{net.scenario}:{dynamic}" + (":linear" if linear else "")
        if key not in self._cache:
            import casadi as ca

            x = ca.SX.sym("x", lay.nx)
            z = ca.SX.sym("z", lay.nz)
            w = ca.SX.sym("w_e")
            x_dg, v_re, v_im, i_re, i_im = unpack_xz(x, z, lay)
            eqs = network_equations(net, x_dg, v_re, v_im, i_re, i_im, w, power_at=self.power_at,
                                    w_react=self._w_react(w, net, x_dg), injections_linear=linear,
                                    v_meas=lag_states(x, lay), x_gfl=gfl_states(x, lay))
            f, g = dae(eqs, lay, *scales(net))
            F = ca.Function("dae_jacobians", [x, z, w], [f, g, ca.jacobian(f, x), ca.jacobian(f, z),
                                                ca.jacobian(g, x), ca.jacobian(g, z)])
            self._cache[key] = F
        return self._cache[key]

    # -- the islanded droop power flow --------------------------------------------------------
    def _guesses(self, net: Network, lay: Layout, scenario):
        """Start points: the simplified analytic equilibrium (15)-(20), then E = E_s, φ = 0."""
        bus = CommonBus.from_spec(self.spec, scenario.load_scale, scenario.name)
        with np.errstate(invalid="ignore"):     # (17) outside its domain: initial_guess clips it
            g0 = initial_guess(bus)
            eq = analytic_equilibrium(bus)     # [E, φ (φ_L = 0), V_L, w_e] from (15)-(20), clipped to (17)'s domain
        N = net.N
        # where (19) breaks down (a purely resistive coupling gives sin δ = 0) fall back per entry
        E0 = np.where(np.isfinite(g0[:N]), g0[:N], net.E_s)
        phi0 = np.where(np.isfinite(g0[N:2 * N]), g0[N:2 * N], 0.0)
        w0 = float(g0[2 * N + 1]) if np.isfinite(g0[2 * N + 1]) else net.w_s
        yield E0, phi0, w0
        yield np.full(N, net.E_s), np.zeros(N), float(np.mean(eq["w_e"]))

    def _network_solution(self, net: Network, E, phi, w_e) -> np.ndarray:
        """Node voltages and branch currents of the linear static network fed by ``E∠φ``.

        Non-impedance load parts are taken as the admittances that draw their nominal power.
        """
        lay = layout(net, dynamic=False)
        F = self._lin_functions(net, dynamic=False, linear=True)
        x = np.concatenate([E, phi, np.full(net.N, w_e)])
        if net.gfls:      # each GFL as its set-point current at nominal voltage in phase with the reference
            eps = [(w_e - net.w_n) / u.ki for u in net.gfls]
            x = np.concatenate([x, np.zeros(net.G), eps, np.full(net.G, net.V_n)])
        z0 = np.zeros(lay.nz)
        _, g, _, _, _, gz = (np.array(a) for a in F(x, z0, w_e))
        return np.linalg.solve(gz, -g.ravel())

    def power_flow(self, scenario, tol: float = 1e-11, max_iter: int = 50) -> dict[str, Any]:
        """The islanded droop power flow of one scenario (the equilibrium of both fidelities).

        Raises
        ------
        InfeasibleOperatingPoint
            Newton did not converge from any start point; the message gives the residual. With
            constant-power or constant-current load shares (docs/loads.md) it names the node with
            the lowest voltage at the nose of the P-V curve, and that voltage
            (:func:`lvmg_design.loadmodel.collapse`).
        """
        from .gfl import require_grid_forming

        require_grid_forming(self.spec, scenario.name)
        try:
            return self._power_flow(scenario, tol, max_iter)
        except InfeasibleOperatingPoint:
            if not self.network(scenario).injections:
                raise
        from ..loadmodel import collapse
        from ..spec import Scenario

        def at(f: float, _start):
            probe = type(self).__new__(type(self))           # a fresh cache: the functions depend on the scale
            probe.__dict__.update(self.__dict__, _cache={})
            pf = probe._power_flow(Scenario(name=scenario.name, load_scale=f * scenario.load_scale), tol, max_iter)
            V = np.abs(pf["v"])
            k = int(np.argmin(V))
            return float(V[k]), pf["net"].nodes[k], None

        raise collapse(at, scenario.name, self.spec.system.nominal_voltage)

    def _power_flow(self, scenario, tol: float, max_iter: int) -> dict[str, Any]:
        net = self.network(scenario)
        lay = layout(net, dynamic=False)
        F = self._pf_functions(net, lay)
        K = net.K
        best: tuple[float, Any] = (math.inf, None)
        low = None
        for E0, phi0, w0 in self._guesses(net, lay, scenario):
            z = self._network_solution(net, E0, phi0, w0)
            v0 = z[0] + 1j * z[K]
            rot = np.exp(-1j * np.angle(v0))            # angle reference: node 0 real
            v = (z[0:K] + 1j * z[K:2 * K]) * rot
            i = (z[2 * K:2 * K + net.B] + 1j * z[2 * K + net.B:]) * rot
            u = np.concatenate([E0, phi0 + np.angle(rot), [w0], v.real, v.imag[1:], i.real, i.imag])
            u, norm = _newton(F, u, tol, max_iter)
            if not (norm < 1e-9 and np.all(np.isfinite(u))):
                if norm < best[0]:
                    best = (norm, u)
                continue
            res = self._pf_result(net, lay, F, u, norm)
            V_min = 0.5 * net.V_n        # the high-voltage solution (as the design NLP's inequalities)
            if np.all(res["E"] > V_min) and np.all(np.abs(res["v"]) > V_min):
                return res
            low = res
        if low is not None:
            raise InfeasibleOperatingPoint(
                f"scenario {scenario.name!r}: the islanded droop power flow converged only to a low-voltage "
                f"solution (lowest node voltage {np.min(np.abs(low['v'])):.4g} V, below half the nominal "
                f"{net.V_n:g} V); the load is too heavy for the DGs, couplings and lines",
                scenario=scenario.name,
            )
        raise InfeasibleOperatingPoint(
            f"scenario {scenario.name!r}: the islanded droop power flow of the network did not converge "
            f"(largest relative residual {best[0]:.2e}); the load may exceed what the DGs can deliver "
            f"through their couplings and the lines",
            scenario=scenario.name,
        )

    def _pf_result(self, net, lay, F, u, norm) -> dict[str, Any]:
        N, K, B = net.N, net.K, net.B
        r, _, P, Q, P_g, Q_g = (np.array(a).ravel() for a in F(u))
        E, phi, w_e = u[:N], u[N:2 * N], float(u[2 * N])
        o = 2 * N + 1
        v = u[o:o + K] + 1j * np.concatenate([[0.0], u[o + K:o + 2 * K - 1]])
        o += 2 * K - 1
        i = u[o:o + B] + 1j * u[o + B:o + 2 * B]
        return {"net": net, "E": E, "phi": phi, "w_e": w_e, "v": v, "i": i, "P": P, "Q": Q,
                "residual": norm, "u": u, "P_gfl": P_g, "Q_gfl": Q_g}

    def operating_point(self, scenario) -> OperatingPoint:
        pf = self.power_flow(scenario)
        net: Network = pf["net"]
        v, i, w_e, p = pf["v"], pf["i"], pf["w_e"], net.p
        ls = net.load_scale            # a load's impedance is Z/ls (no current at ls = 0)
        c = np.array([1.0] * net.N + [(1.0 / (ls * b.share) if ls > 0 else 0.0) if b.kind == "load" else 1.0
                                      for b in net.branches])
        R = np.concatenate([net.R_c, [b.R for b in net.branches]]) * c
        X = self._w_react(w_e, net) * net.L_all * c
        S_branch = p * (R + 1j * X) * np.abs(i) ** 2      # power absorbed by each branch impedance
        kinds = ["coupling"] * net.N + [b.kind for b in net.branches]
        S_load = sum(S for S, k in zip(S_branch, kinds, strict=True) if k == "load")
        if net.injections:              # non-impedance load parts at their node voltage
            from ..loadmodel import nonimpedance_power

            for k, t in net.injections:
                P_k, Q_k = nonimpedance_power(t.kind, t.Pn, t.Qn, t.a, t.b, abs(v[k]) / net.V_n)
                S_load = S_load + ls * complex(P_k, Q_k)
        S_shunt = sum(S for S, k in zip(S_branch, kinds, strict=True) if k == "shunt")
        loss_c = sum(S for S, k in zip(S_branch, kinds, strict=True) if k == "coupling")
        loss_l = sum(S for S, k in zip(S_branch, kinds, strict=True) if k == "line")
        node_v = [{"name": name, "V": float(abs(v[k])), "angle": float(np.angle(v[k]))}
                  for k, name in enumerate(net.nodes)]
        theta = np.arctan2(self._w_react(w_e, net) * net.L_c, net.R_c)
        ang_node = np.angle(v[list(net.unit_node)])
        delta = theta + ang_node - pf["phi"]
        warnings: list[str] = []
        shunts = []
        P_load = float(np.real(S_load))
        for b, br in enumerate(net.branches, start=net.N):
            if br.kind == "shunt":
                P_sh = float(np.real(S_branch[b]))
                share = P_sh / P_load if P_load > 0 else math.nan
                shunts.append({"node": net.nodes[br.frm], "R": br.R, "P": P_sh, "share_of_load": share})
        if shunts:
            names = ", ".join(s["node"] for s in shunts)
            P_shunt = float(np.real(S_shunt))
            # with no load (or a scenario at load_scale 0) there is no load power to compare with
            drawn = (f"{P_shunt / P_load:.2e} of the load power" if P_load > 0
                     else f"{P_shunt:.4g} W (there is no load power to compare with)")
            warnings.append(
                f"shunt resistance {shunts[0]['R']:.4g} ohm added at node(s) {names} (every branch there is "
                f"inductive); it draws {drawn}"
            )
        extra = {
            "reference_node": net.nodes[0],
            "nominal_voltage": net.V_n,
            "nodes": node_v,
            "branches": _branch_flows(net, v, i, S_branch, kinds),
            "coupling_angles": [
                {"name": u, "node": net.nodes[k], "theta": float(theta[j]),
                 "E_angle_to_node": float(pf["phi"][j] - ang_node[j]), "E_angle": float(pf["phi"][j])}
                for j, (u, k) in enumerate(zip(net.names, net.unit_node, strict=True))
            ],
            "losses": {"P_couplings": float(np.real(loss_c)), "Q_couplings": float(np.imag(loss_c)),
                       "P_lines": float(np.real(loss_l)), "Q_lines": float(np.imag(loss_l))},
            "shunts": shunts,
            "power_measured_at": self.power_at,
        }
        if net.merged:
            extra["merged_nodes"] = dict(net.merged)
        if net.gfls:
            from .gfl import operating_rows

            extra["gfls"] = operating_rows(net, pf)
        return NetworkOperatingPoint(
            scenario=net.scenario, method="power-flow", names=net.names, w_e=w_e, V_L=float(abs(v[0])),
            P=pf["P"], Q=pf["Q"], E=pf["E"],
            E_droop=net.E_s + (0.0 if net.dE_s is None else net.dE_s) - net.n * pf["Q"], delta=delta,
            P_L=P_load, Q_L=float(np.imag(S_load)), residual=pf["residual"], warnings=tuple(warnings),
            extra=extra, power_flow=pf,
        )

    # -- the state matrix ---------------------------------------------------------------------
    def state_names(self, net: Network, lay: Layout) -> list[str]:
        names = [f"{d}.E" for d in net.names] + [f"{d}.phi" for d in net.names] + [f"{d}.w" for d in net.names]
        bn = net.branch_names
        from .gfl import state_names as gfl_names

        return (names + [f"{bn[b]}.i_d" for b in lay.dyn] + [f"{bn[b]}.i_q" for b in lay.dyn]
                + [f"load.{t.name}.V_m" for _, t in net.injections][:lay.ninj] + gfl_names(net.gfls))

    def null_vector(self, lay: Layout, i: np.ndarray) -> np.ndarray:
        """``A·v = 0``: every angle +1 and every current state rotated, ``δi = j·i_e``."""
        v = np.zeros(lay.nx)
        N = lay.N
        v[N:2 * N] = 1.0
        d = list(lay.dyn)
        nd = len(d)
        v[3 * N:3 * N + nd] = -i[d].imag
        v[3 * N + nd:3 * N + 2 * nd] = i[d].real
        if lay.G:
            from .gfl import null_entries

            v[lay.nx - 3 * lay.G:] = null_entries(lay.G)
        return v

    def _equilibrium_xz(self, pf: dict, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        v, i, net = pf["v"], pf["i"], pf["net"]
        d, a = list(lay.dyn), list(lay.alg)
        x = np.concatenate([pf["E"], pf["phi"], np.full(net.N, pf["w_e"]), i[d].real, i[d].imag,
                            [abs(v[k]) for k, _ in net.injections][:lay.ninj]])
        if lay.G:
            from .gfl import equilibrium_states

            x = np.concatenate([x, np.array(equilibrium_states(net.gfls, v.real, v.imag, pf["w_e"], net.w_n)).ravel()])
        z = np.concatenate([v.real, v.imag, i[a].real, i[a].imag])
        return x, z

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        """``A = f_x − f_z·g_z⁻¹·g_x`` at the power-flow point, every block by CasADi AD."""
        pf = op.power_flow
        net = pf["net"]
        lay = layout(net, self.dynamic)
        F = self._lin_functions(net, self.dynamic)
        x, z = self._equilibrium_xz(pf, lay)
        _, _, fx, fz, gx, gz = (np.array(a) for a in F(x, z, pf["w_e"]))
        A = fx - fz @ np.linalg.solve(gz, gx) if lay.nz else fx
        return StateMatrix.with_structural_zero(A, self.state_names(net, lay),
                                                self.null_vector(lay, pf["i"]), ref=net.N)

    # -- design and simulation interfaces -----------------------------------------------------
    def modal(self, sm: StateMatrix, participation: bool = True):
        """Dense modal analysis of ``sm`` (:func:`lvmg_design.modal.analyse`)."""
        from ..modal import analyse

        return analyse(sm, participation)

    def symbolic(self, scenario, params: dict) -> SymbolicLinearisation:
        """Equilibrium as residual and the reduced state matrix as CasADi expressions.

        ``params``: ``"Z"``, ``"theta"``, ``"m"``, ``"n"`` per unit (CommonBus order); a
        coupling ``Z∠θ`` is ``R = Z·cos θ``, ``L = Z·sin θ/w_n`` (its spec form). The unknowns are
        the power-flow unknowns; ``A_r`` is the reduced AD Jacobian (symbolic Kron reduction by
        ``ca.solve``: meant for the small systems of a design). ``inequalities``: every DG and
        node voltage above half the nominal voltage (the high-voltage power-flow solution).
        """
        import casadi as ca

        net = self.network(scenario)
        lay_pf = layout(net, dynamic=False)
        lay = layout(net, self.dynamic)
        N = net.N

        def col(v):
            return v if isinstance(v, ca.SX | ca.MX) else ca.DM(np.broadcast_to(np.asarray(v, float), (N,)).copy())

        # a key left out keeps the spec's value (the agreed interface, as SimplifiedModel.symbolic)
        spec_values = {"Z": np.hypot(net.R_c, net.w_n * net.L_c), "theta": np.arctan2(net.w_n * net.L_c, net.R_c),
                       "m": net.m, "n": net.n}
        Z, th, m, n = (col(params.get(k, spec_values[k])) for k in ("Z", "theta", "m", "n"))
        R_c, L_c = Z * ca.cos(th), Z * ca.sin(th) / net.w_n
        kw = {"R_c": R_c, "L_c": L_c, "m": m, "n": n, "power_at": self.power_at}
        if "dw_s" in params or "dE_s" in params:    # secondary control: symbolic set-point offsets
            from dataclasses import replace

            net = replace(net, dw_s=None, dE_s=None)
            kw["w_s"] = net.w_s + col(params.get("dw_s", 0.0))
            kw["E_s"] = net.E_s + col(params.get("dE_s", 0.0))
        u = ca.SX.sym("u", lay_pf.nu)
        E, phi, w_e, v_re, v_im, i_re, i_im = split_u(u, lay_pf)
        residual, eqs = self.power_flow_residual(net, u, **kw)
        I_ref, V_ref = scales(net)
        # state matrix: DAE of the fidelity in its own symbols, evaluated at x(u), z(u)
        xs, zs, ws = ca.SX.sym("x", lay.nx), ca.SX.sym("z", lay.nz), ca.SX.sym("w")
        x_dg_s, vr, vi, ir, ii = unpack_xz(xs, zs, lay)
        eqs_s = network_equations(net, x_dg_s, vr, vi, ir, ii, ws, w_react=self._w_react(ws, net, x_dg_s),
                                  v_meas=lag_states(xs, lay), x_gfl=gfl_states(xs, lay), **kw)
        f, g = dae(eqs_s, lay, I_ref, V_ref)
        fx, fz, gx, gz = ca.jacobian(f, xs), ca.jacobian(f, zs), ca.jacobian(g, xs), ca.jacobian(g, zs)
        A_s = fx - ca.mtimes(fz, ca.solve(gz, gx)) if lay.nz else fx
        x_u, z_u = xz_of(E, phi, w_e * ca.DM.ones(N), v_re, v_im, i_re, i_im, lay, net)
        A = ca.substitute([A_s], [ca.vertcat(xs, zs, ws)], [ca.vertcat(x_u, z_u, w_e)])[0]
        # null vector (angles and rotated currents) and the reduction of linear.py, symbolically
        d = list(lay.dyn)
        vnull = ca.vertcat(ca.DM.zeros(N), ca.DM.ones(N), ca.DM.zeros(N),
                           -i_im[d] if d else ca.SX(0, 1), i_re[d] if d else ca.SX(0, 1), ca.DM.zeros(lay.ninj))
        if lay.G:
            from .gfl import null_entries

            vnull = ca.vertcat(vnull, ca.DM(null_entries(lay.G)))
        A_r = reduce(A, vnull, N, CA)                          # reference: the first angle (v_N = 1)
        V_min = 0.5 * net.V_n
        ineq = ca.vertcat(E - V_min, v_re**2 + v_im**2 - V_min**2)
        guess = self._guess_u(net, scenario)
        # the operating limits' quantities (lvmg_design.oplimits.nlp_rows): node magnitudes, load power
        outputs = {"w_e": w_e, "E": E, "P": eqs["P"], "Q": eqs["Q"], "V_nodes": ca.sqrt(v_re**2 + v_im**2),
                   "P_L": load_power(net, i_re**2 + i_im**2)}
        return SymbolicLinearisation(
            unknowns=u, residual=residual, guess=np.asarray(guess, float), A_r=A_r, inequalities=ineq,
            outputs=outputs,
        )

    def _guess_u(self, net: Network, scenario) -> np.ndarray:
        """The spec's own power flow; where it has none, the linear network fed by the analytic guess."""
        try:
            return self.power_flow(scenario)["u"]
        except InfeasibleOperatingPoint:
            lay = layout(net, False)
            E0, phi0, w0 = next(iter(self._guesses(net, lay, scenario)))
            z = self._network_solution(net, E0, phi0, w0)
            K = net.K
            return np.concatenate([E0, phi0, [w0], z[:K], z[K + 1:2 * K], z[2 * K:]])

    def parameter_names(self, net: Network) -> tuple[str, ...]:
        """The parameters of :meth:`nonlinear` (names of :mod:`lvmg_design.dynamics`).

        Every load and line branch and every unit; shunts are fixed (they are part of the model).
        """
        names = ["load_scale", "E_s", "w_s"]
        names += [f"load.{b.name}.{k}" for b in net.branches if b.kind == "load" for k in ("R", "L")]
        names += [f"line.{b.name}.{k}" for b in net.branches if b.kind == "line" for k in ("R", "L")]
        names += [f"{u}.{k}" for k in ("R", "L", "m", "n", "w_f", "online") for u in net.names]
        names += [f"load.{t.name}.{k}" for _, t in net.injections for k in ("Pn", "Qn")]
        names += [f"{g.name}.{k}" for k in ("P", "Q", "online") for g in net.gfls]
        return tuple(names)

    def injection_parameters(self, net: Network, pv: dict) -> list | None:
        """``(Pn, Qn, a, b)`` of every injection with its powers from the parameter symbols ``pv``."""
        if not net.injections:
            return None
        return [(pv[f"load.{t.name}.Pn"], pv[f"load.{t.name}.Qn"], t.a, t.b) for _, t in net.injections]

    def nonlinear(self, scenario):
        """The ODE ``dx/dt = f(x, p)`` of this fidelity, algebraic network eliminated exactly.

        The same :func:`network_equations` as :meth:`linearise` and :meth:`power_flow`, with every
        parameter of :meth:`parameter_names` symbolic. ``g`` (KCL and the algebraic branch
        equations) is affine in the algebraic variables ``z`` with ``g_z`` independent of ``x``,
        so ``z = −g_z⁻¹·g(x, 0, p)`` exactly (a sparse linear solve inside the MX graph). The frame
        rotates at the equilibrium ``ω_e``; ``x0`` is the power flow of ``scenario`` in the
        states of the fidelity, so ``f(x0, p0) = 0`` and ``∂f/∂x`` at ``x0`` is the state matrix
        of :meth:`linearise`. Which branch currents are states is fixed by the spec (an
        inductance that is 0 there stays a static branch when an event changes it).

        Returns
        -------
        lvmg_design.dynamics.NonlinearModel
            Outputs ``P``, ``Q`` measured where the droop measures (``power_at``, the DG terminal
            by default), ``V`` the magnitude at every node of the network (merged nodes once).
        """
        import casadi as ca

        from ..dynamics import NonlinearModel, parameter_vector

        op = self.operating_point(scenario)
        pf = op.power_flow
        net: Network = pf["net"]
        lay = layout(net, self.dynamic)
        N, w_e = net.N, pf["w_e"]
        params = self.parameter_names(net)
        xs, zs, ps = ca.SX.sym("x", lay.nx), ca.SX.sym("z", lay.nz), ca.SX.sym("p", len(params))
        pv = {name: ps[k] for k, name in enumerate(params)}

        def per_unit(kind):
            return ca.vertcat(*[pv[f"{u}.{kind}"] for u in net.names])

        def per_branch(kind):
            return ca.vertcat(*[pv[f"{b.kind}.{b.name}.{kind}"] if b.kind in ("load", "line")
                                else ca.SX(getattr(b, kind)) for b in net.branches])

        x_dg, vr, vi, ir, ii = unpack_xz(xs, zs, lay)
        online = per_unit("online")
        eq_args = dict(
            net=net, x_dg=x_dg, v_re=vr, v_im=vi, i_re=ir, i_im=ii, w_frame=w_e, R_c=per_unit("R"),
            L_c=per_unit("L"), m=per_unit("m"), n=per_unit("n"), w_f=per_unit("w_f"), online=online,
            R_b=per_branch("R") if net.branches else None, L_b=per_branch("L") if net.branches else None,
            load_scale=pv["load_scale"], E_s=pv["E_s"], w_s=pv["w_s"], power_at=self.power_at,
            w_react=self._w_react(w_e, net, x_dg, online), injections=self.injection_parameters(net, pv),
            v_meas=lag_states(xs, lay), x_gfl=gfl_states(xs, lay),
            gfl_params={k: ca.vertcat(*[pv[f"{g.name}.{k}"] for g in net.gfls]) for k in ("P", "Q", "online")}
            if net.gfls else None)
        eqs = network_equations(**eq_args)
        f, g = dae(eqs, lay, *scales(net))
        V = ca.sqrt(vr**2 + vi**2)
        Fs = ca.Function("fxz", [xs, zs, ps], [f, g, ca.jacobian(g, zs), eqs["P"], eqs["Q"], V])
        x, p = ca.MX.sym("x", lay.nx), ca.MX.sym("p", len(params))
        if net.injections and not lay.ninj:        # static KCL nonlinear in v: Newton from the linear network
            lin = network_equations(**dict(eq_args, injections_linear=True))
            _, g_lin = dae(lin, lay, *scales(net))
            Fl = ca.Function("g_lin", [xs, zs, ps], [g_lin, ca.jacobian(g_lin, zs)])
            g0, gz = Fl(x, ca.MX.zeros(lay.nz), p)
            z = _algebraic_root(g, xs, zs, ps, x, p, ca.solve(gz, -g0, "csparse"))
        else:
            _, g0, gz, _, _, _ = Fs(x, ca.MX.zeros(lay.nz), p)
            z = ca.solve(gz, -g0, "csparse") if lay.nz else ca.MX(0, 1)
        dxdt, _, _, P, Q, Vn = Fs(x, z, p)
        fun = ca.Function("f", [x, p], [dxdt], ["x", "p"], ["ode"])
        outputs = ca.Function("outputs", [x, p], [x[2 * N:3 * N], x[0:N], P, Q, Vn], ["x", "p"],
                              ["w", "E", "P", "Q", "V"])
        x0, _ = self._equilibrium_xz(pf, lay)
        notes = [f"{self.name}: lines, loads and couplings as built" + (
            ", every inductor current a state" if self.dynamic else ", phasor (quasi-static) network")]
        notes += [w for w in op.warnings if w.startswith("shunt")]
        return NonlinearModel(
            model=self.name, scenario=scenario.name, f=fun, outputs=outputs, x0=x0,
            p0=parameter_vector(self.spec, params, scenario.load_scale), states=tuple(self.state_names(net, lay)),
            params=params, units=net.names, nodes=net.nodes, w_e=float(w_e), notes=tuple(notes),
        )


def _algebraic_root(g, xs, zs, ps, x, p, z_guess):
    """``z(x, p)`` with ``g(x, z, p) = 0`` by Newton inside the graph (CasADi rootfinder).

    network-static with non-impedance loads: KCL is nonlinear in the node voltages; the linear
    solve of the same network with those loads at their nominal admittance (``z_guess``) is the
    start. Derivatives follow from the implicit-function theorem, so ``∂f/∂x`` is the Kron-reduced
    state matrix.
    """
    import casadi as ca

    rf = ca.rootfinder("algebraic", "newton", ca.Function("g", [zs, ca.vertcat(xs, ps)], [g]),
                       {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False})
    return rf(z_guess, ca.vertcat(x, p))


def _branch_flows(net: Network, v: np.ndarray, i: np.ndarray, S_branch: np.ndarray, kinds: list[str]) -> list[dict]:
    """Power into each branch at its sending end and out at its receiving end, current, losses.

    A branch current flows from ``frm`` to ``to`` (:meth:`Network.incidence`); a coupling's
    sending end is its DG's terminal (``S = p·E·conj(i)``, ``E`` behind the coupling), a load's
    and a shunt's receiving end is ground. ``S_branch`` is ``p·Z·|i|²``, the power the branch
    impedance absorbs: the loss of a coupling or line (``P_loss``, ``Q_loss``; ``None`` for a load
    or shunt, whose absorbed power is its consumption ``P_from``).
    """
    p = net.p
    rows = []
    for b, name in enumerate(net.branch_names):
        if b < net.N:
            k = net.unit_node[b]
            S_to = p * v[k] * np.conj(i[b])
            S_from = S_to + S_branch[b]
            frm, to = net.names[b], net.nodes[k]
        else:
            br = net.branches[b - net.N]
            S_from = p * v[br.frm] * np.conj(i[b])
            S_to = S_from - S_branch[b]
            frm, to = net.nodes[br.frm], (net.nodes[br.to] if br.to != GROUND else "ground")
        rows.append({"name": name.removeprefix("coupling.") if b < net.N else name, "kind": kinds[b],
                     "from": frm, "to": to, "I": float(abs(i[b])),
                     "P_from": float(S_from.real), "Q_from": float(S_from.imag),
                     "P_to": float(S_to.real), "Q_to": float(S_to.imag),
                     "P_loss": float(S_branch[b].real) if kinds[b] in ("coupling", "line") else None,
                     "Q_loss": float(S_branch[b].imag) if kinds[b] in ("coupling", "line") else None})
    return rows


def _newton(F, u: np.ndarray, tol: float, max_iter: int) -> tuple[np.ndarray, float]:
    """Damped Newton on ``r(u) = 0`` with the exact CasADi Jacobian (``F(u) -> (r, J)``)."""
    return damped_newton(lambda v: F(v)[0], lambda v: F(v)[1], u, tol, max_iter)
