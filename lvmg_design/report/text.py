"""Plain-text summaries of results, one line per list item (the CLI echoes them, a notebook prints).

Pure formatting: no terminal, no files. The column layouts are the CLI's.
"""

from __future__ import annotations

import math
from typing import Any

from .network import branch_rows, has_network, loss_rows, node_rows, v_l_definition


def _num(x: float) -> str:
    """Fixed-point for table columns, scientific where a fast mode would overflow the column."""
    return f"{x:.4f}" if abs(x) < 1e6 else f"{x:.4e}"


def _opt(x: float | None, fmt: str, w: int) -> str:
    return f"{'':>{w}}" if x is None else f"{x:>{w}{fmt}}"


def network_lines(op: Any) -> list[str]:
    """Node voltages, branch flows and losses of a network operating point (indented two spaces)."""
    out: list[str] = []
    nodes = node_rows(op)
    ang = next(k for k in nodes[0] if k.startswith("angle"))
    out.append(f"  {'node':<14}{'|V| (V)':>10}{'|V| (pu)':>10}{ang:>26}")
    for r in nodes:
        out.append(f"  {r['node']:<14}{r['|V| (V)']:>10.3f}{r.get('|V| (pu of V_n)', math.nan):>10.4f}{r[ang]:>26.4f}")
    out.append(f"  {'branch':<14}{'kind':<9}{'from':<9}{'to':<9}{'|I| (A)':>9}{'P from (W)':>12}{'Q from (var)':>13}"
               f"{'P loss (W)':>11}{'Q loss (var)':>13}")
    for r in branch_rows(op, shunts=False):
        out.append(f"  {r['branch']:<14}{r['kind']:<9}{r['from']:<9}{r['to']:<9}{r['|I| (A, peak)']:>9.2f}"
                   f"{r['P from (W)']:>12.1f}{r['Q from (var)']:>13.1f}{_opt(r['P loss (W)'], '.1f', 11)}"
                   f"{_opt(r['Q loss (var)'], '.1f', 13)}")
    parts = []
    for r in loss_rows(op):
        parts.append(f"{r['losses in']} {r['P (W)']:.1f} W / {r['Q (var)']:.1f} var "
                     f"({r['P share of the load (%)']:.2f} % of the load)")
    out.append("  losses: " + "; ".join(parts))
    out.append("  (|I| peak phase current; P from, Q from: power entering the branch at its sending end; "
               "a coupling's sending end is its DG's E)")
    return out


def analysis_lines(result: Any) -> list[str]:
    """Equilibrium (with the network's nodes, branches and losses), modes and verdict per scenario."""
    lines = [f"{result.name}: model {result.model}, equilibrium {result.equilibrium_method}"]
    lines += [f"warning: {w}" for w in result.warnings]
    for s in result.scenarios:
        op = s.op
        net = has_network(op)
        lines.append("")
        lines.append(f"scenario {s.name} ({op.method} equilibrium): "
                     f"w_e = {op.w_e:.4f} rad/s ({op.w_e / (2 * math.pi):.4f} Hz), "
                     f"V_L = {op.V_L:.3f} V, P_L = {op.P_L:.1f} W, Q_L = {op.Q_L:.1f} var")
        lines.append(f"  V_L: {v_l_definition(op, result.model)}")
        ca = {c["name"]: c for c in (op.extra or {}).get("coupling_angles", [])} if net else {}
        head = (f"  {'DG':<12}{'P (W)':>12}{'Q (var)':>12}{'E (V)':>10}{'E droop (V)':>13}"
                f"{'delta (deg)':>13}")
        if ca:
            head += f"{'theta (deg)':>13}{'E∠node (deg)':>14}"
        lines.append(head)
        for i, name in enumerate(op.names):
            row = (f"  {name:<12}{op.P[i]:>12.2f}{op.Q[i]:>12.2f}{op.E[i]:>10.3f}"
                   f"{op.E_droop[i]:>13.3f}{math.degrees(op.delta[i]):>13.4f}")
            if name in ca:
                row += f"{math.degrees(ca[name]['theta']):>13.4f}{math.degrees(ca[name]['E_angle_to_node']):>14.4f}"
            lines.append(row)
        if ca:
            lines.append("  delta = theta - E∠node: the coupling angle theta (at w_e) minus the angle of E to "
                         "the DG's node voltage, as in eq. (8)")
        else:
            lines.append("  delta = theta + phi_L - phi: includes the coupling angle theta (eq. (8)); "
                         "the angle of E to V_L is theta - delta")
        if net:
            lines += network_lines(op)
        lines.append(f"  {'Re λ (1/s)':>12}{'Im λ (rad/s)':>14}{'ζ (-)':>9}{'f (Hz)':>9}  dominant states")
        for m in s.modal.eigenvalues:
            if m.im < 0:
                continue
            dom = "structural zero (angle reference)" if m.structural else ", ".join(m.dominant())
            zeta = "" if m.structural else f"{m.damping_ratio:.4f}"
            mult = f" (x{m.multiplicity})" if m.multiplicity != 1 else ""
            pm = "±" if m.im > 0 else " "
            lines.append(f"  {_num(m.re):>12}{pm}{_num(abs(m.im)):>13}{zeta:>9}{m.frequency_hz:>9.3f}"
                         f"  {dom}{mult}")
        c = s.modal.critical
        verdict = "stable" if s.stable else "UNSTABLE"
        lines.append(f"  critical mode {c.re:.4f} ± {abs(c.im):.4f}j (ζ = {c.damping_ratio:.4f}): {verdict}")
    return lines
