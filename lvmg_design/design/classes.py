"""Classes of identical units in the design NLP: which matrices are constrained, and with which damping rule.

The class linearisation itself (the coupled class model and the differential blocks ``D_c``) is a
model's: :meth:`lvmg_design.models.fleet.FleetModel.symbolic` for the simplified model,
:meth:`lvmg_design.models.network_fleet.NetworkFleetModel.symbolic` for the network models; both return
a :class:`lvmg_design.linear.ClassLinearisation`, and :func:`lvmg_design.models.build_model` alone
chooses the class path. This module reads such a linearisation for the NLP: :func:`blocks_of` lists
the matrices to constrain, :func:`differential_mask` the damping rule of each differential block.
"""

from __future__ import annotations

from typing import Any

from ..linear import ClassLinearisation  # noqa: F401  (its former home)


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
