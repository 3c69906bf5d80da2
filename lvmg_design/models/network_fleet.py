"""Class fleets in the network models: exact class aggregation of network-static and network-dynamic.

A spec DG with ``count: k`` is a class of ``k`` identical units at one node. At the power flow
the ``k`` copies carry identical solutions (the equations are symmetric in them), and the
linearised network model splits exactly into two invariant parts:

(a) **Common mode** (every copy equal). The ``k`` couplings in parallel carry ``k·i`` into the
    node and the droops see ``k`` equal powers: the class is exactly ONE unit with coupling
    ``R/k``, ``L/k`` and droops ``m/k``, ``n/k`` (same ``w_f``). With ``I = k·i`` and the class
    power ``k·P``: ``(L/k)·dI/dt = k·(L/k)·di/dt`` is ``e − v − (R/k)·I`` and ``(m/k)·(k·P) = m·P``
    (a similarity transform of the states ``i -> k·i``). So the aggregated network is the spec's
    network with one unit per class (:func:`class_network`). network-static takes its reactances
    at the mean DG frequency ``Σ o_i·ω_i / Σ o_i`` (:meth:`NetworkModel._w_react`); in the
    aggregated network that mean counts every class ``k`` times.
(b) **Differential modes** (copies summing to zero). Kirchhoff's law at the node sees only the sum
    of the coupling currents, so the node voltage (and every other network quantity) does not
    move, nor does the mean DG frequency: each such mode is ONE unit (its own ``R``, ``L``, ``m``,
    ``n``) against a fixed node voltage (the equilibrium's), with the frame and the reactances at
    ``ω_e``. Its state matrix ``A_d = f_x − f_z·g_z⁻¹·g_x`` (network-dynamic: states ``E, φ, ω,
    i_d, i_q``; network-static: the coupling current algebraic) comes from the same
    :func:`lvmg_design.models.network.network_equations`, with the node voltage passed as
    constants; its eigenvalues have multiplicity ``k − 1``.

The coupled model's ``3C + 2·(inductive branches)`` eigenvalues (structural zero removed) and
the differential ones together are every eigenvalue of the expanded fleet, exactly (tested
against the expanded model's dense eigenvalues, ``tests/test_network_fleet.py``), at the cost of
a C-unit network. The equilibrium is reported per unit (``P``, ``Q`` of one unit of the class);
the network tables stay true for the whole fleet: a class's coupling branch carries the current
and power of its ``k`` units together (``units`` in its row says how many).

:func:`lvmg_design.models.build_model` returns :class:`NetworkFleetModel` for a network fidelity
when a DG has ``count > 1``; ``nonlinear`` (``simulate``) stays the expanded model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..linear import StateMatrix
from ..modal import ModalResult, Mode
from ..results import FleetScenarioResult
from ..spec import Spec
from .kernel import layout, split_u
from .network import (
    DEFAULT_SHUNT_SHARE,
    Network,
    NetworkModel,
    network_equations,
)
from .simplified import CommonBus, analytic_equilibrium, initial_guess


def applies(spec: Spec, model: str) -> bool:
    """The class-aggregated network model serves a network fidelity when a DG has ``count > 1``."""
    return (model in ("network-static", "network-dynamic")
            and any(u.count > 1 for u in [*spec.dgs, *spec.gfls])
            and all(ld.is_impedance for ld in spec.loads))   # voltage-dependent loads: the per-unit model


def class_network(spec: Spec, load_scale: float = 1.0, scenario: str = "nominal",
                  shunt_share: float = DEFAULT_SHUNT_SHARE) -> tuple[Network, np.ndarray]:
    """The spec's network with one unit per class: coupling ``R/k``, ``L/k``, droops ``m/k``, ``n/k``.

    Built by :meth:`Network.from_spec` on the spec with every count 1 (so lines, loads, merged
    nodes and shunts are the expanded network's: the shunt rule looks at which couplings are
    resistive and at the smallest coupling impedance, both unchanged by the classes), then the
    class parameters divided by the counts. Returns ``(network, counts)``.
    """
    single = spec.model_copy(update={"dgs": [d.model_copy(update={"count": 1}) for d in spec.dgs],
                                     "gfls": [g.model_copy(update={"count": 1}) for g in spec.gfls]})
    net = Network.from_spec(single, load_scale, scenario, shunt_share)
    k = np.array([d.count for d in spec.dgs], dtype=float)
    from .gfl import as_class

    # a GFL class in common mode: one unit injecting count times the current (its PLL sees the node)
    gfls = tuple(as_class(u, g.count) for u, g in zip(net.gfls, spec.gfls, strict=True))
    return replace(net, R_c=net.R_c / k, L_c=net.L_c / k, m=net.m / k, n=net.n / k, gfls=gfls), k


# -- the differential block of one unit ----------------------------------------------------------

#: per-unit parameters of the differential block, in this order
DIFF_PARAMS = ("R", "L", "m", "n", "w_f", "v_re", "v_im", "w_e")


def _unit_template(net: Network) -> Network:
    """A one-unit, one-node network (no branches) with the system constants of ``net``."""
    return replace(net, names=("unit",), unit_node=(0,), R_c=np.ones(1), L_c=np.ones(1), m=np.ones(1),
                   n=np.ones(1), w_f=np.ones(1), nodes=("node",), branches=(), merged={}, gfls=())


def differential_dae(net: Network, x, par, *, current_state: bool, power_at: str, reactance_at: str):
    """``(f, g, z)`` of one unit against a fixed node voltage, from :func:`network_equations`.

    ``x = [E, φ, ω]`` (plus ``[i_re, i_im]`` of the coupling when ``current_state``); the coupling
    current is otherwise the algebraic ``z``. ``par``: :data:`DIFF_PARAMS` (CasADi). The frame
    rotates at ``ω_e`` and the reactances are taken at ``ω_e`` (``w_n`` for ``reactance_at="w_n"``):
    a differential mode moves neither the node voltage nor the mean DG frequency.
    """
    import casadi as ca

    R, L, m, n, w_f, v_re, v_im, w_e = (par[k] for k in range(len(DIFF_PARAMS)))
    one = _unit_template(net)
    z = ca.SX.sym("z_diff", 0 if current_state else 2)
    i_re, i_im = (x[3], x[4]) if current_state else (z[0], z[1])
    w_react = net.w_n if reactance_at == "w_n" else w_e
    eqs = network_equations(one, x[0:3], v_re, v_im, i_re, i_im, w_e, R_c=R, L_c=L, m=m, n=n, w_f=w_f,
                            power_at=power_at, w_react=w_react)
    if current_state:
        f = ca.vertcat(eqs["f_dg"], eqs["drop_re"] / L, eqs["drop_im"] / L)
        g = ca.SX(0, 1)
    else:
        f = eqs["f_dg"]
        g = ca.vertcat(eqs["drop_re"], eqs["drop_im"]) / net.V_n
    return f, g, z


def differential_matrix_expr(f, g, x, z):
    """``A_d = f_x − f_z·g_z⁻¹·g_x`` (CasADi expressions, the coupling current eliminated when algebraic)."""
    import casadi as ca

    fx = ca.jacobian(f, x)
    if z.numel() == 0:
        return fx
    return fx - ca.mtimes(ca.jacobian(f, z), ca.solve(ca.jacobian(g, z), ca.jacobian(g, x)))


def differential_block_expr(net: Network, c: int, count: float, pf_unknowns, class_params, *, dynamic: bool,
                            power_at: str, reactance_at: str):
    """``(A_d, states)``: class ``c``'s differential block as a CasADi expression of the class power flow.

    ``pf_unknowns``: ``(E, φ, ω_e, v_re, v_im, i_re, i_im)`` of the class network
    (:func:`lvmg_design.models.kernel.split_u`); ``class_params``: the class network's
    ``(Z/k, θ, m/k, n/k)`` of class ``c`` (numbers or expressions of the design variables). The
    block is ONE unit (coupling ``k·Z/k``, droops ``k·m/k``, ``k·n/k``, current ``i/k``) against the
    fixed node voltage, :func:`differential_dae` and :func:`differential_matrix_expr` substituted at
    these values: the one definition of the design NLP (:meth:`NetworkFleetModel.symbolic`) and of the
    modal evaluator (:mod:`lvmg_design.design.modal.evaluator`).
    """
    import casadi as ca

    E, phi, w_e, v_re, v_im, i_re, i_im = pf_unknowns
    Zk, th, mk, nk = class_params
    R = Zk * count * ca.cos(th)
    L = Zk * count * ca.sin(th) / net.w_n
    node = net.unit_node[c]
    current_state = dynamic and float(net.L_c[c]) > 0
    xs = ca.SX.sym("xd", 5 if current_state else 3)
    ps = ca.SX.sym("pd", len(DIFF_PARAMS))
    f, g, z = differential_dae(net, xs, ps, current_state=current_state, power_at=power_at,
                               reactance_at=reactance_at)
    A_s = differential_matrix_expr(f, g, xs, z)
    i_u = (i_re[c] / count, i_im[c] / count)
    x_val = ca.vertcat(E[c], phi[c], w_e, *(i_u if current_state else ()))
    z_val = ca.vertcat(*i_u) if not current_state else ca.SX(0, 1)
    p_val = ca.vertcat(R, L, mk * count, nk * count, float(net.w_f[c]), v_re[node], v_im[node], w_e)
    A_d = ca.substitute([A_s], [ca.vertcat(xs, z, ps)], [ca.vertcat(x_val, z_val, p_val)])[0]
    name = net.names[c]
    states = [f"{name}.{x}" for x in ("E", "phi", "w")]
    states += [f"coupling.{name}.i_d", f"coupling.{name}.i_q"] if current_state else []
    return A_d, tuple(states)


@dataclass(frozen=True)
class DifferentialBlock:
    """One class's differential modes: ``A`` of one unit against its fixed node, multiplicity ``count − 1``."""

    name: str
    A: np.ndarray
    states: tuple[str, ...]
    count: int


