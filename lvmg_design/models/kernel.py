"""The network kernel shared by the network fidelities: the state layout, the DAE and power-flow pieces.

Used by :mod:`lvmg_design.models.network` (network-static, network-dynamic),
:mod:`lvmg_design.models.network_fleet` (class aggregation), :mod:`lvmg_design.models.network_batch`
(many specs at once) and :mod:`lvmg_design.models.detailed` (inner loops). METHOD.md part B: the
branch currents with an inductance are states in network-dynamic (``dx/dt = f``), the rest algebraic
(``0 = g``); the power flow is the equilibrium ``f = 0, g = 0`` of the static network.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: a :class:`lvmg_design.models.network.Network` (not imported: the network module imports this one)
Network = Any


@dataclass(frozen=True)
class Layout:
    """Which branch currents are states (network-dynamic: those with L > 0) and which algebraic."""

    N: int
    K: int
    B: int
    dyn: tuple[int, ...]     # branch indices whose current is a state
    alg: tuple[int, ...]     # branch indices whose current is algebraic
    ninj: int = 0            # network-dynamic: one lag state V_m per non-impedance load part
    G: int = 0               # GFL units: 3 states each (θ, ε, V_m: lvmg_design.models.gfl), the last of x

    @property
    def nx(self) -> int:
        return 3 * self.N + 2 * len(self.dyn) + self.ninj + 3 * self.G

    @property
    def nz(self) -> int:
        return 2 * self.K + 2 * len(self.alg)

    @property
    def nu(self) -> int:
        """Power-flow unknowns ``[E, φ, ω_e, v_re, v_im (without the reference), i_re, i_im]``."""
        return 2 * self.N + 2 * self.K + 2 * self.B


def layout(net: Network, dynamic: bool) -> Layout:
    L = net.L_all
    dyn = tuple(b for b in range(net.B) if dynamic and L[b] > 0)
    alg = tuple(b for b in range(net.B) if b not in dyn)
    return Layout(net.N, net.K, net.B, dyn, alg, len(net.injections) if dynamic else 0, len(net.gfls))


def lag_states(x, lay: Layout):
    """The lag states ``V_m`` of the non-impedance load parts (after the branch currents), or None."""
    o = 3 * lay.N + 2 * len(lay.dyn)
    return x[o:o + lay.ninj] if lay.ninj else None


def gfl_states(x, lay: Layout):
    """The GFL states ``[θ, ε, V_m]`` (3G, the last entries of ``x``), or None."""
    return x[lay.nx - 3 * lay.G:lay.nx] if lay.G else None


def split_u(u, lay: Layout):
    """Power-flow unknowns -> (E, φ, ω_e, v_re, v_im, i_re, i_im); Im v of node 0 is the reference."""
    import casadi as ca

    N, K, B = lay.N, lay.K, lay.B
    E, phi, w_e = u[0:N], u[N:2 * N], u[2 * N]
    o = 2 * N + 1
    v_re = u[o:o + K]
    v_im = ca.vertcat(0, u[o + K:o + 2 * K - 1])
    o += 2 * K - 1
    return E, phi, w_e, v_re, v_im, u[o:o + B], u[o + B:o + 2 * B]


def xz_of(E, phi, w, v_re, v_im, i_re, i_im, lay: Layout, net: Network | None = None):
    """State ``x`` and algebraic ``z`` vectors of a fidelity from the network quantities."""
    import casadi as ca

    d, a = list(lay.dyn), list(lay.alg)
    x = ca.vertcat(E, phi, w, i_re[d] if d else ca.SX(0, 1), i_im[d] if d else ca.SX(0, 1))
    if lay.ninj:                       # V_m = |v| at every equilibrium
        x = ca.vertcat(x, *[ca.sqrt(v_re[k] ** 2 + v_im[k] ** 2) for k, _ in net.injections])
    if lay.G:                          # the PLLs locked at ω_e (lvmg_design.models.gfl)
        from .gfl import equilibrium_states

        if net is None:
            raise ValueError("xz_of: the layout has GFL units; pass the network (net=...)")

        x = ca.vertcat(x, equilibrium_states(net.gfls, v_re, v_im, w[0], net.w_n))
    z = ca.vertcat(v_re, v_im, i_re[a] if a else ca.SX(0, 1), i_im[a] if a else ca.SX(0, 1))
    return x, z


def unpack_xz(x, z, lay: Layout):
    """Inverse of :func:`xz_of`: (x_dg, v_re, v_im, i_re, i_im) with currents in branch order."""
    import casadi as ca

    N, K = lay.N, lay.K
    nd, na = len(lay.dyn), len(lay.alg)
    x_dg = x[0:3 * N]
    v_re, v_im = z[0:K], z[K:2 * K]
    parts_re: list[Any] = [None] * lay.B
    parts_im: list[Any] = [None] * lay.B
    for j, b in enumerate(lay.dyn):
        parts_re[b], parts_im[b] = x[3 * N + j], x[3 * N + nd + j]
    for j, b in enumerate(lay.alg):
        parts_re[b], parts_im[b] = z[2 * K + j], z[2 * K + na + j]
    return x_dg, v_re, v_im, ca.vertcat(*parts_re), ca.vertcat(*parts_im)


def dae(eqs: dict, lay: Layout, I_ref: float, V_ref: float):
    """``(f, g)`` of a fidelity: ``dx/dt = f``, ``0 = g`` (scaled KCL in A, drops in V)."""
    import casadi as ca

    d, a = list(lay.dyn), list(lay.alg)
    if lay.G and not eqs.get("gfl_from_states"):
        # the GFL rows at their equilibrium values would differentiate to a wrong state matrix, silently
        raise ValueError("dae: the network has GFL units; pass x_gfl=gfl_states(x, lay) to network_equations")
    f = ca.vertcat(eqs["f_dg"], *(
        [eqs["drop_re"][d] / eqs["L"][d], eqs["drop_im"][d] / eqs["L"][d]] if d else []),
        *([eqs["f_inj"]] if lay.ninj else []), *([eqs["f_gfl"]] if lay.G else []))
    g = ca.vertcat(eqs["kcl_re"] / I_ref, eqs["kcl_im"] / I_ref, *(
        [eqs["drop_re"][a] / V_ref, eqs["drop_im"][a] / V_ref] if a else []))
    return f, g


def pf_residual(eqs: dict, net: Network, lay: Layout, I_ref: float):
    """Power-flow residual: the equilibrium ``f = 0, g = 0`` of the static network, scaled.

    ``(ω_s − m·P − ω_e)/ω_s`` (equal frequency), ``(E_s − n·Q − E)/E_s`` (voltage droop), KCL
    (per ``I_ref``) and every branch equation (per ``V_n``). The φ rows of ``f`` vanish
    identically at ``ω_i = ω_e``.
    """
    import casadi as ca

    N = net.N
    f = eqs["f_dg"]
    w_f = ca.DM(net.w_f)
    return ca.vertcat(f[2 * N:3 * N] / (w_f * net.w_s), f[0:N] / (w_f * net.E_s),
                      eqs["kcl_re"] / I_ref, eqs["kcl_im"] / I_ref,
                      eqs["drop_re"] / net.V_n, eqs["drop_im"] / net.V_n)


def scales(net: Network) -> tuple[float, float]:
    Zc = np.abs(net.R_c + 1j * net.w_n * net.L_c)
    S_ref = net.p * net.V_n**2 / float(np.min(Zc))
    return S_ref / (net.p * net.V_n), net.V_n
