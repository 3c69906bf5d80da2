"""Models of the microgrid, one module per fidelity, all with the same interface.

``model.operating_point(scenario) -> OperatingPoint`` and
``model.linearise(op) -> StateMatrix``.
"""

from __future__ import annotations

from ..errors import SpecError
from ..spec import Spec

MODELS = ("simplified", "network-static", "network-dynamic", "detailed")


def build_model(spec: Spec, model: str | None = None, equilibrium: str | None = None):
    """The model named by ``model`` (default: ``spec.analysis.model``)."""
    name = model or spec.analysis.model
    if name == "simplified":
        from .simplified import SimplifiedModel

        return SimplifiedModel(spec, equilibrium)
    if name in ("network-static", "network-dynamic"):
        try:
            from .network import NetworkModel
        except ImportError:
            raise SpecError(
                [("analysis.model", f"model {name!r} is not available in this version")]
            ) from None
        return NetworkModel(spec, dynamic=name == "network-dynamic")
    if name == "detailed":
        from .detailed import DetailedModel

        return DetailedModel(spec)
    raise SpecError([("analysis.model", f"unknown model {name!r} (expected one of: {', '.join(MODELS)})")])