@dataclass(frozen=True)
class NetworkFleetStateMatrix(StateMatrix):
    """The coupled class network (``A``, ``A_r``) plus the differential block of every class (count > 1)."""

    counts: np.ndarray = field(default_factory=lambda: np.ones(0))
    differential: tuple[DifferentialBlock, ...] = ()

    def mode_droop_share(self, mode: Mode) -> float:
        """Droop share of ``mode`` (:func:`lvmg_design.constraints.mode_droop_share`) in the block it is a mode of.

        The block whose eigenvalue is nearest (relative); the coupled ``A_r`` on a tie.
        """
        from ..constraints import is_droop_state, mode_droop_share

        lam = complex(mode.eigenvalue)
        eigs = self.__dict__.get("_eigs")
        if eigs is None:                      # eigenvalues of every block, once per state matrix
            eigs = [np.linalg.eigvals(self.A_r)] + [np.linalg.eigvals(blk.A) for blk in self.differential]
            object.__setattr__(self, "_eigs", eigs)
        best = (_distance(eigs[0], lam), np.asarray(self.A_r), self.reduced_states)
        for blk, e in zip(self.differential, eigs[1:], strict=True):
            d = _distance(e, lam)
            if d < best[0]:
                best = (d, blk.A, blk.states)
        _d, A, states = best
        return mode_droop_share(A, lam, np.array([is_droop_state(s) for s in states]))


