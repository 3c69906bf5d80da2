"""``detailed``: the inverter as built (Pogaku, Prodanovic, Green, IEEE TPEL 22(2), 2007).

Per DG unit the average-model inverter of Pogaku 2007 (section II, eqs. (1)-(17) there), with the
network of ``network-dynamic`` (:func:`lvmg_design.models.network.network_equations`, lines and
loads as built, every inductor current a state):

- **power calculation and droop** as in the other fidelities ((3)-(7), (24) of METHOD.md):
  ``dE/dt = w_f·(E_s − n·Q − E)``, ``dφ/dt = ω − ω_e``, ``dω/dt = w_f·(ω_s − m·P − ω)``, with
  ``P + jQ = p·v_t·conj(i_o)`` measured at the DG terminal ``v_t = v_o + Z_v·i_o`` (the capacitor
  voltage ``v_o`` when there is no virtual impedance, as Pogaku measures; with a virtual impedance
  the terminal of the virtual source, so that the steady state is the one of the other models);
- **voltage reference** with the optional virtual impedance ``Z_v = R_v + jω·L_v``:
  ``v_o* = E − Z_v·i_o`` (d axis along ``E∠φ``, ``v_oq* = −Im(Z_v·i_o)``);
- **outer voltage PI loop** with current feed-forward ``F``: ``dϕ/dt = v_o* − v_o``,
  ``i_l* = F·i_o + jω_n·C_f·v_o + K_pv·(v_o* − v_o) + K_iv·ϕ``;
- **inner current PI loop**: ``dγ/dt = i_l* − i_l``,
  ``v_i = jω_n·L_f·i_l + K_pc·(i_l* − i_l) + K_ic·γ`` (the inverter is ideal: ``v_i = v_i*``);
- **LC output filter** ``L_f, r_Lf, C_f`` in the DG's frame (rotating at its own ``ω``):
  ``L_f·di_l/dt = v_i − v_o − (r_Lf + jω·L_f)·i_l``, ``C_f·dv_o/dt = i_l − i_o − jω·C_f·v_o``;
- **coupling inductor** ``L_c, r_Lc``: the coupling branch of the network, fed by ``v_o``:
  ``L_c·di_o/dt = v_o − v_node − (r_Lc + jω_e·L_c)·i_o``.

The decoupling terms ``jω_n·C_f·v_o`` and ``jω_n·L_f·i_l`` use the nominal frequency, as Pogaku's
controller does (eqs. (9), (11) there); the integrators absorb the difference at ``ω_e ≠ ω_n``.

Frames (complex ``x = x_d + j·x_q``, peak phase-neutral)
---------------------------------------------------------
- The **common frame** rotates at the equilibrium frequency ``ω_e`` (the frame of
  ``network-dynamic``): node voltages, line, load and coupling currents (``coupling.DG1.i_d``,
  ``…i_q``), angle reference the first node's voltage (real at the equilibrium).
- **DG i's frame** is at angle ``φ_i`` to the common one (``dφ_i/dt = ω_i − ω_e``), so it rotates
  at the DG's own frequency ``ω_i`` with its d axis along the droop voltage ``E_i∠φ_i``: the
  controller states ``DG1.phi_d``, ``DG1.phi_q`` (voltage PI), ``DG1.gamma_d``, ``DG1.gamma_q``
  (current PI) and the filter states ``DG1.ild``, ``DG1.ilq``, ``DG1.vod``, ``DG1.voq`` live there
  (Pogaku's own dq frame). ``x_common = x_DG·e^{jφ_i}``.

States per unit: ``E, φ, ω`` (as the other fidelities) and the eight above; plus every inductor
current of the network (couplings included). Rotating every angle by ``c`` and every common-frame
quantity by ``e^{jc}`` leaves the equations unchanged: the structural zero, whose null vector is
``δφ = 1``, ``δi = j·i_e`` (DG-frame states unchanged).

How the coupling relates (:class:`lvmg_design.spec.Inner`): ``inner.coupling: physical`` (default)
— the DG's ``coupling`` is the coupling inductor (``L_c = coupling.L``, ``r_Lc = coupling.R``, no
virtual impedance); ``inner.coupling: virtual`` — the DG's ``coupling`` is what the droop sees,
the physical inductor ``inner.Lc``, ``inner.rLc`` plus the virtual impedance
``R_v = coupling.R − r_Lc``, ``L_v = coupling.L − L_c``. Either way the impedance between the droop
voltage ``E∠φ`` and the node is the spec's coupling, so the equilibrium is the islanded droop
power flow of ``network-dynamic`` (the inner loops add their own states only), and min-Z, which
designs the coupling, designs the virtual impedance of a virtual coupling.

With every inner-loop gain and the filter's bandwidth raised together the model tends to
``network-dynamic`` (the singular-perturbation limit: ``v_o → E∠φ − Z_v·i_o``); see
:func:`stiffened`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..dynamics import INNER_KINDS
from ..errors import SpecError
from ..linear import StateMatrix, SymbolicLinearisation
from ..spec import Spec
from .kernel import Layout, dae, gfl_states, lag_states, layout, scales, split_u, unpack_xz
from .network import (
    Network,
    NetworkModel,
    network_equations,
)
from .simplified import OperatingPoint

INNER_STATES = ("phi_d", "phi_q", "gamma_d", "gamma_q", "ild", "ilq", "vod", "voq")
INNER_PARAMS = INNER_KINDS          # Lf, rLf, Cf, Kpv, Kiv, Kpc, Kic, F (the names of lvmg_design.dynamics)
NAME = "detailed"


def inner_of(spec: Spec) -> list[tuple[str, dict[str, float]]]:
    """Per unit (CommonBus order): ``(unit, {Lf, rLf, Cf, Kpv, …, F, rLc, Lc, Rv, Lv})``.

    Raises
    ------
    SpecError
        A DG without ``inner:`` (the field named; ``inner: pogaku2007`` asks for the published set).
    """
    w_n = spec.system.nominal_frequency
    missing = [(f"dgs[{i}].inner", f"DG {d.name!r} has no inner loops; --model detailed needs them "
                "(give inner: {Kpv: ..., ...}, or inner: pogaku2007 for the published values)")
               for i, d in enumerate(spec.dgs) if d.inner is None]
    if missing:
        raise SpecError(missing[:1])
    out = []
    for d in spec.dgs:
        c = d.inner
        assert c is not None
        rLc, Lc, Rv, Lv = c.physical(d.coupling, w_n)
        values = {k: float(getattr(c, k)) for k in INNER_PARAMS}
        values.update(rLc=rLc, Lc=Lc, Rv=Rv, Lv=Lv)
        for k in range(d.count):
            out.append((d.name if d.count == 1 else f"{d.name}#{k + 1}", values))
    return out


def stiffened(spec: Spec, factor: float, time_scale: bool = False) -> Spec:
    """The spec with every DG's inner loops ``factor`` times stiffer (the limit towards network-dynamic).

    Default: every PI gain times ``factor`` (``K_pv``, ``K_iv``, ``K_pc``, ``K_ic``; ``F`` and the
    filter kept). The loop gains then dominate the filter's own dynamics: the voltage error
    ``v_o* − v_o`` falls as ``1/factor`` at the droop frequencies, so ``v_o → E∠φ − Z_v·i_o`` and the
    droop modes converge to network-dynamic's as ``1/factor``. Proportional and integral gains must
    rise together: raising only ``K_iv``, ``K_ic`` moves the PI zeros up and destabilises the inner
    loops (their fast modes cross into the right half-plane already at ×10 on the paper microgrid,
    although the droop modes still converge), so that limit is not a stable one.

    ``time_scale=True``: the inner system made self-similar ``factor`` times faster instead —
    ``L_f``, ``C_f`` divided by ``factor``, ``K_iv``, ``K_ic`` multiplied (``K_pv``, ``K_pc``,
    ``r_Lf``, ``F`` kept): with ``x'(t) = x(factor·t)`` the filter and loop equations map onto
    themselves (``L_f/k·d/dt`` of the scaled state is ``L_f·d/dt`` of the original, an integral
    gains a factor ``k``), except the ``jω·L_f``, ``jω·C_f`` terms, which vanish with the filter.
    Every inner eigenvalue then scales by ``factor`` while the filter disappears.
    """
    def inner(d: dict) -> dict:
        d = dict(d)
        if time_scale:
            for key in ("Lf", "Cf"):
                d[key] = d[key] / factor
            for key in ("Kiv", "Kic"):
                d[key] = d[key] * factor
        else:
            for key in ("Kpv", "Kiv", "Kpc", "Kic"):
                d[key] = d[key] * factor
        return d

    data = spec.model_dump(by_alias=True, exclude_none=True)
    for dg in data["dgs"]:
        if "inner" in dg:
            dg["inner"] = inner(dg["inner"])
    return Spec.model_validate(data)


def _columns(units: list[tuple[str, dict[str, float]]]) -> dict[str, Any]:
    import casadi as ca

    keys = (*INNER_PARAMS, "rLc", "Lc", "Rv", "Lv")
    return {k: ca.DM([u[1][k] for u in units]) for k in keys}


def _rot(c, s, re, im):
    """``(re + j·im)·(c + j·s)``."""
    return c * re - s * im, s * re + c * im


def inverter_equations(net: Network, x_dg, x_in, io_re, io_im, w_frame, q: dict[str, Any], *,
                       m=None, n=None, w_f=None, online=None, E_s=None, w_s=None) -> dict[str, Any]:
    """Droop, controllers and LC filter of every unit (module docstring), CasADi expressions.

    Parameters
    ----------
    x_dg
        ``[E, φ, ω]`` (3N).
    x_in
        ``[ϕ_d, ϕ_q, γ_d, γ_q, i_ld, i_lq, v_od, v_oq]`` (8N, each block N, DG frames).
    io_re, io_im
        Coupling currents (N, common frame).
    q
        Per-unit columns ``Lf, rLf, Cf, Kpv, Kiv, Kpc, Kic, F, Rv, Lv``.

    Returns
    -------
    dict
        ``f`` (11N: droop rows then the eight inner rows), ``vo_re``, ``vo_im`` (capacitor
        voltage, common frame: the source of the coupling branch), ``P``, ``Q``.
    """
    import casadi as ca

    N = net.N

    def col(v, default):
        v = default if v is None else v
        return v if isinstance(v, ca.SX | ca.MX | ca.DM) else ca.DM(np.asarray(v, float).reshape(-1, 1))

    m, n, w_f = col(m, net.m), col(n, net.n), col(w_f, net.w_f)
    online = col(online, np.ones(N))
    E_s = net.E_s if E_s is None else E_s
    w_s = net.w_s if w_s is None else w_s
    if net.dE_s is not None:          # secondary control: per-unit offsets on the set-points
        E_s = E_s + col(None, net.dE_s)
    if net.dw_s is not None:
        w_s = w_s + col(None, net.dw_s)
    E, phi, w = x_dg[0:N], x_dg[N:2 * N], x_dg[2 * N:3 * N]
    blk = [x_in[k * N:(k + 1) * N] for k in range(8)]
    ph_d, ph_q, ga_d, ga_q, il_d, il_q, vo_d, vo_q = blk
    c, s = ca.cos(phi), ca.sin(phi)
    io_d, io_q = _rot(c, -s, io_re, io_im)                  # common -> DG frame
    w_n = net.w_n
    Rv, Lv = q["Rv"], q["Lv"]
    zi_d, zi_q = Rv * io_d - w * Lv * io_q, Rv * io_q + w * Lv * io_d      # Z_v·i_o
    # voltage reference and outer voltage loop
    ev_d, ev_q = E - zi_d - vo_d, -zi_q - vo_q
    il_ref_d = q["F"] * io_d - w_n * q["Cf"] * vo_q + q["Kpv"] * ev_d + q["Kiv"] * ph_d
    il_ref_q = q["F"] * io_q + w_n * q["Cf"] * vo_d + q["Kpv"] * ev_q + q["Kiv"] * ph_q
    # inner current loop: the inverter's output voltage
    ei_d, ei_q = il_ref_d - il_d, il_ref_q - il_q
    vi_d = -w_n * q["Lf"] * il_q + q["Kpc"] * ei_d + q["Kic"] * ga_d
    vi_q = w_n * q["Lf"] * il_d + q["Kpc"] * ei_q + q["Kic"] * ga_q
    # LC filter in the DG's frame (rotating at ω)
    Lf, rLf, Cf = q["Lf"], q["rLf"], q["Cf"]
    dil_d = (vi_d - vo_d - rLf * il_d + w * Lf * il_q) / Lf
    dil_q = (vi_q - vo_q - rLf * il_q - w * Lf * il_d) / Lf
    dvo_d = (il_d - online * io_d + w * Cf * vo_q) / Cf
    dvo_q = (il_q - online * io_q - w * Cf * vo_d) / Cf
    # power at the terminal v_t = v_o + Z_v·i_o
    vt_d, vt_q = vo_d + zi_d, vo_q + zi_q
    P = online * net.p * (vt_d * io_d + vt_q * io_q)
    Q = online * net.p * (vt_q * io_d - vt_d * io_q)
    f = ca.vertcat(w_f * (E_s - n * Q - E), w - w_frame, w_f * (w_s - m * P - w),
                   ev_d, ev_q, ei_d, ei_q, dil_d, dil_q, dvo_d, dvo_q)
    vo_re, vo_im = _rot(c, s, vo_d, vo_q)
    return {"f": f, "vo_re": vo_re, "vo_im": vo_im, "P": P, "Q": Q}


def inner_equilibrium(E, phi, w_e, io_re, io_im, q: dict[str, Any], w_n: float):
    """The eight inner states at rest, given the power flow (``E``, ``φ``, ``ω_e``, ``i_o``).

    From the right-hand side of :func:`inverter_equations` set to zero: ``v_o = E − Z_v·i_o``,
    ``i_l = i_o + jω_e·C_f·v_o``, ``v_i = v_o + (r_Lf + jω_e·L_f)·i_l``, then the integrators
    ``K_iv·ϕ = i_l − F·i_o − jω_n·C_f·v_o`` and ``K_ic·γ = v_i − jω_n·L_f·i_l``. Works on
    CasADi expressions and on numbers.
    """
    import casadi as ca

    c, s = ca.cos(phi), ca.sin(phi)
    io_d, io_q = _rot(c, -s, io_re, io_im)
    Rv, Lv, Cf, Lf = q["Rv"], q["Lv"], q["Cf"], q["Lf"]
    vo_d = E - (Rv * io_d - w_e * Lv * io_q)
    vo_q = -(Rv * io_q + w_e * Lv * io_d)
    il_d = io_d - w_e * Cf * vo_q
    il_q = io_q + w_e * Cf * vo_d
    vi_d = vo_d + q["rLf"] * il_d - w_e * Lf * il_q
    vi_q = vo_q + q["rLf"] * il_q + w_e * Lf * il_d
    ph_d = (il_d - q["F"] * io_d + w_n * Cf * vo_q) / q["Kiv"]
    ph_q = (il_q - q["F"] * io_q - w_n * Cf * vo_d) / q["Kiv"]
    ga_d = (vi_d + w_n * Lf * il_q) / q["Kic"]
    ga_q = (vi_q - w_n * Lf * il_d) / q["Kic"]
    return ca.vertcat(ph_d, ph_q, ga_d, ga_q, il_d, il_q, vo_d, vo_q)


class DetailedModel(NetworkModel):
    """``detailed``: Pogaku 2007 inverters (inner loops, LC filter, virtual impedance) on network-dynamic.

    The same interface as every model: ``operating_point`` (the islanded droop power flow, as
    network-dynamic's: the inner loops change no steady state but their own states),
    ``linearise`` (AD state matrix, Kron-reduced algebraic network), ``nonlinear`` (simulation)
    and ``symbolic`` (the design NLP with the detailed state matrix).

    Raises
    ------
    SpecError
        A DG without ``inner:`` (named).
    """

    def __init__(self, spec: Spec, shunt_share: float | None = None):
        kw = {} if shunt_share is None else {"shunt_share": shunt_share}
        super().__init__(spec, dynamic=True, **kw)
        self.name = NAME
        self.units = inner_of(spec)
        bad = [(f"gfls[{i}].Cf", f"GFL {g.name!r}: the detailed model takes an L filter (Lf, rLf) for a "
                "grid-following unit; a filter capacitor is not modelled (omit Cf)")
               for i, g in enumerate(spec.gfls) if g.Cf is not None]
        if bad:
            raise SpecError(bad[:1])
        w_n = spec.system.nominal_frequency
        # the spec as the detailed model sees its couplings: the physical inductors (where the
        # network needs shunts depends on them: a virtual resistive coupling is still an inductor)
        data = spec.model_dump(by_alias=True, exclude_none=True)
        for d, dg in zip(spec.dgs, data["dgs"], strict=True):
            assert d.inner is not None
            rLc, Lc, _, _ = d.inner.physical(d.coupling, w_n)
            dg["coupling"] = {"R": rLc, "L": Lc}
        self._physical_spec = Spec.model_validate(data)

    # -- building blocks ----------------------------------------------------------------------
    def physical_network(self, scenario) -> Network:
        """The network with the physical coupling inductors (the branches of the detailed DAE)."""
        net = Network.from_spec(self._physical_spec, scenario.load_scale, scenario.name, self.shunt_share)
        return self._offset(net)

    def network(self, scenario) -> Network:
        """The power-flow network: shunts as the physical network, couplings the spec's (effective)."""
        phys = self.physical_network(scenario)
        eff = Network.from_spec(self.spec, scenario.load_scale, scenario.name, self.shunt_share)
        return dataclasses.replace(phys, R_c=eff.R_c, L_c=eff.L_c)

    def _q(self) -> dict[str, Any]:
        """Per-unit parameter columns of :func:`inverter_equations` (from the spec)."""
        return _columns(self.units)

    def _equations(self, net_phys: Network, x, z, w_frame, q: dict[str, Any], kw: dict | None = None):
        """``(f, g, P, Q)`` of the detailed DAE: ``x = [E, φ, ω, inner (8N), i_dyn]``, ``z`` as network's."""
        import casadi as ca

        kw = dict(kw or {})
        N, G = net_phys.N, net_phys.G
        lay = layout(net_phys, dynamic=True)
        x_net = ca.vertcat(x[0:3 * N], x[11 * N:8 * N + lay.nx])
        x_cur = x[8 * N + lay.nx:]                      # GFL current loops (lvmg_design.models.gfl.current_loop)
        x_dg, v_re, v_im, i_re, i_im = unpack_xz(x_net, z, lay)
        inv = inverter_equations(net_phys, x_dg, x[3 * N:11 * N], i_re[0:N], i_im[0:N], w_frame, q,
                                 m=kw.pop("m", None), n=kw.pop("n", None), w_f=kw.pop("w_f", None),
                                 online=kw.get("online"), E_s=kw.get("E_s"), w_s=kw.get("w_s"))
        eqs = network_equations(net_phys, x_dg, v_re, v_im, i_re, i_im, w_frame, R_c=q["rLc"], L_c=q["Lc"],
                                source=(inv["vo_re"], inv["vo_im"]), v_meas=lag_states(x_net, lay),
                                x_gfl=gfl_states(x_net, lay),
                                gfl_current=(x_cur[0:G], x_cur[G:2 * G]) if G else None, **kw)
        eqs = dict(eqs, f_dg=inv["f"])
        f, g = dae(eqs, lay, *scales(net_phys))
        if G:
            from .gfl import current_loop

            f = ca.vertcat(f, current_loop(net_phys.gfls, x_cur, eqs["gfl"], net_phys.w_n))
        return f, g, inv["P"], inv["Q"], v_re, v_im

    def _lin_functions_detailed(self, net_phys: Network):
        key = f"detailed:{net_phys.scenario}"
        if key not in self._cache:
            import casadi as ca

            lay = layout(net_phys, dynamic=True)
            N = net_phys.N
            x = ca.SX.sym("x", 8 * N + lay.nx + 4 * net_phys.G)
            z = ca.SX.sym("z", lay.nz)
            w = ca.SX.sym("w_e")
            f, g, _, _, _, _ = self._equations(net_phys, x, z, w, self._q())
            self._cache[key] = ca.Function("dae_jacobians", [x, z, w], [
                f, g, ca.jacobian(f, x), ca.jacobian(f, z), ca.jacobian(g, x), ca.jacobian(g, z)])
        return self._cache[key]

    def state_names(self, net: Network, lay: Layout) -> list[str]:
        from .gfl import CURRENT_STATES

        base = super().state_names(net, lay)
        N = net.N
        inner = [f"{u}.{k}" for k in INNER_STATES for u in net.names]
        return base[:3 * N] + inner + base[3 * N:] + [f"{g.name}.{k}" for k in CURRENT_STATES for g in net.gfls]

    def null_vector(self, lay: Layout, i: np.ndarray) -> np.ndarray:
        v = super().null_vector(lay, i)
        N = lay.N
        return np.concatenate([v[:3 * N], np.zeros(8 * N), v[3 * N:], np.zeros(4 * lay.G)])  # PLL-frame currents

    def _equilibrium_xz(self, pf: dict, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        x, z = super()._equilibrium_xz(pf, lay)
        net, i = pf["net"], pf["i"]
        N = net.N
        xin = np.asarray(inner_equilibrium(pf["E"], pf["phi"], pf["w_e"], i[:N].real, i[:N].imag, self._q(),
                                           net.w_n), dtype=float).ravel()
        return np.concatenate([x[:3 * N], xin, x[3 * N:], self._current_rest(net, pf["v"], pf["w_e"])]), z

    @staticmethod
    def _current_rest(net: Network, v, w_e):
        """The GFL current-loop states at rest (numbers or CasADi, from the node voltages and ``ω_e``)."""
        if not net.G:
            return np.zeros(0)
        import casadi as ca

        from .gfl import current_equilibrium, equations, equilibrium_states

        num = isinstance(v, np.ndarray)
        v_re, v_im = (ca.DM(v.real), ca.DM(v.imag)) if num else v
        x_g = equilibrium_states(net.gfls, v_re, v_im, w_e, net.w_n)
        eqs = equations(net.gfls, x_g, v_re, v_im, w_e, K=net.K, p=net.p, V_n=net.V_n, w_n=net.w_n)
        rest = current_equilibrium(net.gfls, eqs, w_e, net.w_n)
        return np.array(ca.evalf(rest), dtype=float).ravel() if num else rest

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        """``A = f_x − f_z·g_z⁻¹·g_x`` of the detailed DAE at the power-flow point, by CasADi AD."""
        pf = op.power_flow
        net_phys = self.physical_network(_Scenario(pf["net"].scenario, pf["net"].load_scale))
        lay = layout(net_phys, dynamic=True)
        F = self._lin_functions_detailed(net_phys)
        x, z = self._equilibrium_xz(dict(pf, net=net_phys), lay)
        _, _, fx, fz, gx, gz = (np.array(a) for a in F(x, z, pf["w_e"]))
        A = fx - fz @ np.linalg.solve(gz, gx) if lay.nz else fx
        return StateMatrix.with_structural_zero(A, self.state_names(net_phys, lay),
                                                self.null_vector(lay, pf["i"]), ref=net_phys.N)

    def residual(self, op: OperatingPoint) -> tuple[np.ndarray, np.ndarray]:
        """``(f, g)`` of the detailed DAE at the operating point (zero: tests and the simulation)."""
        pf = op.power_flow
        net_phys = self.physical_network(_Scenario(pf["net"].scenario, pf["net"].load_scale))
        lay = layout(net_phys, dynamic=True)
        x, z = self._equilibrium_xz(dict(pf, net=net_phys), lay)
        f, g, *_ = self._lin_functions_detailed(net_phys)(x, z, pf["w_e"])
        return np.asarray(f).ravel(), np.asarray(g).ravel()

    # -- design and simulation interfaces -----------------------------------------------------
    def symbolic(self, scenario, params: dict) -> SymbolicLinearisation:
        """Equilibrium as residual and the reduced detailed state matrix as CasADi expressions.

        ``params`` as :meth:`NetworkModel.symbolic`: ``"Z"``, ``"theta"`` (the spec's coupling,
        the impedance the droop sees), ``"m"``, ``"n"``. A physical coupling makes ``Z∠θ`` the
        coupling inductor; a virtual one keeps the physical inductor and designs ``R_v = R − r_Lc``,
        ``L_v = L − L_c`` (the rule of the module docstring).
        """
        import casadi as ca

        base = super().symbolic(scenario, params)       # power-flow residual in the same unknowns
        net = self.network(scenario)
        net_phys = self.physical_network(scenario)
        lay_pf = layout(net, dynamic=False)
        lay = layout(net_phys, dynamic=True)
        N = net.N
        u = base.unknowns
        E, phi, w_e, v_re, v_im, i_re, i_im = split_u(u, lay_pf)

        def col(v, default):
            if v is None:
                return ca.DM(default)
            return v if isinstance(v, ca.SX | ca.MX) else ca.DM(np.broadcast_to(np.asarray(v, float), (N,)).copy())

        Z = col(params.get("Z"), np.hypot(net.R_c, net.w_n * net.L_c))
        th = col(params.get("theta"), np.arctan2(net.w_n * net.L_c, net.R_c))
        R, L = Z * ca.cos(th), Z * ca.sin(th) / net.w_n
        q = self.with_coupling(self._q(), net.names, R, L)
        m = col(params.get("m"), net.m)
        n = col(params.get("n"), net.n)
        xs, zs, ws = ca.SX.sym("x", 8 * N + lay.nx + 4 * lay.G), ca.SX.sym("z", lay.nz), ca.SX.sym("w")
        f, g, *_ = self._equations(net_phys, xs, zs, ws, q, {"m": m, "n": n})
        fx, fz, gx, gz = ca.jacobian(f, xs), ca.jacobian(f, zs), ca.jacobian(g, xs), ca.jacobian(g, zs)
        A_s = fx - ca.mtimes(fz, ca.solve(gz, gx)) if lay.nz else fx
        # the detailed state and algebraic vectors at the power-flow unknowns
        d, a = list(lay.dyn), list(lay.alg)
        xin = inner_equilibrium(E, phi, w_e, i_re[0:N], i_im[0:N], q, net.w_n)
        x_u = ca.vertcat(E, phi, w_e * ca.DM.ones(N), xin, i_re[d], i_im[d],
                         *[ca.sqrt(v_re[k] ** 2 + v_im[k] ** 2) for k, _ in net_phys.injections])
        vnull = ca.vertcat(ca.DM.zeros(N), ca.DM.ones(N), ca.DM.zeros(9 * N), -i_im[d], i_re[d],
                           ca.DM.zeros(lay.ninj))
        if lay.G:
            from .gfl import equilibrium_states, null_entries

            x_u = ca.vertcat(x_u, equilibrium_states(net_phys.gfls, v_re, v_im, w_e, net.w_n),
                             self._current_rest(net_phys, (v_re, v_im), w_e))
            vnull = ca.vertcat(vnull, ca.DM(null_entries(lay.G)), ca.DM.zeros(4 * lay.G))
        z_u = ca.vertcat(v_re, v_im, *([i_re[a], i_im[a]] if a else []))
        A = ca.substitute([A_s], [ca.vertcat(xs, zs, ws)], [ca.vertcat(x_u, z_u, w_e)])[0]
        k = N
        keep = [j for j in range(A.shape[0]) if j != k]
        AD = A[:, keep]
        A_r = (AD - ca.mtimes(vnull, AD[k, :]))[keep, :]
        return dataclasses.replace(base, A_r=A_r)

    def with_coupling(self, q: dict[str, Any], units, R, L) -> dict[str, Any]:
        """``q`` with the coupling inductor and virtual impedance of the spec's couplings ``R``, ``L``.

        A physical coupling is the inductor (``r_Lc = R``, ``L_c = L``, no virtual impedance); a
        virtual one keeps ``q``'s inductor and takes ``R_v = R − r_Lc``, ``L_v = L − L_c`` (the
        rule of the module docstring). ``R``, ``L`` per unit, CasADi expressions or numbers.
        """
        import casadi as ca

        virtual = ca.DM([1.0 if self._is_virtual(u) else 0.0 for u in units])
        rLc0, Lc0 = q["rLc"], q["Lc"]
        return dict(q, rLc=virtual * rLc0 + (1 - virtual) * R, Lc=virtual * Lc0 + (1 - virtual) * L,
                    Rv=virtual * (R - rLc0), Lv=virtual * (L - Lc0))

    def _is_virtual(self, unit: str) -> bool:
        dg = unit.split("#")[0]
        d = self.spec.dg(dg)
        return d.inner is not None and d.inner.coupling == "virtual"

    def parameter_names(self, net: Network) -> tuple[str, ...]:
        """Network-dynamic's parameters and every unit's inner loops (``UNIT.Kpv`` …, :mod:`lvmg_design.dynamics`)."""
        return super().parameter_names(net) + tuple(f"{u}.{k}" for k in INNER_PARAMS for u in net.names)

    def nonlinear(self, scenario):
        """The ODE ``dx/dt = f(x, p)`` of the detailed model (algebraic network eliminated exactly).

        Parameters as :meth:`NetworkModel.nonlinear` (:mod:`lvmg_design.dynamics`) plus the inner
        loops and filter of every unit (``UNIT.Kiv`` …: an event may change a loop gain);
        ``UNIT.R``, ``UNIT.L`` are the spec's coupling: a physical coupling sets the inductor, a
        virtual one the virtual impedance (``R_v = R − r_Lc``, ``L_v = L − L_c``).
        """
        import casadi as ca

        from ..dynamics import NonlinearModel, parameter_vector

        op = self.operating_point(scenario)
        pf = op.power_flow
        net_phys = self.physical_network(scenario)
        lay = layout(net_phys, dynamic=True)
        N, w_e = net_phys.N, pf["w_e"]
        params = self.parameter_names(net_phys)
        nx = 8 * N + lay.nx + 4 * lay.G
        xs, zs, ps = ca.SX.sym("x", nx), ca.SX.sym("z", lay.nz), ca.SX.sym("p", len(params))
        pv = {name: ps[k] for k, name in enumerate(params)}

        def per_unit(kind):
            return ca.vertcat(*[pv[f"{u}.{kind}"] for u in net_phys.names])

        def per_branch(kind):
            return ca.vertcat(*[pv[f"{b.kind}.{b.name}.{kind}"] if b.kind in ("load", "line")
                                else ca.SX(getattr(b, kind)) for b in net_phys.branches])

        q = dict(self._q())
        q.update({k: per_unit(k) for k in INNER_PARAMS})
        q = self.with_coupling(q, net_phys.names, per_unit("R"), per_unit("L"))
        online = per_unit("online")
        kw = {"m": per_unit("m"), "n": per_unit("n"), "w_f": per_unit("w_f"), "online": online,
              "R_b": per_branch("R") if net_phys.branches else None,
              "L_b": per_branch("L") if net_phys.branches else None,
              "load_scale": pv["load_scale"], "E_s": pv["E_s"], "w_s": pv["w_s"],
              "injections": self.injection_parameters(net_phys, pv)}
        if net_phys.gfls:
            kw["gfl_params"] = {k: ca.vertcat(*[pv[f"{g.name}.{k}"] for g in net_phys.gfls])
                                for k in ("P", "Q", "online")}
        f, g, P, Q, vr, vi = self._equations(net_phys, xs, zs, w_e, q, kw)
        V = ca.sqrt(vr**2 + vi**2)
        Fs = ca.Function("fxz", [xs, zs, ps], [f, g, ca.jacobian(g, zs), P, Q, V])
        x, p = ca.MX.sym("x", nx), ca.MX.sym("p", len(params))
        _, g0, gz, _, _, _ = Fs(x, ca.MX.zeros(lay.nz), p)
        z = ca.solve(gz, -g0, "csparse") if lay.nz else ca.MX(0, 1)
        dxdt, _, _, Pn, Qn, Vn = Fs(x, z, p)
        fun = ca.Function("f", [x, p], [dxdt], ["x", "p"], ["ode"])
        outputs = ca.Function("outputs", [x, p], [x[2 * N:3 * N], x[0:N], Pn, Qn, Vn], ["x", "p"],
                              ["w", "E", "P", "Q", "V"])
        x0, _ = self._equilibrium_xz(dict(pf, net=net_phys), lay)
        notes = ["detailed: Pogaku 2007 inverters (voltage and current PI loops, LC filter"
                 + (", virtual impedance" if any(self._is_virtual(u) for u in net_phys.names) else "")
                 + ") on the network as built, every inductor current a state"]
        notes += [w for w in op.warnings if w.startswith("shunt")]
        return NonlinearModel(
            model=self.name, scenario=scenario.name, f=fun, outputs=outputs, x0=x0,
            p0=parameter_vector(self.spec, params, scenario.load_scale),
            states=tuple(self.state_names(net_phys, lay)), params=params, units=net_phys.names,
            nodes=net_phys.nodes, w_e=float(w_e), notes=tuple(notes),
        )

    def operating_point(self, scenario) -> OperatingPoint:
        op = super().operating_point(scenario)
        extra = dict(op.extra)
        extra["inner"] = [{"name": u, **{k: v for k, v in vals.items()}} for u, vals in self.units]
        return dataclasses.replace(op, extra=extra)


@dataclasses.dataclass(frozen=True)
class _Scenario:
    name: str
    load_scale: float
