"""Re-check of a design with ``network-dynamic`` (lines and inductor currents).

Used by :mod:`lvmg_design.design.crosscheck` on every solved simplified design. Moved here from
:mod:`lvmg_design.models.network` (a design workflow over two models, not part of a model).
"""

from __future__ import annotations

from typing import Any

from ..analysis import analyze
from ..constraints import evaluate
from ..errors import InfeasibleOperatingPoint, SpecError
from ..models.network import Network
from ..spec import Spec


def verify_with_network(spec: Spec, designed_spec: Spec) -> dict:
    """Re-check a design (made with the simplified model) with ``network-dynamic``.

    Parameters
    ----------
    spec
        The spec the design started from (tells whether the network is described: nodes
        or lines; a spec with neither is still checked, as one common bus).
    designed_spec
        The spec with the designed couplings or droops written in.

    Returns
    -------
    dict
        ``model``, ``applicable`` (False, with ``reason``, where the network models cannot
        represent the spec), ``network_described`` (nodes or lines given), ``stable``
        (network-dynamic, every scenario), ``critical`` (the rightmost mode over scenarios, with
        its scenario), ``meets_constraints`` (the spec's decay/damping/deviation constraints with
        network-dynamic), ``scenarios`` (per scenario: ``stable``, ``critical``,
        ``meets_constraints``, ``margins``), ``simplified_stable`` (None where the simplified
        model has no operating point), ``agree`` and a plain-words ``message``; where the power
        flow has no solution, ``stable`` is False and ``reason`` says why.
    """
    described = bool(spec.lines or spec.nodes)
    out: dict[str, Any] = {"model": "network-dynamic", "applicable": True, "network_described": described}
    try:
        Network.from_spec(designed_spec)
    except SpecError as exc:
        out.update(applicable=False, reason=exc.one_line(),
                   message=f"network-dynamic cannot represent this spec: {exc.one_line()}")
        return out
    try:
        simplified_stable: bool | None = analyze(designed_spec, model="simplified", participation=False).stable
    except InfeasibleOperatingPoint:
        simplified_stable = None          # the simplified model has no operating point for the design
    out["simplified_stable"] = simplified_stable
    try:
        res = analyze(designed_spec, model="network-dynamic", participation=False)
    except InfeasibleOperatingPoint as exc:
        out.update(stable=False, critical=None, scenarios=[], agree=simplified_stable is False, reason=str(exc),
                   message=f"network-dynamic finds no operating point for the design: {exc}")
        return out
    rows, worst = [], None
    for s in res.scenarios:
        c = s.modal.critical
        item = {"name": s.name, "stable": s.stable,
                "critical": {"re": c.re, "im": c.im, "damping_ratio": c.damping_ratio}}
        check = evaluate(s, designed_spec.constraints, designed_spec.system.E_s, designed_spec.system.w_s,
                         spec=designed_spec)
        item.update(meets_constraints=check.passed, margins=check.margins)
        rows.append(item)
        if worst is None or c.re > worst["re"]:
            worst = {"re": c.re, "im": c.im, "damping_ratio": c.damping_ratio, "scenario": s.name}
    out.update(stable=res.stable, critical=worst, scenarios=rows, agree=res.stable == simplified_stable,
               meets_constraints=all(r["meets_constraints"] for r in rows))
    if out["agree"]:
        out["message"] = (f"network-dynamic confirms the simplified verdict: "
                          f"{'stable' if res.stable else 'unstable'} (critical mode {worst['re']:.4g} "
                          f"{worst['im']:+.4g}j 1/s in scenario {worst['scenario']})")
    else:
        verdict = {True: "stable", False: "unstable", None: "infeasible (no operating point)"}[simplified_stable]
        out["message"] = (f"the models disagree: the simplified model calls the design "
                          f"{verdict}, network-dynamic (lines and inductor "
                          f"currents) calls it {'stable' if res.stable else 'UNSTABLE'} (critical mode "
                          f"{worst['re']:.4g} {worst['im']:+.4g}j 1/s in scenario {worst['scenario']})")
    return out


def verify_with_detailed(designed_spec: Spec) -> dict:
    """Re-check a design with the ``detailed`` model (every DG of the spec has ``inner:``).

    Returns
    -------
    dict
        ``model`` ("detailed"), ``applicable`` (False with ``reason`` where a DG has no inner loops),
        ``stable``, ``meets_constraints`` (the spec's constraints with the detailed model, every
        scenario), ``critical`` (rightmost mode over scenarios, with its scenario and dominant
        states) and a plain-words ``message``.
    """
    from ..models.detailed import NAME

    out: dict[str, Any] = {"model": NAME, "applicable": True}
    if any(d.inner is None for d in designed_spec.dgs):
        out.update(applicable=False, reason="not every DG has inner: loops")
        return out
    try:
        res = analyze(designed_spec, model=NAME)
    except InfeasibleOperatingPoint as exc:
        out.update(stable=False, meets_constraints=False, critical=None, reason=str(exc),
                   message=f"detailed finds no operating point for the design: {exc}")
        return out
    worst, meets = None, True
    s = designed_spec.system
    for sc in res.scenarios:
        c = sc.modal.critical
        meets &= evaluate(sc, designed_spec.constraints, s.E_s, s.w_s, spec=designed_spec).passed
        if worst is None or c.re > worst["re"]:
            mode = min(sc.modal.modes, key=lambda m: abs(m.eigenvalue - complex(c.re, abs(c.im))))
            worst = {"re": c.re, "im": c.im, "damping_ratio": c.damping_ratio, "scenario": sc.name,
                     "dominant": mode.dominant(3)}
    assert worst is not None
    verdict = "stable" if res.stable else "UNSTABLE"
    out.update(stable=res.stable, meets_constraints=bool(meets), critical=worst,
               message=f"with its inner loops (detailed) the design is {verdict}"
               + ("" if meets or not res.stable else " but outside the constraints")
               + f": critical mode {worst['re']:.4g} {worst['im']:+.4g}j 1/s in scenario {worst['scenario']} "
               f"({', '.join(worst['dominant'])})")
    return out
