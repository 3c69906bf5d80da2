"""The simplified model of a fleet with classes: exact class aggregation behind the Model protocol.

A spec DG with ``count: k`` is a class of ``k`` identical units. :class:`FleetModel` solves the
equilibrium per class (count-weighted sums, :func:`lvmg_design.aggregate.class_operating_point`),
linearises to the class-level state matrix ``A_agg`` with its rank-2 structure
(:func:`lvmg_design.aggregate.fleet_state_matrix`) and reports the differential modes of each
class with multiplicity ``count − 1`` (:func:`lvmg_design.aggregate.modal_fleet`): the 3N
eigenvalues of the expanded fleet, exactly, at the cost of 3C states. ``nonlinear`` is
that of the expanded fleet (one entry per unit, :class:`SimplifiedModel`, for ``simulate``).

``symbolic`` (the design NLP) takes its parameters per unit as for the expanded fleet (one unit of
each class is taken: the design keeps a class identical) and returns, where a class has
``count > 1``, the class linearisation (:class:`lvmg_design.linear.ClassLinearisation`), exactly as
``analyze`` does numerically (:mod:`lvmg_design.aggregate`):

- the *coupled model* is the class-level ``A_agg = blkdiag(D_c) + U·α⁻¹·β·K`` (3 states per class,
  count-weighted sums in (15)-(20), (27) and the (A4) balance, :func:`coupled_matrix`), reduced by
  the common angle shift;
- the *differential modes* of a class are the eigenvalues of its own 3 × 3 block ``D_c``
  (:func:`differential_block`, load bus frozen), multiplicity ``k − 1``: one more small
  constrained matrix per class.

Together they are all ``3N − 1`` eigenvalues of the expanded fleet, so the constraints are exact
and a 1000-unit fleet in 10 classes is a problem in 29 + 10·3 states instead of 2999. The
equilibrium is the one symbolic equilibrium of the simplified model
(:func:`lvmg_design.models.simplified.symbolic_equilibrium`) with class-weighted sums.

:func:`lvmg_design.models.build_model` returns this model where
:func:`lvmg_design.aggregate.uses_fleet_path` holds (classes, or more than
:data:`lvmg_design.aggregate.LARGE_FLEET` units).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..aggregate import class_bus, class_operating_point, fleet_state_matrix, modal_fleet
from ..core import OperatingPoint
from ..linear import ClassLinearisation, StateMatrix, SymbolicLinearisation
from ..modal import ModalResult
from ..results import FleetScenarioResult
from ..spec import Spec
from .simplified import SimplifiedModel, scenario_named


class FleetModel:
    """The class-level simplified model (:class:`lvmg_design.core.Model`).

    Parameters
    ----------
    spec
        The spec; every DG is one class of ``count`` identical units.
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    """

    name = "simplified"
    result_type = FleetScenarioResult

    def __init__(self, spec: Spec, equilibrium: str | None = None):
        self.spec = spec
        self.equilibrium = equilibrium or spec.analysis.equilibrium
        self.units = SimplifiedModel(spec, equilibrium)      # the expanded fleet, one entry per unit

    def operating_point(self, scenario) -> OperatingPoint:
        """Equilibrium per class (``names`` are the spec DG names, one entry per class)."""
        return class_operating_point(self.spec, scenario, self.equilibrium)[0]

    def unit_counts(self, op: OperatingPoint):
        """Units per entry of ``op`` (the class counts; the physics guard weighs powers with them)."""
        sc = scenario_named(self.spec, op.scenario)
        return class_bus(self.spec, sc.load_scale, sc.name)[1]

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        """The class-level :class:`lvmg_design.aggregate.FleetStateMatrix` (3C states)."""
        sc = scenario_named(self.spec, op.scenario)
        bus, counts = class_bus(self.spec, sc.load_scale, sc.name)
        return fleet_state_matrix(op, bus, counts)

    def modal(self, sm: StateMatrix, participation: bool = True) -> ModalResult:
        """Coupled class modes plus differential modes with multiplicity (notes say how)."""
        return modal_fleet(sm, participation)[0]

    def symbolic(self, scenario, params: dict[str, Any]) -> SymbolicLinearisation:
        """The symbolic linearisation for the design NLP (``params`` per unit, CommonBus order).

        With a class of ``count > 1``: the class linearisation (:func:`class_symbolic`, 3 states per
        class plus the differential blocks); otherwise (a large fleet of single units) the expanded
        fleet's (:meth:`SimplifiedModel.symbolic`).
        """
        if any(d.count > 1 for d in self.spec.dgs):
            return class_symbolic(self.spec, scenario, params, self.equilibrium)
        return self.units.symbolic(scenario, params)

    def nonlinear(self, scenario):
        """The expanded fleet's nonlinear ODE (every unit a state set, for ``simulate``)."""
        return self.units.nonlinear(scenario)


