"""Classes of identical units in the design NLP: exact aggregation (see :mod:`lvmg_design.aggregate`).

A spec DG with ``count: k > 1`` is a class of ``k`` identical units. The design keeps them identical
(one decision variable per class: the parametrisations of :mod:`.problems` are per spec DG), and
then, exactly as for ``analyze`` (:mod:`lvmg_design.aggregate`):

- the *coupled model* is the class-level ``A_agg = blkdiag(D_c) + U·α⁻¹·β·K`` (3 states per class,
  count-weighted sums in (15)-(20), (27) and the (A4) balance), reduced by the common angle shift;
- the *differential modes* of a class are the eigenvalues of its own 3 × 3 block ``D_c`` (load bus
  frozen), multiplicity ``k − 1``: one more small constrained matrix per class.

Together they are all ``3N − 1`` eigenvalues of the expanded fleet, so the constraints are exact
and a 1000-unit fleet in 10 classes is a problem in 29 + 10·3 states instead of 2999.

:class:`ClassModel` offers the ``symbolic`` interface of :class:`SimplifiedModel` (parameters per
unit in :class:`CommonBus` order, as the parametrisations give them; one unit of each class is
taken) and adds the blocks ``D_c`` as :attr:`ClassLinearisation.differential`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..linear import SymbolicLinearisation
from ..models.simplified import SimplifiedModel


@dataclass(frozen=True)
class ClassLinearisation(SymbolicLinearisation):
    """:class:`SymbolicLinearisation` of the coupled class model plus the differential blocks.

    ``differential``: ``[(class name, D_c expression 3 × 3)]`` for every class with ``count > 1``;
    ``differential_states``: the state names of each block where they are not all droop states (the
    network models' blocks, :mod:`lvmg_design.models.network_fleet`, carry the coupling current).
    """

    differential: tuple = ()
    differential_states: tuple = ()


def applies(spec, model: str) -> bool:
    """Classes are designed aggregated with the simplified model whenever a DG has ``count > 1``."""
    return (model == "simplified" and any(d.count > 1 for d in spec.dgs)
            and all(ld.is_impedance for ld in spec.loads) and spec.secondary is None)   # else the per-unit model


def differential_block(P, Q, E, V_L, bus, c: int):
    """``D_c`` of class ``c`` (states ``ΔE, Δφ, Δω`` of one unit, load bus frozen), CasADi.

    The same entries as :func:`lvmg_design.aggregate.rank_two`: ``[[−w_f − n·w_f·k5, −n·w_f·k6, 0],
    [0, 0, 1], [−m·w_f·k1, −m·w_f·k2, −w_f]]``.
    """
    import casadi as ca

    from ..models.simplified import k_coefficients
    from ..ops import CA

    k1, k2, _k3, _k4, k5, k6, _k7, _k8 = k_coefficients(P[c], Q[c], E[c], V_L, bus.Z[c], bus.theta[c], bus.p, CA)
    wf = bus.w_f[c]
    nw, mw = bus.n[c] * wf, bus.m[c] * wf
    return ca.vertcat(ca.horzcat(-wf - nw * k5, -nw * k6, 0), ca.horzcat(0, 0, 1),
                      ca.horzcat(-mw * k1, -mw * k2, -wf))


def coupled_matrix(P, Q, E, V_L, bus, counts: np.ndarray):
    """``A_agg`` (3C × 3C, order (29)) of the class model, CasADi: (24)-(30) with ``β·K``."""
    import casadi as ca

    from ..aggregate import weighted
    from ..models.simplified import k_coefficients
    from ..ops import CA

    xp = weighted(counts, CA)
    C = bus.N
    k1, k2, k3, k4, k5, k6, k7, k8 = k_coefficients(P, Q, E, V_L, bus.Z, bus.theta, bus.p, CA)
    P_L, Q_L = xp.sum(P), xp.sum(Q)
    a11 = 2 * P_L / V_L - xp.sum(k3)                                     # (27), count-weighted
    a12 = -xp.sum(k4)
    a21 = 2 * Q_L / V_L - xp.sum(k7)
    a22 = -xp.sum(k8)
    det = a11 * a22 - a12 * a21
    g11, g12, g21, g22 = a22 / det, -a12 / det, -a21 / det, a11 / det
    K = ca.DM(counts)
    # rows of α⁻¹·β·K: ΔV_L and Δφ_L from the class states (every unit of class c moves the bus)
    rV_E, rV_phi = (g11 * k1 + g12 * k5) * K, (g11 * k2 + g12 * k6) * K
    rL_E, rL_phi = (g21 * k1 + g22 * k5) * K, (g21 * k2 + g22 * k6) * K
    nw, mw = bus.n * bus.w_f, bus.m * bus.w_f

    def outer(a, b):
        return ca.mtimes(a, b.T)

    A_EE = ca.diag(-bus.w_f - nw * k5) + outer(-nw * k7, rV_E) + outer(-nw * k8, rL_E)
    A_Ep = ca.diag(-nw * k6) + outer(-nw * k7, rV_phi) + outer(-nw * k8, rL_phi)
    A_wE = ca.diag(-mw * k1) + outer(-mw * k3, rV_E) + outer(-mw * k4, rL_E)
    A_wp = ca.diag(-mw * k2) + outer(-mw * k3, rV_phi) + outer(-mw * k4, rL_phi)
    Z0 = ca.SX.zeros(C, C)
    return ca.vertcat(ca.horzcat(A_EE, A_Ep, Z0), ca.horzcat(Z0, Z0, ca.SX.eye(C)),
                      ca.horzcat(A_wE, A_wp, ca.diag(-bus.w_f)))


class ClassModel(SimplifiedModel):
    """The simplified model per class, for the design NLP (``symbolic`` only; analysis uses the fleet path)."""

    def __init__(self, spec, equilibrium: str | None = None):
        super().__init__(spec, equilibrium)
        self.counts = np.array([d.count for d in spec.dgs], dtype=float)
        self.first = np.concatenate([[0], np.cumsum(self.counts[:-1])]).astype(int)

    def bus(self, scenario):
        from ..aggregate import class_bus

        return class_bus(self.spec, scenario.load_scale, scenario.name)[0]

    def symbolic(self, scenario, params: dict) -> ClassLinearisation:
        """Coupled class model and differential blocks as CasADi expressions of per-unit ``params``."""
        import casadi as ca

        from ..aggregate import class_analytic, class_exact, weighted
        from ..errors import InfeasibleOperatingPoint
        from ..linear import reduce
        from ..models.simplified import analytic_equilibrium, exact_residual, powers, structural_vector
        from ..ops import CA

        base = self.bus(scenario)
        C = base.N
        counts = self.counts

        def column(value):
            if isinstance(value, ca.SX | ca.MX | ca.DM):
                if value.shape == (1, 1):
                    return value * ca.DM.ones(C)
                return value[[int(i) for i in self.first]] if value.numel() != C else value
            return ca.DM(np.broadcast_to(np.asarray(value, dtype=float), (C,)).copy())

        vals = {k: column(params[k]) if k in params else column(getattr(base, k)) for k in ("Z", "theta", "m", "n")}
        bus = base.with_(w_f=ca.DM(np.asarray(base.w_f, float)), **vals)
        xp = weighted(counts, CA)
        method = self.equilibrium
        if method == "auto":
            eq = class_analytic(base, counts)
            method = "analytic" if bool(np.all(np.abs(np.asarray(eq["acos_arg"], float)) <= 1.0)) else "exact"
        if method == "analytic":
            eq = analytic_equilibrium(bus, xp)
            u = ca.SX.zeros(0, 1)
            residual = ca.SX.zeros(0, 1)
            guess = np.zeros(0)
            P, Q, E, V_L = eq["P"], eq["Q"], eq["E"], eq["V_L"]
            inequalities = 1.0 - eq["acos_arg"] ** 2
            ineq_names = tuple(f"eq. (17) feasibility of {name}" for name in base.names)
            outputs = {"w_e": eq["w_e"][0], "E": eq["E_droop"], "P": P, "Q": Q, "V_L": V_L}
        else:
            u = ca.SX.sym("u", 2 * C + 2)
            S_ref = base.p * base.V_n**2 / float(np.min(base.Z))
            residual = ca.vertcat(*exact_residual(u, bus, xp, S_ref))
            try:
                sol = class_exact(base, counts)
                guess = np.concatenate([sol["E"], sol["phi"], [sol["V_L"], float(np.ravel(sol["w_e"])[0])]])
            except InfeasibleOperatingPoint:
                guess = np.concatenate([np.full(C, base.E_s), np.zeros(C), [base.V_n, base.w_s]])
            E, V_L = u[0:C], u[2 * C]
            P, Q = powers(E, u[C:2 * C], V_L, 0.0, bus.Z, bus.theta, bus.p, CA)
            inequalities = ca.vertcat(E, V_L)
            ineq_names = tuple(f"positive voltage of {name}" for name in base.names) + ("positive V_L",)
            outputs = {"w_e": u[2 * C + 1], "E": E, "P": P, "Q": Q, "V_L": V_L}
        outputs["P_L"] = bus.p * V_L**2 * bus.G_L        # the constant-impedance load (21)
        A = coupled_matrix(P, Q, E, V_L, bus, counts)
        A_r = reduce(A, structural_vector(C), C, CA)
        diff = tuple((base.names[c], differential_block(P, Q, E, V_L, bus, c)) for c in range(C) if counts[c] > 1)
        return ClassLinearisation(unknowns=u, residual=residual, guess=guess, A_r=A_r, inequalities=inequalities,
                                  outputs=outputs, method=method, inequality_names=ineq_names, differential=diff)


def blocks_of(sl: Any) -> list[tuple[str, Any]]:
    """The matrices to constrain: ``("", A_r)`` and ``(class, D_c)`` per class with ``count > 1``."""
    diff = getattr(sl, "differential", ())
    return [("", sl.A_r)] + [(f" (differential modes of class {name})", D) for name, D in diff]


def differential_mask(spec, sl: Any, tag: str) -> tuple[bool, ...] | None:
    """Per state of the differential block ``tag`` (of :func:`blocks_of`), whether it is a droop state; None
    where the damping floor applies to every mode of it (all droop states, or ``constraints.damping_modes: all``)."""
    from ..constraints import floor_on_every_mode, is_droop_state

    rule = spec.constraints.damping_modes
    for (name, _D), states in zip(getattr(sl, "differential", ()), getattr(sl, "differential_states", ()),
                                  strict=False):
        if tag == f" (differential modes of class {name})":
            return None if floor_on_every_mode(states, rule) else tuple(is_droop_state(x) for x in states)
    return None
