"""Many samples of a network model with the CasADi functions compiled once (``study`` on networks).

:class:`NetworkModel` bakes every parameter into its CasADi functions, so a Monte Carlo sample
would rebuild (and re-differentiate) them. Here the same equations,
:func:`lvmg_design.models.network.network_equations`, are built once per scenario with the
varied parameters as a symbolic vector ``p = [R_c, L_c, m, n (per unit), R_b, L_b (per
branch)]``: the power-flow residual with its Jacobian ``F(u, p)`` and the DAE Jacobians
``G(x, z, w, p)``. A sample is then a damped Newton from the nominal power flow (at most a few
iterations for tolerances of tens of percent), the Kron-reduced ``A = f_x − f_z·g_z⁻¹·g_x``, the
structural-zero reduction of :mod:`lvmg_design.linear` and the eigenvalues.

A sample whose Newton does not converge from the nominal point, or lands on the low-voltage
solution, is evaluated by the full :class:`NetworkModel` on the sample's spec (its own start
points); an infeasible power flow there is an infeasible sample. The shunt resistances that
ground inductive nodes keep their nominal values (the results do not depend on them within
:data:`lvmg_design.models.network.SHUNT_SHARE_RANGE`).

``detailed`` (:class:`DetailedBatch`) shares the power flow (its equilibrium is network-dynamic's
plus the inner states at rest), appends the inner-loop parameters to ``p`` and compiles the
detailed DAE Jacobians instead; the fallback is the full :class:`~.detailed.DetailedModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InfeasibleOperatingPoint, SolverFailure
from ..linear import reduce
from ..newton import damped_newton
from ..spec import Spec
from .detailed import INNER_PARAMS, DetailedModel, inner_equilibrium
from .kernel import dae, gfl_states, layout, scales, split_u, unpack_xz
from .network import (
    Network,
    NetworkModel,
    network_equations,
)

TOL = 1e-11          # Newton tolerance on the scaled residual (NetworkModel.power_flow's)
CONVERGED = 1e-9     # accepted residual (NetworkModel.power_flow's)
MAX_ITER = 30


class _Dense:
    """Calls a CasADi Function and returns its outputs as dense numpy arrays, fast.

    ``DM.full()`` walks every entry in Python; the Jacobians here are sparse (a few entries per
    row), so only the nonzeros are copied, into positions precomputed from the sparsity patterns.
    """

    def __init__(self, F: Any):
        self.F = F
        self.shape = [F.size_out(i) for i in range(F.n_out())]
        self.index = []
        for i in range(F.n_out()):
            rows, cols = F.sparsity_out(i).get_triplet()
            self.index.append((np.asarray(rows, int), np.asarray(cols, int)))

    def __call__(self, *args: Any, outputs: tuple[int, ...] | None = None) -> list[np.ndarray]:
        res = self.F(*args)
        res = res if isinstance(res, list | tuple) else [res]
        out = []
        for i in outputs if outputs is not None else range(len(res)):
            dense = np.zeros(self.shape[i])
            rows, cols = self.index[i]
            dense[rows, cols] = np.asarray(res[i].nonzeros(), float)
            out.append(dense)
        return out


@dataclass
class _Scenario:
    net: Network
    F: Any                    # F(u, p) -> (r, J, P, Q)
    G: Any                    # G(x, z, w, p) -> (f, g, fx, fz, gx, gz)
    u0: np.ndarray | None     # nominal power flow (start point), None if infeasible
    lay_pf: Any
    lay: Any
    load_branch: dict         # spec load index -> branch index in net.branches
    X: Any = None             # X(u, p) -> extra equilibrium states (detailed: the inner loops)


def _jacobians(f, g, xs, zs, ws, p) -> _Dense:
    """``G(x, z, w, p) -> (f, g, f_x, f_z, g_x, g_z)``, compiled."""
    import casadi as ca

    return _Dense(ca.Function("dae_p", [xs, zs, ws, p], [f, g, ca.jacobian(f, xs), ca.jacobian(f, zs),
                                                      ca.jacobian(g, xs), ca.jacobian(g, zs)]))


class NetworkBatch:
    """Evaluate samples of ``spec`` under ``model`` (``network-static`` | ``network-dynamic``).

    Parameters
    ----------
    spec
        The nominal spec (scenarios, topology, the fixed parameters).
    model
        ``"network-static"`` or ``"network-dynamic"`` (``"detailed"``: use :class:`DetailedBatch`).

    Notes
    -----
    A fidelity with more than the network (:class:`DetailedBatch`) overrides the hooks
    :meth:`_full_model`, :meth:`_extra_size`, :meth:`_dae_functions`, :meth:`_state` and
    :meth:`parameter_vector`; the power flow, Newton, reduction and eigenvalues are shared.
    """

    def __init__(self, spec: Spec, model: str):
        import casadi as ca

        self.spec = spec
        self.dynamic = model != "network-static"
        self.model = self._full_model(spec)
        self.counts = np.array([d.count for d in spec.dgs], dtype=int)
        self.scenarios: list[_Scenario] = []
        for sc in spec.scenarios:
            net = self.model.network(sc)
            N, nb = net.N, len(net.branches)
            p = ca.SX.sym("p", 4 * N + 2 * nb + self._extra_size(N))
            kw = {"R_c": p[0:N], "L_c": p[N:2 * N], "m": p[2 * N:3 * N], "n": p[3 * N:4 * N],
                  "R_b": p[4 * N:4 * N + nb] if nb else None, "L_b": p[4 * N + nb:4 * N + 2 * nb] if nb else None,
                  "power_at": self.model.power_at}
            lay_pf = layout(net, dynamic=False)
            u = ca.SX.sym("u", lay_pf.nu)
            r, eqs = self.model.power_flow_residual(net, u, **kw)
            F = _Dense(ca.Function("pf_p", [u, p], [r, ca.jacobian(r, u), eqs["P"], eqs["Q"]]))
            lay, G, X = self._dae_functions(sc, net, u, p, kw)
            try:
                u0 = np.asarray(self.model.power_flow(sc)["u"], float)
            except InfeasibleOperatingPoint:
                u0 = None
            by_name = {b.name: j for j, b in enumerate(net.branches) if b.kind == "load"}
            load_branch = {i: by_name[ld.name] for i, ld in enumerate(spec.loads) if ld.name in by_name}
            self.scenarios.append(_Scenario(net, F, G, u0, lay_pf, lay, load_branch, X))

    # -- what a fidelity adds (overridden by DetailedBatch) ---------------------------------
    def _full_model(self, spec: Spec) -> NetworkModel:
        """The full model of ``spec`` (the nominal one, and the fallback on a sample's spec)."""
        return NetworkModel(spec, dynamic=self.dynamic)

    def _extra_size(self, N: int) -> int:
        """Parameters after the network's ``[R_c, L_c, m, n, R_b, L_b]`` (none here)."""
        return 0

    def _dae_functions(self, scenario, net: Network, u: Any, p: Any, kw: dict) -> tuple[Any, Any, Any]:
        """``(layout, G, X)``: the DAE Jacobians ``G(x, z, w, p)`` and the extra equilibrium states
        ``X(u, p)`` (``None``: the state is the power flow's) of one scenario."""
        import casadi as ca

        lay = layout(net, self.dynamic)
        xs, zs, ws = ca.SX.sym("x", lay.nx), ca.SX.sym("z", lay.nz), ca.SX.sym("w")
        x_dg_s, vr, vi, ir, ii = unpack_xz(xs, zs, lay)
        eqs = network_equations(net, x_dg_s, vr, vi, ir, ii, ws,
                                w_react=self.model.w_react(ws, net, x_dg_s), x_gfl=gfl_states(xs, lay), **kw)
        f, g = dae(eqs, lay, *scales(net))
        return lay, _jacobians(f, g, xs, zs, ws, p), None

    def _state(self, sc: _Scenario, u: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The DAE state at the power flow ``u`` from network's state ``x = [E, φ, ω, i_dyn, GFL]``."""
        return x

    def _state_names(self, sc: _Scenario, lay) -> list[str]:
        return self.model.state_names(sc.net, lay)

    def _null_vector(self, sc: _Scenario, lay, i: np.ndarray) -> np.ndarray:
        return self.model.null_vector(lay, i)

    # -- parameters --------------------------------------------------------------------------
    def parameter_vector(self, s: int, cls: dict, k: int) -> np.ndarray:
        """``p`` of scenario ``s`` for sample ``k`` of the per-class arrays ``cls``.

        ``cls`` is :func:`lvmg_design.study._parameters`' output: class ``Z``, ``theta`` (at
        ``w_n``), ``m``, ``n`` of shape ``(K, C)`` and ``loads`` (kind, a, b) per spec load.
        """
        sc = self.scenarios[s]
        net = sc.net
        w_n = net.w_n
        rep = self.counts
        Z, th = np.repeat(cls["Z"][k], rep), np.repeat(cls["theta"][k], rep)
        R_c, L_c = Z * np.cos(th), Z * np.sin(th) / w_n
        m, n = np.repeat(cls["m"][k], rep), np.repeat(cls["n"][k], rep)
        R_b = np.array([b.R for b in net.branches], float)
        L_b = np.array([b.L for b in net.branches], float)
        sysm = self.spec.system
        for i, j in sc.load_branch.items():
            kind, a, b = cls["loads"][i]
            Y = (a[k] - 1j * b[k]) / (sysm.p * sysm.nominal_voltage**2) if kind == "S" else 1.0 / (a[k] + 1j * b[k])
            Zl = 1.0 / Y
            R_b[j], L_b[j] = Zl.real, max(Zl.imag, 0.0) / w_n
        return np.concatenate([R_c, L_c, m, n, R_b, L_b])

    # -- one sample ---------------------------------------------------------------------------
    def evaluate(self, s: int, p: np.ndarray) -> dict[str, Any] | None:
        """Eigenvalues of the reduced model and the equilibrium at parameters ``p``; ``None``: no start.

        Returns ``None`` when Newton does not reach the high-voltage power flow from the nominal
        point (the caller then uses the full model); raises nothing for a regular sample.
        """
        sc = self.scenarios[s]
        if sc.u0 is None:
            return None
        net, lay = sc.net, sc.lay
        memo: dict[bytes, Any] = {}

        def both(u: np.ndarray):
            key = u.tobytes()
            if key not in memo:
                memo.clear()
                memo[key] = sc.F(u, p)
            return memo[key]

        u, norm = damped_newton(lambda u: both(u)[0].ravel(), lambda u: both(u)[1], sc.u0, TOL, MAX_ITER)
        if not (norm < CONVERGED and np.all(np.isfinite(u))):
            return None
        N, K, B = net.N, net.K, net.B
        E, phi, w_e = u[:N], u[N:2 * N], float(u[2 * N])
        o = 2 * N + 1
        v = u[o:o + K] + 1j * np.concatenate([[0.0], u[o + K:o + 2 * K - 1]])
        o += 2 * K - 1
        i = u[o:o + B] + 1j * u[o + B:o + 2 * B]
        V_min = 0.5 * net.V_n
        if not (np.all(E > V_min) and np.all(np.abs(v) > V_min)):
            return None
        _, _, P, Q = (a.ravel() for a in both(u))
        d, a = list(lay.dyn), list(lay.alg)
        x = np.concatenate([E, phi, np.full(N, w_e), i[d].real, i[d].imag])
        if lay.G:                                  # the PLLs locked at the sample's w_e (models.gfl)
            from .gfl import equilibrium_states

            x = np.concatenate([x, np.array(equilibrium_states(net.gfls, v.real, v.imag, w_e, net.w_n)).ravel()])
        x = self._state(sc, u, p, x)
        z = np.concatenate([v.real, v.imag, i[a].real, i[a].imag])
        fx, fz, gx, gz = sc.G(x, z, w_e, p, outputs=(2, 3, 4, 5))
        A = fx - fz @ np.linalg.solve(gz, gx) if lay.nz else fx
        A_r = reduce(A, self._null_vector(sc, lay, i), N)
        n = p[3 * N:4 * N]
        # reduced states (the reference angle N removed): the droop (and PLL) states by their names
        from ..constraints import is_droop_state

        names = self._state_names(sc, lay)
        droop = np.array([is_droop_state(s) for j, s in enumerate(names) if j != N])
        return {"lam": np.linalg.eigvals(A_r), "w_e": w_e, "E_droop": net.E_s - n * Q, "P": P, "Q": Q,
                "A_r": A_r, "droop": droop, "E": E, "phi": phi, "v": v, "i": i}

    def evaluate_spec(self, spec: Spec, s: int) -> dict[str, Any] | None:
        """The same quantities from the full model on ``spec`` (the fallback); ``None``: infeasible."""
        model = self._full_model(spec)
        sc = spec.scenarios[s]
        try:
            op = model.operating_point(sc)
            sm = model.linearise(op)
        except (InfeasibleOperatingPoint, SolverFailure):
            return None
        from ..constraints import is_droop_state

        return {"lam": np.linalg.eigvals(sm.A_r), "w_e": op.w_e, "E_droop": np.asarray(op.E_droop),
                "P": np.asarray(op.P), "Q": np.asarray(op.Q), "A_r": sm.A_r,
                "droop": np.array([is_droop_state(x) for x in sm.reduced_states]), "state_matrix": sm}


def margins(res: dict[str, Any], problem: Any) -> dict[str, float]:
    """Critical mode and constraint margins of one evaluated sample (as the simplified study)."""
    lam = res["lam"]
    crit = lam[int(np.argmax(lam.real))]
    if "blocks" in res:     # a class fleet (network_fleet_batch): the rule over the coupled and differential blocks
        from ..constraints import least_damping_ratio_blocks

        spec = getattr(problem, "spec", None)
        zeta = least_damping_ratio_blocks(res["blocks"], spec.constraints.damping_modes if spec is not None
                                          else "droop")
    elif "A_r" in res:      # the damping floor's modes by the one rule of constraints.damping_modes
        from ..constraints import least_damping_ratio

        spec = getattr(problem, "spec", None)
        rule = spec.constraints.damping_modes if spec is not None else "droop"
        zeta = least_damping_ratio(res["A_r"], lam, res["droop"], rule)
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            zeta = float(np.min(-lam.real / np.abs(lam)))
    out = {"abscissa": float(crit.real), "crit_im": float(abs(crit.imag)), "zeta": zeta,
           "decay": float(-crit.real - problem.min_decay), "damping": zeta - problem.min_damping,
           "w_e": float(res["w_e"]), "frequency": math.nan, "voltage": math.nan}
    if problem.max_freq is not None:
        out["frequency"] = problem.max_freq - abs(res["w_e"] - problem.w_s)
    if problem.max_volt is not None:
        out["voltage"] = problem.max_volt - float(np.max(np.abs(res["E_droop"] - problem.E_s)))
    return out


class DetailedBatch(NetworkBatch):
    """:class:`NetworkBatch` for ``detailed`` (:mod:`lvmg_design.models.detailed`): inner loops too.

    The equilibrium of the detailed model is network-dynamic's power flow plus the rest values of
    the inner loops (:func:`~lvmg_design.models.detailed.inner_equilibrium`), so the compiled
    power flow ``F(u, p)`` is the network's; the parameter vector appends every unit's inner-loop
    parameters ``[L_f, r_Lf, C_f, K_pv, K_iv, K_pc, K_ic, F]`` (per unit, in blocks) and the DAE
    Jacobians are the detailed model's own equations
    (:meth:`~lvmg_design.models.detailed.DetailedModel._equations`) on the physical network. The
    spec's coupling ``R_c, L_c`` is the inductor of a physical coupling, the inductor plus the
    virtual impedance of a virtual one (:meth:`~lvmg_design.models.detailed.DetailedModel.with_coupling`).
    """

    def __init__(self, spec: Spec):
        super().__init__(spec, "detailed")
        self.inner_nominal = {k: np.array([v[k] for _, v in self.model.units], float) for k in INNER_PARAMS}

    def _full_model(self, spec: Spec) -> DetailedModel:
        return DetailedModel(spec)

    def _extra_size(self, N: int) -> int:
        return len(INNER_PARAMS) * N

    def _inner_q(self, net: Network, p: Any, kw: dict) -> dict[str, Any]:
        N, o = net.N, 4 * net.N + 2 * len(net.branches)
        q = dict(self.model._q())
        q.update({k: p[o + j * N:o + (j + 1) * N] for j, k in enumerate(INNER_PARAMS)})
        return self.model.with_coupling(q, net.names, kw["R_c"], kw["L_c"])

    def _dae_functions(self, scenario, net: Network, u: Any, p: Any, kw: dict) -> tuple[Any, Any, Any]:
        import casadi as ca

        net_phys = self.model.physical_network(scenario)
        lay = layout(net_phys, dynamic=True)
        N = net.N
        q = self._inner_q(net, p, kw)
        xs, zs, ws = ca.SX.sym("x", 8 * N + lay.nx + 4 * lay.G), ca.SX.sym("z", lay.nz), ca.SX.sym("w")
        net_kw = {k: kw[k] for k in ("m", "n", "R_b", "L_b")}
        f, g, *_ = self.model._equations(net_phys, xs, zs, ws, q, net_kw)
        E, phi, w_e, v_re, v_im, i_re, i_im = split_u(u, layout(net, dynamic=False))
        xin = inner_equilibrium(E, phi, w_e, i_re[0:N], i_im[0:N], q, net.w_n)
        # the GFL current loops at rest (models.gfl.current_equilibrium), appended after the network's states
        cur = self.model._current_rest(net_phys, (v_re, v_im), w_e) if lay.G else ca.SX(0, 1)
        return lay, _jacobians(f, g, xs, zs, ws, p), _Dense(ca.Function("inner_p", [u, p], [xin, cur]))

    def _state(self, sc: _Scenario, u: np.ndarray, p: np.ndarray, x: np.ndarray) -> np.ndarray:
        N = sc.net.N
        xin, cur = sc.X(u, p)
        return np.concatenate([x[:3 * N], xin.ravel(), x[3 * N:], cur.ravel()])

    def _state_names(self, sc: _Scenario, lay) -> list[str]:
        net_phys = self.model.physical_network(_named(self.spec, sc.net.scenario))
        return self.model.state_names(net_phys, lay)

    def _null_vector(self, sc: _Scenario, lay, i: np.ndarray) -> np.ndarray:
        return self.model.null_vector(lay, i)

    def parameter_vector(self, s: int, cls: dict, k: int) -> np.ndarray:
        """Network's ``p`` then the inner-loop parameters, nominal times the class factors ``cls["inner"]``."""
        base = super().parameter_vector(s, cls, k)
        f = cls.get("inner", {})
        inner = [self.inner_nominal[key] * (np.repeat(f[key][k], self.counts) if key in f else 1.0)
                 for key in INNER_PARAMS]
        return np.concatenate([base, *inner])


def _named(spec: Spec, name: str):
    return next(s for s in spec.scenarios if s.name == name)
