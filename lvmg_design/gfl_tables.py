"""The grid-following (GFL) units of a spec in every output: JSON rows, text lines, report tables.

The GFL units (``gfls:``, docs/gfl.md) are never design variables: ``check``, ``sweep``, ``study``,
``min-Z``, ``max-droop`` and ``simulate`` design or judge the droop units *with the GFL fleet present*.
Every command therefore lists the fleet it assumed: the JSON field ``gfls`` (SI values, as the spec),
a ``GFL units`` block in the text and a ``GFL units`` sheet in the report (units in the headers), plus,
where an analysis has them, the units' operating points (``GFL equilibrium``: the power each delivers
at its node, the node voltage, the PLL frequency). Formatting only: nothing here computes.
"""

from __future__ import annotations

import math
from typing import Any


def spec_rows(spec: Any) -> list[dict[str, Any]]:
    """One JSON row per GFL entry of ``spec`` (SI: W, var, VA; PLL gains per unit of ``v_q/V_n``)."""
    rows = []
    for g in spec.gfls:
        sup = g.support
        rows.append({
            "name": g.name, "node": g.node, "count": int(g.count), "rating": g.rating, "P": float(g.P),
            "Q": float(g.Q), "pll": {"kp": float(g.pll.kp), "ki": float(g.pll.ki)},
            "current": {"kp": float(g.current.kp), "ki": float(g.current.ki)},
            "support": None if sup is None else {"m": sup.m, "n": sup.n},
            "voltage_filter_cutoff": float(g.voltage_filter_cutoff),
        })
    return rows


def _kilo(x: float | None) -> float:
    return math.nan if x is None else x / 1e3


def spec_frame(spec: Any):
    """The ``GFL units`` report table: one row per entry, units in the headers (powers in kW, kvar, kVA)."""
    import pandas as pd

    rows = []
    for g in spec.gfls:
        sup = g.support
        rows.append({
            "GFL": g.name, "node": g.node, "count": int(g.count), "rating (kVA)": _kilo(g.rating),
            "P (kW)": g.P / 1e3, "Q (kvar)": g.Q / 1e3, "P total (kW)": g.count * g.P / 1e3,
            "Q total (kvar)": g.count * g.Q / 1e3,
            "PLL kp (rad/s per pu)": g.pll.kp, "PLL ki (rad/s^2 per pu)": g.pll.ki,
            "current kp (V/A)": g.current.kp, "current ki (V/(A s))": g.current.ki,
            "support m (rad/s/W)": math.nan if sup is None or sup.m is None else sup.m,
            "support n (V/var)": math.nan if sup is None or sup.n is None else sup.n,
            "voltage filter (rad/s)": g.voltage_filter_cutoff,
        })
    return pd.DataFrame(rows)


def spec_lines(spec: Any, indent: str = "  ") -> list[str]:
    """The ``GFL units`` block of the text outputs (empty without GFL units)."""
    if not spec.gfls:
        return []
    total_P = sum(g.count * g.P for g in spec.gfls)
    total_Q = sum(g.count * g.Q for g in spec.gfls)
    n = sum(g.count for g in spec.gfls)
    out = [f"{indent}GFL units (grid-following, PLL; not design variables): {n} unit{'s' if n != 1 else ''}, "
           f"{total_P / 1e3:.3f} kW, {total_Q / 1e3:.3f} kvar at their set-points",
           f"{indent}  {'GFL':<12}{'node':<12}{'count':>6}{'P (kW)':>10}{'Q (kvar)':>10}{'rating (kVA)':>13}"
           f"{'PLL kp':>10}{'PLL ki':>11}  support"]
    for g in spec.gfls:
        sup = g.support
        support = "-" if sup is None else ", ".join(
            f"{k} {v:g}" for k, v in (("m", sup.m), ("n", sup.n)) if v is not None) or "-"
        rating = "-" if g.rating is None else f"{g.rating / 1e3:.3f}"
        out.append(f"{indent}  {g.name:<12}{str(g.node or '-'):<12}{g.count:>6}{g.P / 1e3:>10.3f}{g.Q / 1e3:>10.3f}"
                   f"{rating:>13}{g.pll.kp:>10.4g}{g.pll.ki:>11.5g}  {support}")
    out.append(f"{indent}  (P, Q per unit at the set-point; PLL gains in rad/s and rad/s² per unit of v_q/V_n)")
    return out


def equilibrium_rows(op: Any) -> list[dict[str, Any]]:
    """The GFL units at an operating point (``op.extra['gfls']`` of the models), or []."""
    return list((getattr(op, "extra", None) or {}).get("gfls", []))


def equilibrium_lines(op: Any, indent: str = "  ") -> list[str]:
    """The GFL units' operating point: delivered P, Q (per unit of a class), node voltage, PLL frequency."""
    rows = equilibrium_rows(op)
    if not rows:
        return []
    out = [f"{indent}{'GFL':<12}{'node':<12}{'count':>6}{'P (W)':>12}{'Q (var)':>12}{'|V| (V)':>10}"
           f"{'w_pll (rad/s)':>15}"]
    for r in rows:
        out.append(f"{indent}{r['name']:<12}{str(r.get('node') or '-'):<12}{int(r.get('count', 1)):>6}"
                   f"{r['P']:>12.2f}{r['Q']:>12.2f}{r['V']:>10.3f}{r['w_pll']:>15.4f}")
    return out


def equilibrium_frame(result: Any):
    """``GFL equilibrium`` of an analysis: one row per scenario and unit (units in the headers), or None."""
    import pandas as pd

    rows = []
    for s in result.scenarios:
        for r in equilibrium_rows(s.op):
            rows.append({"scenario": s.name, "GFL": r["name"], "node": r.get("node"), "count": r.get("count", 1),
                         "P (W)": r["P"], "Q (var)": r["Q"], "|V| (V)": r["V"],
                         "angle (deg)": math.degrees(r["angle"]) if "angle" in r else math.nan,
                         "w_pll (rad/s)": r["w_pll"]})
    return pd.DataFrame(rows) if rows else None