def differential_block(P, Q, E, V_L, bus, c: int):
    """``D_c`` of class ``c`` (states ``ΔE, Δφ, Δω`` of one unit, load bus frozen), CasADi.

    The same entries as :func:`lvmg_design.aggregate.rank_two`: ``[[−w_f − n·w_f·k5, −n·w_f·k6, 0],
    [0, 0, 1], [−m·w_f·k1, −m·w_f·k2, −w_f]]``.
    """
    import casadi as ca

    from ..ops import CA
    from .simplified import k_coefficients

    k1, k2, _k3, _k4, k5, k6, _k7, _k8 = k_coefficients(P[c], Q[c], E[c], V_L, bus.Z[c], bus.theta[c], bus.p, CA)
    wf = bus.w_f[c]
    nw, mw = bus.n[c] * wf, bus.m[c] * wf
    return ca.vertcat(ca.horzcat(-wf - nw * k5, -nw * k6, 0), ca.horzcat(0, 0, 1),
                      ca.horzcat(-mw * k1, -mw * k2, -wf))


def coupled_matrix(P, Q, E, V_L, bus, counts: np.ndarray):
    """``A_agg`` (3C × 3C, order (29)) of the class model, CasADi: (24)-(30) with ``β·K``."""
    import casadi as ca

    from ..aggregate import weighted
    from ..ops import CA
    from .simplified import k_coefficients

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


def class_symbolic(spec: Spec, scenario, params: dict, equilibrium: str) -> ClassLinearisation:
    """Coupled class model and differential blocks as CasADi expressions of per-unit ``params``.

    ``params``: ``"Z"``, ``"theta"``, ``"m"``, ``"n"`` per unit in CommonBus order (the first unit of each
    class is taken), per class, or scalars; a key left out keeps the spec's value. ``equilibrium``:
    ``auto`` takes the analytic equilibrium where (17) is feasible at the spec's values of the classes.
    """
    import casadi as ca

    from ..aggregate import class_analytic, class_exact, weighted
    from ..errors import InfeasibleOperatingPoint
    from ..linear import reduce
    from ..ops import CA
    from .simplified import structural_vector, symbolic_equilibrium

    base, counts = class_bus(spec, scenario.load_scale, scenario.name)
    C = base.N
    first = np.concatenate([[0], np.cumsum(counts[:-1])]).astype(int)

    def column(value):
        if isinstance(value, ca.SX | ca.MX | ca.DM):
            if value.shape == (1, 1):
                return value * ca.DM.ones(C)
            return value[[int(i) for i in first]] if value.numel() != C else value
        return ca.DM(np.broadcast_to(np.asarray(value, dtype=float), (C,)).copy())

    vals = {k: column(params[k]) if k in params else column(getattr(base, k)) for k in ("Z", "theta", "m", "n")}
    bus = base.with_(w_f=ca.DM(np.asarray(base.w_f, float)), **vals)
    method = equilibrium
    if method == "auto":
        eq = class_analytic(base, counts)
        method = "analytic" if bool(np.all(np.abs(np.asarray(eq["acos_arg"], float)) <= 1.0)) else "exact"

    def exact_start():
        try:
            sol = class_exact(base, counts)
            return np.concatenate([sol["E"], sol["phi"], [sol["V_L"], float(np.ravel(sol["w_e"])[0])]])
        except InfeasibleOperatingPoint:
            return np.concatenate([np.full(C, base.E_s), np.zeros(C), [base.V_n, base.w_s]])

    pt = symbolic_equilibrium(base, bus, method, weighted(counts, CA), exact_start)
    A = coupled_matrix(pt.P, pt.Q, pt.E, pt.V_L, bus, counts)
    A_r = reduce(A, structural_vector(C), C, CA)
    diff = tuple((base.names[c], differential_block(pt.P, pt.Q, pt.E, pt.V_L, bus, c))
                 for c in range(C) if counts[c] > 1)
    return ClassLinearisation(unknowns=pt.unknowns, residual=pt.residual, guess=pt.guess, A_r=A_r,
                              inequalities=pt.inequalities, outputs=pt.outputs, method=pt.method,
                              inequality_names=pt.inequality_names, differential=diff)
