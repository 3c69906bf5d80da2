"""Grid-following (PLL) units in the network fidelities: the equations, written once (docs/gfl.md).

A GFL unit at node ``k`` injects a current synchronised to the node voltage by a
synchronous-reference-frame PLL. In the dq frame of the network (rotating at ``ω_frame``, phasors
``re + j·im``, peak phase-to-neutral) with the PLL angle ``θ`` relative to that frame:

- (G1) node voltage in the PLL frame: ``v_d + j·v_q = v_k·e^{−jθ}``;
- (G2) PLL (Kaura & Blasko 1997; PowerSimulationsDynamics.jl ``KauraPLL`` without its voltage
  pre-filter): ``dθ/dt = ω_n + kp·v_q/V_n + ki·ε − ω_frame``, ``dε/dt = v_q/V_n``; the PLL frequency is
  ``ω_pll = ω_n + kp·v_q/V_n + ki·ε`` and its integral path ``ω_i = ω_n + ki·ε`` (the low-pass
  filtered frequency estimate the support droop uses);
- (G3) measured voltage: ``dV_m/dt = w_v·(v_d − V_m)`` (the low-pass filter of the voltage the
  current reference divides by; as the loads' ``V_m`` lag it keeps a constant-power injection fed
  through inductors well posed);
- (G4) outer power loop with the optional support droop:
  ``P_ref = P + (ω_n − ω_i)/m_s``, ``Q_ref = Q + (V_n − V_m)/n_s`` (no term where ``m_s``/``n_s`` is
  not given);
- (G5) current reference in the PLL frame: ``i_d = P_ref/(p·V_m)``, ``i_q = −Q_ref/(p·V_m)``, so that
  at ``v_q = 0``, ``V_m = v_d`` the unit delivers exactly ``P_ref + jQ_ref``;
- (G6) the current loop is ideal in network-static and network-dynamic (``i = (i_d + j·i_q)·e^{jθ}``
  injected into the node's Kirchhoff law); ``detailed`` (:mod:`lvmg_design.models.detailed`) adds the
  ``Lf`` filter current and the PI current loop.

The injected current depends on the states ``θ, ε, V_m`` only (never algebraically on the node
voltage), so the network stays affine in its algebraic variables (the exact elimination of
:meth:`lvmg_design.models.network.NetworkModel.nonlinear` holds). At an equilibrium ``v_q = 0``,
``θ = ∠v_k``, ``V_m = |v_k|``, ``ε = (ω_e − ω_n)/ki``: the unit is the injection
``conj(S_ref)·v_k/(p·|v_k|²)``, which is how the islanded droop power flow takes it
(:func:`equilibrium_states`). Every function takes CasADi expressions (numbers work too).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

#: the states of one GFL unit, in layout order (each block of G entries)
GFL_STATES = ("pll_theta", "pll_eps", "V_m")


@dataclass(frozen=True)
class GflUnit:
    """Numeric parameters of one GFL unit (or one class of ``count`` units on the class path).

    ``P``, ``Q`` (W, var), ``Dp = 1/m_s`` (W per rad/s), ``Dq = 1/n_s`` (var per V): already times the
    class count where the unit stands for a class (:func:`units_from_spec`).
    """

    name: str
    node: int
    P: float
    Q: float
    kp: float
    ki: float
    w_v: float
    Dp: float = 0.0
    Dq: float = 0.0
    count: int = 1
    # detailed model only
    Lf: float = 1.35e-3
    rLf: float = 0.1
    Cf: float | None = None
    kpc: float = 10.5
    kic: float = 16000.0


def units_from_spec(spec, node_of, classes: bool = False) -> tuple[GflUnit, ...]:
    """The GFL units of ``spec``: one per unit (``PV#1..PV#k`` for ``count = k``), or one per class.

    ``classes``: one unit per spec entry standing for its ``count`` units in common mode (powers and
    support gains times ``count``; the PLL sees the same node voltage, so its gains are unchanged).
    """
    out = []
    for g in spec.gfls:
        Dp = 0.0 if g.support is None or g.support.m is None else 1.0 / g.support.m
        Dq = 0.0 if g.support is None or g.support.n is None else 1.0 / g.support.n
        common = dict(node=node_of(g.node), kp=g.pll.kp, ki=g.pll.ki, w_v=g.voltage_filter_cutoff,
                      Lf=g.Lf, rLf=g.rLf, Cf=g.Cf, kpc=g.current.kp, kic=g.current.ki)
        if classes or g.count == 1:
            one = GflUnit(name=g.name, P=g.P, Q=g.Q, Dp=Dp, Dq=Dq, **common)
            out.append(as_class(one, g.count) if classes else one)
        else:
            out.extend(GflUnit(name=f"{g.name}#{j + 1}", P=g.P, Q=g.Q, Dp=Dp, Dq=Dq, **common)
                       for j in range(g.count))
    return tuple(out)


def as_class(unit: GflUnit, count: int) -> GflUnit:
    """ONE unit standing for ``count`` identical units in common mode: ``count`` times the current (powers and
    support gains times ``count``); its PLL sees the same node voltage, so the PLL gains are unchanged."""
    return replace(unit, P=count * unit.P, Q=count * unit.Q, Dp=count * unit.Dp, Dq=count * unit.Dq, count=count)


def state_names(units) -> list[str]:
    """``PV3.pll_theta`` (all units), ``PV3.pll_eps``, ``PV3.V_m``: the layout order."""
    return [f"{u.name}.{s}" for s in GFL_STATES for u in units]


def _col(values):
    import casadi as ca

    if isinstance(values, ca.SX | ca.MX | ca.DM):
        return values
    return ca.DM(np.asarray(values, dtype=float).reshape(-1, 1))


def equilibrium_states(units, v_re, v_im, w_e, w_n: float):
    """``[θ, ε, V_m]`` (3G) at an equilibrium with node voltages ``v`` and frequency ``ω_e``: (G1)-(G3) at rest."""
    import casadi as ca

    k = [u.node for u in units]
    vr, vi = ca.vertcat(*[v_re[j] for j in k]), ca.vertcat(*[v_im[j] for j in k])
    ki = _col([u.ki for u in units])
    return ca.vertcat(ca.atan2(vi, vr), (w_e - w_n) / ki, ca.sqrt(vr**2 + vi**2))


def equations(units, x_gfl, v_re, v_im, w_frame, *, K: int, p: float, V_n: float, w_n: float,
              P=None, Q=None, online=None, kp=None, ki=None, i_dq=None) -> dict:
    """(G1)-(G6) of every unit: state derivatives, the currents injected at each node, the powers.

    Parameters
    ----------
    units
        :class:`GflUnit` entries (G of them).
    x_gfl
        ``[θ_1..θ_G, ε_1..ε_G, V_m1..V_mG]``.
    v_re, v_im
        Node voltages (K each) in the frame rotating at ``w_frame``.
    P, Q, online, kp, ki
        Per unit overrides (CasADi expressions: the simulation's parameters, the design NLP); default
        the units' values.
    i_dq
        ``(i_d, i_q)``: the current the unit actually injects, in its PLL frame (``detailed``: the
        filter-inductor current); default the reference (G5), the ideal current source (G6).

    Returns
    -------
    dict
        ``f`` (3G), ``inj_re``, ``inj_im`` (K: current injected into each node), ``P``, ``Q`` (G: the
        power each unit delivers at its node), ``w_pll`` (G), ``i_ref`` (the reference (G5)),
        ``v_d``, ``v_q`` (G1).
    """
    import casadi as ca

    G = len(units)
    th, eps, V_m = x_gfl[0:G], x_gfl[G:2 * G], x_gfl[2 * G:3 * G]
    U = np.zeros((K, G))
    for j, u in enumerate(units):
        U[u.node, j] = 1.0
    U = ca.DM(U)
    vr, vi = ca.mtimes(U.T, v_re), ca.mtimes(U.T, v_im)
    c, s = ca.cos(th), ca.sin(th)
    v_d, v_q = c * vr + s * vi, -s * vr + c * vi                                      # (G1)
    kp = _col([u.kp for u in units]) if kp is None else kp
    ki = _col([u.ki for u in units]) if ki is None else ki
    P = _col([u.P for u in units]) if P is None else P
    Q = _col([u.Q for u in units]) if Q is None else Q
    online = ca.DM.ones(G) if online is None else online
    w_i = w_n + ki * eps
    w_pll = w_i + kp * v_q / V_n                                                      # (G2)
    P_ref = P + _col([u.Dp for u in units]) * (w_n - w_i)                             # (G4)
    Q_ref = Q + _col([u.Dq for u in units]) * (V_n - V_m)
    i_d_ref, i_q_ref = P_ref / (p * V_m), -Q_ref / (p * V_m)                          # (G5)
    i_d, i_q = (i_d_ref, i_q_ref) if i_dq is None else i_dq
    i_re, i_im = online * (c * i_d - s * i_q), online * (s * i_d + c * i_q)          # (G6)
    f = ca.vertcat(w_pll - w_frame, v_q / V_n, _col([u.w_v for u in units]) * (v_d - V_m))
    return {"f": f, "inj_re": ca.mtimes(U, i_re), "inj_im": ca.mtimes(U, i_im),
            "P": p * (vr * i_re + vi * i_im), "Q": p * (vi * i_re - vr * i_im), "w_pll": w_pll,
            "v_d": v_d, "v_q": v_q, "i_ref": (i_d_ref, i_q_ref)}


#: the current-loop states of one GFL unit in ``detailed`` (each block of G entries, PLL frame)
CURRENT_STATES = ("id", "iq", "gamma_d", "gamma_q")


def current_loop(units, x_cur, eqs: dict, w_n: float, *, kpc=None, kic=None):
    """(G7) The PI current loop and ``Lf`` filter of every unit (``detailed``), in its PLL frame.

    ``x_cur = [i_d, i_q, γ_d, γ_q]`` (4G): the filter-inductor current (injected into the node) and
    the PI integrators; ``eqs`` from :func:`equations` with ``i_dq`` these currents. The inverter
    voltage is the PI output with decoupling at ``ω_n`` and feed-forward of the measured node voltage
    (PowerSimulationsDynamics.jl ``CurrentModeControl`` with ``kffv = 1``; Pogaku 2007's current loop):
    ``v_i = v_dq + jω_n·L_f·i + kpc·(i* − i) + kic·γ``, ``dγ/dt = i* − i``, and the filter in the PLL
    frame (rotating at ``ω_pll``): ``L_f·di/dt = v_i − v_dq − (r_Lf + jω_pll·L_f)·i``. At rest
    ``i = i*`` and ``kic·γ = (r_Lf + j(ω_e − ω_n)·L_f)·i``.
    """
    G = len(units)
    i_d, i_q, g_d, g_q = (x_cur[k * G:(k + 1) * G] for k in range(4))
    Lf, rLf = _col([u.Lf for u in units]), _col([u.rLf for u in units])
    kpc = _col([u.kpc for u in units]) if kpc is None else kpc
    kic = _col([u.kic for u in units]) if kic is None else kic
    r_d, r_q = eqs["i_ref"]
    e_d, e_q = r_d - i_d, r_q - i_q
    w = eqs["w_pll"]
    # v_i − v_dq: the feed-forward cancels the node voltage
    u_d = -w_n * Lf * i_q + kpc * e_d + kic * g_d
    u_q = w_n * Lf * i_d + kpc * e_q + kic * g_q
    import casadi as ca

    return ca.vertcat((u_d - rLf * i_d + w * Lf * i_q) / Lf, (u_q - rLf * i_q - w * Lf * i_d) / Lf, e_d, e_q)


def current_equilibrium(units, eqs: dict, w_e, w_n: float):
    """``[i_d, i_q, γ_d, γ_q]`` at rest (:func:`current_loop` with ``d/dt = 0``), given the reference."""
    import casadi as ca

    Lf, rLf = _col([u.Lf for u in units]), _col([u.rLf for u in units])
    kic = _col([u.kic for u in units])
    i_d, i_q = eqs["i_ref"]
    dw = w_e - w_n
    return ca.vertcat(i_d, i_q, (rLf * i_d - dw * Lf * i_q) / kic, (rLf * i_q + dw * Lf * i_d) / kic)


def null_entries(G: int) -> np.ndarray:
    """The GFL part of the structural null vector: every PLL angle +1 (a common rotation), ``ε, V_m`` 0."""
    return np.concatenate([np.ones(G), np.zeros(2 * G)])


def differential_expr(unit: GflUnit, v_re, v_im, w_e, *, p: float, V_n: float, w_n: float):
    """State matrix of one unit's differential modes ``[θ, ε, V_m]`` against the fixed node voltage ``v``.

    Copies of a class whose deviations sum to zero move neither the node voltage (KCL sees only the
    sum) nor the frame; so each such mode is one unit's (G1)-(G3) with the node voltage a constant:
    the Jacobian of :func:`equations` (CasADi AD) at the unit's equilibrium
    (:func:`equilibrium_states`), multiplicity ``count − 1``. ``v_re, v_im, w_e``: numbers or CasADi
    expressions (the design NLP's unknowns); returns a CasADi expression.
    """
    import casadi as ca

    one = (replace(unit, node=0, count=1),)
    x = ca.SX.sym("x_gfl", 3)
    vs, ws = ca.SX.sym("v_gfl", 2), ca.SX.sym("w_gfl")
    f = equations(one, x, vs[0], vs[1], ws, K=1, p=p, V_n=V_n, w_n=w_n)["f"]
    A = ca.jacobian(f, x)
    x0 = equilibrium_states(one, vs[0], vs[1], ws, w_n)
    A = ca.substitute([A], [x], [x0])[0]
    return ca.substitute([A], [ca.vertcat(vs, ws)], [ca.vertcat(v_re, v_im, w_e)])[0]


def differential_matrix(unit: GflUnit, v_node: complex, w_e: float, *, p: float, V_n: float,
                        w_n: float) -> np.ndarray:
    """:func:`differential_expr` at a numeric node voltage (numpy)."""
    import casadi as ca

    return np.array(ca.evalf(differential_expr(unit, ca.DM(v_node.real), ca.DM(v_node.imag), ca.DM(w_e),
                                               p=p, V_n=V_n, w_n=w_n)), dtype=float)


def require_grid_forming(spec, scenario: str = "nominal") -> None:
    """Raise :class:`lvmg_design.errors.InfeasibleOperatingPoint` when no droop unit forms the voltage.

    A GFL unit follows a voltage it does not make: without a grid-forming (droop) unit in the island
    nothing sets the voltage magnitude and frequency, and the operating point does not exist.
    """
    if spec.dgs:
        return
    from ..errors import InfeasibleOperatingPoint

    names = ", ".join(g.name for g in spec.gfls)
    raise InfeasibleOperatingPoint(
        f"scenario {scenario!r}: no grid-forming unit sets the voltage: the island has only grid-following "
        f"units ({names}), which follow a voltage through their PLL but form none; add a droop unit (dgs)",
        scenario=scenario)


def refuse_support_in_simplified(spec) -> None:
    """``SpecError`` naming ``gfls[i].support`` where the simplified model is asked for a GFL with a support droop.

    The common-bus method takes a GFL unit as a constant P/Q injection (its set-point); a support droop
    makes the injection follow the frequency, which that method has no place for at its load bus (the
    frequency is a state of each droop unit only), so the simplified model refuses it rather than drop it.
    """
    bad = [(f"gfls[{i}].support", f"GFL {g.name!r} has a support droop, which the simplified common-bus model "
            "cannot represent (it takes a GFL as a constant P/Q injection); use --model network-static, "
            "network-dynamic or detailed")
           for i, g in enumerate(spec.gfls) if g.support is not None and (g.support.m or g.support.n)]
    if bad:
        from ..errors import SpecError

        raise SpecError(bad[:1])


def operating_rows(net, pf: dict) -> list[dict]:
    """Per GFL unit (or class: ``count`` units) at the power flow: node, ``P``, ``Q`` delivered by ONE unit,
    node voltage and angle, PLL frequency (``ω_e`` at every equilibrium)."""
    rows = []
    for j, u in enumerate(net.gfls):
        v = pf["v"][u.node]
        rows.append({"name": u.name, "node": net.nodes[u.node], "count": u.count,
                     "P": float(pf["P_gfl"][j]) / u.count, "Q": float(pf["Q_gfl"][j]) / u.count,
                     "V": float(abs(v)), "angle": float(np.angle(v)), "w_pll": float(pf["w_e"])})
    return rows
