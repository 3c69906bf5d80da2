"""Tables of the network models' equilibrium: node voltages, branch flows, losses.

Read from the ``extra`` of a network operating point (``nodes``, ``branches``, ``losses``,
``coupling_angles``, ``reference_node``: :meth:`lvmg_design.models.network.NetworkModel.
operating_point`). Every angle is in degrees and names its reference in the header; every
header carries its unit. A scenario of the simplified model has no such tables (empty list).
"""

from __future__ import annotations

import math
from typing import Any


def has_network(op: Any) -> bool:
    """Whether ``op`` (an operating point) carries the node and branch solution of a network model."""
    extra = getattr(op, "extra", None) or {}
    return "nodes" in extra and "branches" in extra


def v_l_definition(op: Any, model: str) -> str:
    """What ``V_L`` means for this operating point, in words (the text output and the reports)."""
    extra = getattr(op, "extra", None) or {}
    if has_network(op):
        ref = extra.get("reference_node") or extra["nodes"][0]["name"]
        return f"|V| at the reference node {ref} (its angle is the angle reference, 0 deg)"
    if model == "simplified":
        return "the common load-bus voltage of the simplified model (angle reference)"
    return "the load-bus voltage"


def node_rows(op: Any) -> list[dict]:
    """One row per node: ``|V|`` (V and per unit of the nominal voltage), angle to the reference node."""
    extra = op.extra
    V_n = extra.get("nominal_voltage")
    ref = extra.get("reference_node") or extra["nodes"][0]["name"]
    rows = []
    for nd in extra["nodes"]:
        row = {"node": nd["name"], "|V| (V)": nd["V"]}
        if V_n:
            row["|V| (pu of V_n)"] = nd["V"] / V_n
        row[f"angle (deg, to {ref})"] = math.degrees(nd["angle"])
        rows.append(row)
    return rows


def branch_rows(op: Any, shunts: bool = True) -> list[dict]:
    """One row per coupling, line and load (shunts when ``shunts``): flows at both ends, losses."""
    rows = []
    for b in op.extra["branches"]:
        if b["kind"] == "shunt" and not shunts:
            continue
        rows.append({
            "branch": b["name"], "kind": b["kind"], "from": b["from"], "to": b["to"], "|I| (A, peak)": b["I"],
            "P from (W)": b["P_from"], "Q from (var)": b["Q_from"], "P to (W)": b["P_to"], "Q to (var)": b["Q_to"],
            "P loss (W)": b["P_loss"], "Q loss (var)": b["Q_loss"],
        })
        if "units" in b:              # a class's coupling (class-aggregated network model): its units together
            rows[-1]["units"] = b["units"]
            rows[-1]["|I| per unit (A, peak)"] = b["I_unit"]
    return rows


def loss_rows(op: Any) -> list[dict]:
    """Losses by kind (couplings, lines, their sum) and as a share of the load's active power."""
    L = op.extra["losses"]
    P_load = float(op.P_L)
    rows = []
    for what, P, Q in (("couplings", L["P_couplings"], L["Q_couplings"]), ("lines", L["P_lines"], L["Q_lines"]),
                       ("total", L["P_couplings"] + L["P_lines"], L["Q_couplings"] + L["Q_lines"])):
        rows.append({"losses in": what, "P (W)": P, "Q (var)": Q,
                     "P share of the load (%)": 100 * P / P_load if P_load > 0 else math.nan})
    return rows


def angle_rows(op: Any) -> list[dict]:
    """Per DG: coupling angle θ, the angle of E to its node, and ``delta = θ − that`` (eq. (8))."""
    ca = {c["name"]: c for c in op.extra.get("coupling_angles", [])}
    ref = op.extra.get("reference_node", "")
    rows = []
    for i, name in enumerate(op.names):
        c = ca.get(name)
        if c is None:
            continue
        rows.append({"DG": name, "node": c["node"], "theta (deg, coupling angle at w_e)": math.degrees(c["theta"]),
                     "E angle to its node (deg)": math.degrees(c["E_angle_to_node"]),
                     f"E angle to {ref} (deg)": math.degrees(c["E_angle"]),
                     "delta = theta - E angle to node (deg)": math.degrees(float(op.delta[i]))})
    return rows


def network_tables(result: Any) -> dict:
    """``Nodes``, ``Branches``, ``Losses``, ``Angles`` over every scenario of an analysis (or {})."""
    import pandas as pd

    scen = [s for s in result.scenarios if has_network(s.op)]
    if not scen:
        return {}
    out = {}
    for sheet, fn in (("Nodes", node_rows), ("Branches", branch_rows),
                      ("Losses", loss_rows), ("Angles", angle_rows)):
        rows = [{"scenario": s.name, **r} for s in scen for r in fn(s.op)]
        out[sheet] = pd.DataFrame(rows)
    return out
