"""The simplified model of a fleet with classes: exact class aggregation behind the Model protocol.

A spec DG with ``count: k`` is a class of ``k`` identical units. :class:`FleetModel` solves the
equilibrium per class (count-weighted sums, :func:`lvmg_design.aggregate.class_operating_point`),
linearises to the class-level state matrix ``A_agg`` with its rank-2 structure
(:func:`lvmg_design.aggregate.fleet_state_matrix`) and reports the differential modes of each
class with multiplicity ``count − 1`` (:func:`lvmg_design.aggregate.modal_fleet`): the 3N
eigenvalues of the expanded fleet, exactly, at the cost of 3C states. ``symbolic`` and
``nonlinear`` are those of the expanded fleet (one entry per unit, :class:`SimplifiedModel`), so
the design problems and ``simulate`` see the same per-unit interface as before.

:func:`lvmg_design.models.build_model` returns this model where
:func:`lvmg_design.aggregate.uses_fleet_path` holds (classes, or more than
:data:`lvmg_design.aggregate.LARGE_FLEET` units).
"""

from __future__ import annotations

from typing import Any

from ..aggregate import class_bus, class_operating_point, fleet_state_matrix, modal_fleet
from ..core import OperatingPoint
from ..linear import StateMatrix
from ..modal import ModalResult
from ..results import FleetScenarioResult
from ..spec import Spec
from .simplified import SimplifiedModel, _scenario_named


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
        sc = _scenario_named(self.spec, op.scenario)
        return class_bus(self.spec, sc.load_scale, sc.name)[1]

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        """The class-level :class:`lvmg_design.aggregate.FleetStateMatrix` (3C states)."""
        sc = _scenario_named(self.spec, op.scenario)
        bus, counts = class_bus(self.spec, sc.load_scale, sc.name)
        return fleet_state_matrix(op, bus, counts)

    def modal(self, sm: StateMatrix, participation: bool = True) -> ModalResult:
        """Coupled class modes plus differential modes with multiplicity (notes say how)."""
        return modal_fleet(sm, participation)[0]

    def symbolic(self, scenario, params: dict[str, Any]):
        """The expanded fleet's symbolic linearisation (``params`` per unit, CommonBus order)."""
        return self.units.symbolic(scenario, params)

    def nonlinear(self, scenario):
        """The expanded fleet's nonlinear ODE (every unit a state set, for ``simulate``)."""
        return self.units.nonlinear(scenario)
