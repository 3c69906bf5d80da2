"""Models of the microgrid, one module per fidelity, all with the same interface.

Every model implements :class:`lvmg_design.core.Model`: ``operating_point(scenario) ->
OperatingPoint``, ``linearise(op) -> StateMatrix``, ``modal(sm) -> ModalResult``, ``symbolic``
and ``nonlinear``. :func:`build_model` returns the class model
(:class:`lvmg_design.models.fleet.FleetModel`) for a simplified fleet with classes, and the
class-aggregated network model (:class:`lvmg_design.models.network_fleet.NetworkFleetModel`) for a
network fidelity with classes.
"""

from __future__ import annotations

from ..errors import SpecError
from ..spec import Spec

MODELS = ("simplified", "network-static", "network-dynamic", "detailed")


def build_model(spec: Spec, model: str | None = None, equilibrium: str | None = None):
    """The model named by ``model`` (default: ``spec.analysis.model``).

    Parameters
    ----------
    spec
        The validated spec.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic``. The simplified model of a
        fleet with classes (``count > 1``) or many units is a
        :class:`lvmg_design.models.fleet.FleetModel` (exact class aggregation); a network model
        of a fleet with classes is a :class:`lvmg_design.models.network_fleet.NetworkFleetModel`
        (one unit per class plus the differential modes, exact).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (simplified model only; default from the spec).
    """
    name = model or spec.analysis.model
    if spec.secondary is not None and name in MODELS:   # the loops wrap the per-unit model (lvmg_design.secondary)
        from ..secondary import SecondaryModel

        inner = spec.model_copy(update={"secondary": None})
        return SecondaryModel(lambda: _build(inner, name, equilibrium, per_unit=True), spec)
    return _build(spec, name, equilibrium)


def _build(spec: Spec, name: str, equilibrium: str | None, per_unit: bool = False):
    if name == "simplified":
        from ..aggregate import uses_fleet_path

        if not per_unit and uses_fleet_path(spec, name):
            from .fleet import FleetModel

            return FleetModel(spec, equilibrium)
        from .simplified import SimplifiedModel

        return SimplifiedModel(spec, equilibrium)
    if name in ("network-static", "network-dynamic"):
        try:
            from .network import NetworkModel
        except ImportError:
            raise SpecError(
                [("analysis.model", f"model {name!r} is not available in this version")]
            ) from None
        from .network_fleet import NetworkFleetModel, applies

        # classes: exact class aggregation (one unit per class + differential modes)
        if not per_unit and applies(spec, name):
            return NetworkFleetModel(spec, dynamic=name == "network-dynamic")
        return NetworkModel(spec, dynamic=name == "network-dynamic")
    if name == "detailed":
        from .detailed import DetailedModel

        return DetailedModel(spec)
    raise SpecError([("analysis.model", f"unknown model {name!r} (expected one of: {', '.join(MODELS)})")])