def _distance(eigs: np.ndarray, lam: complex) -> float:
    return float(np.min(np.abs(eigs - lam)) / max(abs(lam), 1.0)) if eigs.size else np.inf


# -- the model -------------------------------------------------------------------------------------


class NetworkFleetModel(NetworkModel):
    """``network-static`` / ``network-dynamic`` of a fleet with classes, exactly aggregated (module docstring).

    The Model protocol of :class:`NetworkModel`; ``operating_point`` has one entry per class with
    per-unit ``P``, ``Q``, ``E``, ``delta``; ``linearise`` returns a :class:`NetworkFleetStateMatrix`;
    ``modal`` the coupled modes plus the differential modes with multiplicity ``count − 1``;
    ``symbolic`` the coupled class network and the differential blocks for the design NLP (one
    parameter set per class); ``nonlinear`` the expanded fleet's ODE (``simulate``).
    """

    result_type = FleetScenarioResult

    def __init__(self, spec: Spec, dynamic: bool, power_at: str = "terminal", reactance_at: str = "w_e",
                 shunt_share: float = DEFAULT_SHUNT_SHARE):
        super().__init__(spec, dynamic, power_at, reactance_at, shunt_share)
        self.counts = np.array([d.count for d in spec.dgs], dtype=float)
        self.first = np.concatenate([[0], np.cumsum(self.counts[:-1])]).astype(int)   # first unit of a class
        self.units = NetworkModel(spec, dynamic, power_at, reactance_at, shunt_share)     # the expanded fleet

    # -- building blocks ------------------------------------------------------------------------
    def network(self, scenario) -> Network:
        return class_network(self.spec, scenario.load_scale, scenario.name, self.shunt_share)[0]

    def _w_react(self, w_frame, net: Network, x_dg=None, online=None):
        """As :meth:`NetworkModel._w_react`, with the mean DG frequency count-weighted (``Σ o·k·ω / Σ o·k``)."""
        if self.reactance_at == "w_n":
            return net.w_n
        if self.dynamic or x_dg is None:
            return w_frame
        import casadi as ca

        N = net.N
        k = ca.DM(self.counts)
        o = k if online is None else online * k
        return ca.dot(o, x_dg[2 * N:3 * N]) / ca.sum1(o)

    def _guesses(self, net: Network, lay, scenario):
        """The expanded model's start points (:meth:`NetworkModel._guesses`), one unit per class."""
        bus = CommonBus.from_spec(self.spec, scenario.load_scale, scenario.name)
        with np.errstate(invalid="ignore"):
            g0 = initial_guess(bus)
            eq = analytic_equilibrium(bus)
        Nu, f = bus.N, self.first
        E0 = np.where(np.isfinite(g0[:Nu]), g0[:Nu], net.E_s)[f]
        phi0 = np.where(np.isfinite(g0[Nu:2 * Nu]), g0[Nu:2 * Nu], 0.0)[f]
        w0 = float(g0[2 * Nu + 1]) if np.isfinite(g0[2 * Nu + 1]) else net.w_s
        yield E0, phi0, w0
        yield np.full(net.N, net.E_s), np.zeros(net.N), float(np.mean(eq["w_e"]))

    def unit_counts(self, op=None) -> np.ndarray:
        """Units per entry of the operating point (the class counts)."""
        return self.counts

    # -- the protocol ---------------------------------------------------------------------------
    def operating_point(self, scenario):
        """The class power flow; ``P``, ``Q`` per unit of each class, the network tables for the whole fleet."""
        op = super().operating_point(scenario)
        k = self.counts
        extra = dict(op.extra)
        rows = []
        for b, row in enumerate(extra.get("branches", [])):
            row = dict(row)
            if row["kind"] == "coupling":
                row["units"] = int(k[b])
                row["I_unit"] = row["I"] / k[b]
            rows.append(row)
        extra["branches"] = rows
        extra["classes"] = ("a class's coupling branch carries its count units together (current, power and "
                            "losses of all of them; I_unit is one unit's current); P and Q are per unit")
        return replace(op, P=op.P / k, Q=op.Q / k, extra=extra)

    def _differential_function(self, net: Network, current_state: bool):
        key = f"diff:{current_state}"
        if key not in self._cache:
            import casadi as ca

            x = ca.SX.sym("x", 5 if current_state else 3)
            par = ca.SX.sym("par", len(DIFF_PARAMS))
            f, g, z = differential_dae(net, x, par, current_state=current_state, power_at=self.power_at,
                                       reactance_at=self.reactance_at)
            A = differential_matrix_expr(f, g, x, z)
            F = ca.Function("A_diff", [x, z, par], [A, f, g])
            self._cache[key] = F
        return self._cache[key]

    def differential_blocks(self, pf: dict) -> tuple[DifferentialBlock, ...]:
        """The differential block of every class with ``count > 1`` at the class power flow ``pf``."""
        net: Network = pf["net"]
        out = []
        for c, name in enumerate(net.names):
            k = int(self.counts[c])
            if k < 2:
                continue
            R, L = net.R_c[c] * k, net.L_c[c] * k                      # ONE unit of the class
            current_state = self.dynamic and L > 0
            F = self._differential_function(net, current_state)
            v = pf["v"][net.unit_node[c]]
            i_unit = pf["i"][c] / k
            x = [pf["E"][c], pf["phi"][c], pf["w_e"]] + ([i_unit.real, i_unit.imag] if current_state else [])
            z = [] if current_state else [i_unit.real, i_unit.imag]
            par = [R, L, net.m[c] * k, net.n[c] * k, net.w_f[c], v.real, v.imag, pf["w_e"]]
            A = np.array(F(x, z, par)[0], dtype=float)
            states = [f"{name}.E", f"{name}.phi", f"{name}.w"]
            states += [f"coupling.{name}.i_d", f"coupling.{name}.i_q"] if current_state else []
            out.append(DifferentialBlock(name=name, A=A, states=tuple(states), count=k))
        from .gfl import GFL_STATES, differential_matrix

        for u in net.gfls:            # a GFL class's differential modes: one PLL against its fixed node
            if u.count > 1:
                A = differential_matrix(u, complex(pf["v"][u.node]), pf["w_e"], p=net.p, V_n=net.V_n, w_n=net.w_n)
                out.append(DifferentialBlock(name=u.name, A=A, states=tuple(f"{u.name}.{s}" for s in GFL_STATES),
                                             count=u.count))
        return tuple(out)

    def linearise(self, op) -> NetworkFleetStateMatrix:
        """The coupled class network (:meth:`NetworkModel.linearise`) and the differential blocks."""
        sm = super().linearise(op)
        return NetworkFleetStateMatrix(A=sm.A, A_r=sm.A_r, states=sm.states, reduced_states=sm.reduced_states,
                                       null_vector=sm.null_vector, ref=sm.ref, counts=self.counts,
                                       differential=self.differential_blocks(op.power_flow))

    def modal(self, sm: NetworkFleetStateMatrix, participation: bool = True) -> ModalResult:
        """Coupled class modes (dense, :func:`lvmg_design.modal.analyse`) plus the differential modes."""
        from ..modal import analyse

        base = analyse(sm, participation)
        coupled = [m for m in base.eigenvalues if not m.structural]
        diff = []
        for blk in sm.differential:
            lam, vr = np.linalg.eig(blk.A)
            vl = np.linalg.inv(vr) if participation else None       # rows: left eigenvectors
            for j in range(lam.size):
                p: dict[str, float] = {}
                if participation:
                    w = np.abs(vl[j] * vr[:, j])
                    p = {s: float(x / w.sum()) for s, x in zip(blk.states, w, strict=True)}
                diff.append(Mode(complex(lam[j]), p, multiplicity=blk.count - 1))
        notes = ("exact class aggregation in the network model: the coupled network has one unit per class "
                 "(coupling Z/k, droops m/k, n/k); each class's differential modes are one unit against its "
                 "fixed node voltage (multiplicity count − 1)",)
        return ModalResult.from_modes([*coupled, *diff], sm.states, notes)

    def nonlinear(self, scenario):
        """The expanded fleet's nonlinear ODE (every unit a state set, for ``simulate``)."""
        return self.units.nonlinear(scenario)

    # -- the design NLP -------------------------------------------------------------------------
    def _class_params(self, params: dict) -> dict:
        """Per-unit ``params`` (CommonBus order, or one per class) -> the class network's ``Z/k, θ, m/k, n/k``."""
        import casadi as ca

        C = self.counts.size
        k = ca.DM(self.counts)
        out = {}
        for key, value in params.items():
            if isinstance(value, ca.SX | ca.MX | ca.DM):
                v = value * ca.DM.ones(C) if value.shape == (1, 1) else (
                    value if value.numel() == C else value[[int(i) for i in self.first]])
            else:
                arr = np.asarray(value, dtype=float).ravel()
                v = ca.DM(np.broadcast_to(arr if arr.size in (1, C) else arr[self.first], (C,)).copy())
            out[key] = v if key == "theta" else v / k
        return out

    def symbolic(self, scenario, params: dict):
        """The coupled class network and each class's differential block, CasADi, for the design NLP.

        ``params``: ``"Z"``, ``"theta"``, ``"m"``, ``"n"`` per unit (CommonBus order; the first unit
        of each class is taken, the design keeps a class identical) or per class. Returns a
        :class:`lvmg_design.linear.ClassLinearisation`: ``A_r`` of the class network
        (:meth:`NetworkModel.symbolic` with ``Z/k``, ``m/k``, ``n/k``) and ``differential``, the
        block of one unit against its node voltage at the same equilibrium unknowns. ``P``, ``Q``
        outputs are per unit.
        """
        import casadi as ca

        from ..linear import ClassLinearisation

        cp = self._class_params(params)
        sl = super().symbolic(scenario, cp)
        net = self.network(scenario)
        lay_pf = layout(net, dynamic=False)
        E, phi, w_e, v_re, v_im, i_re, i_im = split_u(sl.unknowns, lay_pf)
        C, k = net.N, self.counts
        spec_Z = np.hypot(net.R_c, net.w_n * net.L_c)
        spec_th = np.arctan2(net.w_n * net.L_c, net.R_c)
        Zk = cp.get("Z", ca.DM(spec_Z))
        th = cp.get("theta", ca.DM(spec_th))
        mk, nk = cp.get("m", ca.DM(net.m)), cp.get("n", ca.DM(net.n))
        diff, diff_states = [], []
        for c in range(C):
            if k[c] < 2:
                continue
            A_d, states = differential_block_expr(net, c, float(k[c]), (E, phi, w_e, v_re, v_im, i_re, i_im),
                                                  (Zk[c], th[c], mk[c], nk[c]), dynamic=self.dynamic,
                                                  power_at=self.power_at, reactance_at=self.reactance_at)
            diff.append((net.names[c], A_d))
            diff_states.append(states)
        from .gfl import GFL_STATES, differential_expr

        for u in net.gfls:
            if u.count > 1:
                diff.append((u.name, differential_expr(u, v_re[u.node], v_im[u.node], w_e, p=net.p, V_n=net.V_n,
                                                       w_n=net.w_n)))
                diff_states.append(tuple(f"{u.name}.{s}" for s in GFL_STATES))
        outputs = dict(sl.outputs)
        outputs["P"] = sl.outputs["P"] / ca.DM(k)
        outputs["Q"] = sl.outputs["Q"] / ca.DM(k)
        return ClassLinearisation(unknowns=sl.unknowns, residual=sl.residual, guess=sl.guess, A_r=sl.A_r,
                                  inequalities=sl.inequalities, outputs=outputs, method=sl.method,
                                  inequality_names=sl.inequality_names, differential=tuple(diff),
                                  differential_states=tuple(diff_states))


__all__ = ["DifferentialBlock", "NetworkFleetModel", "NetworkFleetStateMatrix", "applies", "class_network",
           "differential_block_expr"]
