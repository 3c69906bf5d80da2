"""Which model a design must be verified in, and the chain of models its continuation goes through.

The rule (issue 25): where ``design.verify_model`` is not given, a design is verified in the most
faithful model the spec supports -- ``detailed`` where every DG has ``inner:`` data (and the
expanded detailed model fits the state budget ``LVMG_MAX_STATES``: it has no class aggregation),
``network-dynamic`` otherwise. A design made in a lower fidelity is continued through
network-dynamic into detailed, each stage warm-started from the one before
(:func:`lvmg_design.design.continuation.design`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import SpecError
from ..spec import Spec

#: fidelity order of the models: a design is verified in the highest of its own and the verification model
FIDELITY = {"simplified": 0, "network-static": 1, "network-dynamic": 2, "detailed": 3}


@dataclass(frozen=True)
class VerifyModel:
    """The verification model of a spec before the design model is known, and why it is that one."""

    model: str
    reason: str
    given: bool                 # design.verify_model set in the spec

    @property
    def text(self) -> str:
        """``detailed (every DG has inner: data)``: the line the output shows."""
        return f"{self.model} ({self.reason})"


def default_verify_model(spec: Spec) -> VerifyModel:
    """``design.verify_model`` where given, else the most faithful model the spec supports (issue 25)."""
    if spec.design.verify_model is not None:
        return VerifyModel(spec.design.verify_model, "design.verify_model", True)
    with_inner = [d.inner is not None for d in spec.dgs]
    if all(with_inner):
        from ..limits import Limits, estimate_states

        states, budget = estimate_states(spec, "detailed"), Limits.from_env().states
        if states > budget:
            return VerifyModel("network-dynamic", f"every DG has inner: data, but the detailed model has no "
                               f"class aggregation and would have about {states} states, over the limit of "
                               f"{budget} (LVMG_MAX_STATES)", False)
        return VerifyModel("detailed", "every DG has inner: data", False)
    if any(with_inner):
        missing = [d.name for d, has in zip(spec.dgs, with_inner, strict=True) if not has]
        return VerifyModel("network-dynamic", f"not every DG has inner: data ({', '.join(missing[:3])}"
                           f"{', ...' if len(missing) > 3 else ''} without)", False)
    return VerifyModel("network-dynamic", "no DG has inner: data", False)


def _cannot_represent(spec: Spec, model: str) -> str | None:
    """Why ``model`` cannot represent ``spec`` (one line), or None."""
    if model == "simplified":
        return None
    if model == "detailed" and any(d.inner is None for d in spec.dgs):
        return "not every DG has inner: data"
    from ..models.network import Network

    try:
        Network.from_spec(spec)
    except SpecError as exc:
        return exc.one_line()
    return None


def verification_model(spec: Spec, design_model: str) -> tuple[str, str, list[str]]:
    """The model a design must meet the constraints in, why that one, and warnings for the output.

    The higher fidelity of the design's own model and :func:`default_verify_model`; a model that
    cannot represent the spec falls back to the design model, and says so. The reason is what the
    output shows beside the model (``verify_model: detailed (every DG has inner: data)``).
    """
    chosen = default_verify_model(spec)
    notes: list[str] = []
    vm = chosen.model
    if FIDELITY[vm] < FIDELITY[design_model]:
        notes.append(f"design.verify_model is {vm}, below the design model: verified with {design_model}")
        vm, reason = design_model, "the design model; design.verify_model is below it"
    else:
        reason = chosen.reason
    if vm != design_model:
        why = _cannot_represent(spec, vm)
        if why is not None:
            notes.append(f"{vm} cannot represent this spec ({why}): verified with {design_model}")
            vm, reason = design_model, f"{chosen.model} cannot represent this spec"
    if vm == "simplified":
        notes.append("verified with the simplified model alone (design.verify_model: simplified): the "
                     "published method, lines and inductor currents neglected")
    return vm, reason, notes


def continuation_models(spec: Spec, design_model: str, vm: str) -> list[str]:
    """The models the continuation goes through: the design model, network-dynamic on the way into
    ``detailed`` (a warm start from the network answer, cheaper than the inner loops), the verification
    model."""
    if vm == design_model:
        return [design_model]
    models = [design_model]
    if vm == "detailed" and FIDELITY[design_model] < FIDELITY["network-dynamic"]:
        models.append("network-dynamic")
    models.append(vm)
    return models
