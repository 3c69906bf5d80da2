"""Cross-fidelity re-check of a design (METHOD.md part B, issue "network models" item 4).

A design made with the simplified model neglects the lines and the dynamics of the inductor
currents, which can call an unstable system stable near the boundary, exactly where a design
puts its answer. Every solved simplified design is therefore analysed again with
``network-dynamic`` (:func:`lvmg_design.design.netcheck.verify_with_network`); the result says in
plain words whether the two fidelities agree.
"""

from __future__ import annotations

from dataclasses import replace

from ..spec import Spec
from .result import DesignResult

#: how the warnings of :func:`cross_check` begin (a redesign, e.g. robust, drops the old design's ones)
WARNING_PREFIXES = ("the simplified model calls this design stable, but network-dynamic",
                    "network-dynamic finds the design stable but outside the constraints",
                    "the detailed model does not confirm", "with its inner loops (detailed)",
                    "detailed finds no operating point")


def recheck(spec: Spec, result: DesignResult) -> DesignResult:
    """:func:`cross_check` of a redesigned ``result`` whose warnings came from an earlier design.

    The earlier design's cross-check warnings are dropped (they are about another design) and the
    warnings are kept once each, in order.
    """
    kept = tuple(w for w in result.warnings if not w.startswith(WARNING_PREFIXES))
    out = cross_check(spec, replace(result, cross_check=None, warnings=kept))
    return replace(out, warnings=tuple(dict.fromkeys(out.warnings)))


def cross_check(spec: Spec, result: DesignResult) -> DesignResult:
    """``result`` re-checked with network-dynamic (a simplified design) and with ``detailed``.

    The ``detailed`` re-check (:func:`lvmg_design.models.detailed.verify_with_detailed`) runs
    where every DG has ``inner:`` loops and the design was not made with ``detailed``; it goes
    into ``cross_check["detailed"]``, with a warning when it does not confirm the design.
    """
    result = _network_check(spec, result)
    if not result.ok or result.spec is None or result.model == "detailed" or any(
            d.inner is None for d in result.spec.dgs):
        return result
    from .netcheck import verify_with_detailed

    det = verify_with_detailed(result.spec)
    warnings = list(result.warnings)
    if not (det.get("stable") and det.get("meets_constraints")):
        warnings.append(det.get("message", "the detailed model does not confirm the design"))
    return replace(result, cross_check={**(result.cross_check or {}), "detailed": det}, warnings=tuple(warnings))


def _network_check(spec: Spec, result: DesignResult) -> DesignResult:
    """``result`` with ``cross_check`` filled for a solved simplified design (else unchanged)."""
    if not result.ok or result.model != "simplified" or result.spec is None:
        return result
    from .netcheck import verify_with_network

    check = verify_with_network(spec, result.spec)
    warnings = list(result.warnings)
    if check.get("applicable", False) and not (check.get("stable") and check.get("meets_constraints")):
        if check.get("stable") is False:
            warnings.append("the simplified model calls this design stable, but network-dynamic finds it "
                            "UNSTABLE: " + check.get("message", ""))
        else:
            violated = [
                f"{k} margin {v:.3g} in scenario {r['name']!r}"
                for r in check.get("scenarios", []) for k, v in r["margins"].items() if v < 0
            ]
            warnings.append("network-dynamic finds the design stable but outside the constraints ("
                            + "; ".join(violated) + "): the simplified answer is optimistic here; "
                            "redesign with --model network-dynamic or tighten the floors")
    return replace(result, cross_check=check, warnings=tuple(warnings))
