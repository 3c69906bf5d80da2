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
from .outcome import Evidence, decide_status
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
        return _rejected(result)
    from .netcheck import verify_with_detailed

    det = verify_with_detailed(result.spec)
    warnings = list(result.warnings)
    if not (det.get("stable") and det.get("meets_constraints")):
        warnings.append(det.get("message", "the detailed model does not confirm the design"))
    return _rejected(replace(result, cross_check={**(result.cross_check or {}), "detailed": det},
                             warnings=tuple(warnings)))


def rejected_by(cc: dict | None) -> tuple[str, dict] | None:
    """The most faithful model of a re-check ``cc`` that rejects the design (name, its record), or None."""
    if not cc:
        return None
    det = cc.get("detailed")
    if det is not None and det.get("applicable", True) and not (det.get("stable") and det.get("meets_constraints")):
        return "detailed", det
    if cc.get("applicable", False) and not (cc.get("stable") and cc.get("meets_constraints")):
        return cc.get("model", "network-dynamic"), cc
    return None


def _rejected(result: DesignResult) -> DesignResult:
    """A verified design that a more faithful model rejects is ``optimistic`` (issue 25), never ``solved``
    beside a warning: the status names the rejecting model, the reason what it finds."""
    if not result.ok:
        return result
    found = rejected_by(result.cross_check)
    if found is None:
        return result
    name, rec = found
    what = "UNSTABLE" if rec.get("stable") is False else "outside the constraints"
    violated = [f"{k} margin {v:.3g} in scenario {r['name']!r}"
                for r in rec.get("scenarios", []) or [] for k, v in (r.get("margins") or {}).items() if v < 0]
    detail = ("; ".join(violated) if name != "detailed" and rec.get("stable") and violated
              else rec.get("message") or rec.get("reason") or "")
    why = result.verify_model_reason or "design.verify_model"
    reason = (f"verified in {result.verify_model or result.model} ({why}), but the more faithful {name} model "
              f"finds the design {what}"
              + (f" ({detail})" if detail else "")
              + f"; design with verify_model: {name} to meet the constraints there")
    status = decide_status(Evidence(verified=True, rejected_by=name))
    return replace(result, status=status, reason=reason, status_in_verify_model=result.status.value)


def unrejected(result: DesignResult) -> DesignResult:
    """``result`` as its verification model decided it, before :func:`_rejected` (a redesign, e.g. the robust
    one, starts from the verified design and is re-checked itself)."""
    if result.status != "optimistic" or result.status_in_verify_model in (None, "optimistic"):
        return result
    return replace(result, status=result.status_in_verify_model, reason=None, status_in_verify_model=None)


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
