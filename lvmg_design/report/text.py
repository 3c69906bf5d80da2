"""Plain-text summaries of results, one line per list item (the CLI echoes them, a notebook prints).

Pure formatting: no terminal, no files. The column layouts are the CLI's.
"""

from __future__ import annotations

import math
import re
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


def solver_status_text(status: str) -> str:
    """IPOPT's return status in words: stage labels of a continuation (``t=0.1: ...; t=0: ...``) folded.

    The spectral formulation solves a sequence of smoothed problems (smoothing ``t`` down to 0);
    its raw status lists each stage. Shown as the final status and the number of stages.
    """
    parts = [p.strip() for p in status.split(";") if p.strip()]
    stages = []
    for p in parts:
        label, sep, rest = p.partition(":")
        stages.append(rest.strip() if sep and label.strip().startswith("t=") else p)
    if len(stages) <= 1:
        return stages[0] if stages else status
    if len(set(stages)) == 1:
        return f"{stages[-1]} (each of {len(stages)} smoothing stages)"
    return f"{stages[-1]} (last of {len(stages)} smoothing stages; before: {', '.join(stages[:-1])})"


_STAGES = re.compile(r"t=[^:;\s]+: [A-Za-z_ ]*[A-Za-z_](?:; t=[^:;\s]+: [A-Za-z_ ]*[A-Za-z_])*")


def without_stage_labels(text: str) -> str:
    """``text`` with every raw per-stage IPOPT status (``t=0.1: A; t=0: B``) folded as above."""
    return _STAGES.sub(lambda m: solver_status_text(m.group(0)), text)


def design_lines(result: Any) -> list[str]:
    """Summary of a min-Z / max-droop result: status, design table, verification, solver, continuation."""
    out: list[str] = []
    out.append(f"{result.command}: {result.status} (model {result.model}, "
               f"equilibrium {result.equilibrium_method})")
    c = result.constraints
    out.append(f"  constraints: Re λ <= -{c['min_decay_rate']:g} 1/s, ζ >= {c['min_damping_ratio']:g}"
               + (f", |Δw| <= {c['max_frequency_deviation']:g} rad/s" if c["max_frequency_deviation"] else "")
               + (f", |ΔE| <= {c['max_voltage_deviation']:g} V" if c["max_voltage_deviation"] else ""))
    vm, dm = getattr(result, "verify_model", None), getattr(result, "design_model", None)
    if vm and (vm != dm or vm == "simplified"):
        out.append(f"  designed with {dm}, verified with {vm} (design.verify_model)")
    if c.get("min_damping_ratio", 0) > 0 and result.model != "simplified":
        from ..constraints import damping_rule_text

        out.append(f"  {damping_rule_text(c.get('damping_modes', 'droop'))}")
    if result.reason:
        out.append(f"  reason: {without_stage_labels(result.reason)}")
        out += continuation_lines(result)
        for w in result.warnings:
            out.append(f"  warning: {without_stage_labels(w)}")
        return out
    out.append(f"  {'DG':<10}{'Z (ohm)':>11}{'theta (deg)':>13}{'R (ohm)':>11}{'L (mH)':>10}"
               f"{'m (rad/s/W)':>14}{'n (V/var)':>12}")
    for d in result.dgs:
        mark = "*" if d["varied"] else " "
        out.append(f"  {d['name'] + mark:<10}{d['Z']:>11.5g}{math.degrees(d['theta']):>13.4g}{d['R']:>11.5g}"
                   f"{d['L'] * 1e3:>10.5g}{d['m']:>14.5g}{d['n']:>12.5g}")
    if result.scale is not None:
        out.append(f"  common factor: {result.scale:.6g}")
    cr = result.critical
    if cr is not None:
        out.append(f"  binding: {cr['binding']} in scenario {cr['scenario']!r}: mode {cr['re']:.4f} ± "
                   f"{abs(cr['im']):.4f}j (ζ = {cr['damping_ratio']:.4f})")
    v = result.verification
    # the SDP is a second, optional certificate: where Clarabel is inaccurate (very stiff A_r) the
    # Lyapunov-equation certificate above still decides
    sdp = {True: "passed", False: "not confirmed (solver inaccurate)" if v.certificate else "FAILED",
           None: "skipped"}[v.sdp]
    out.append(f"  verification: eigenvalues {'passed' if v.eigenvalues else 'FAILED'}, Lyapunov certificate "
               f"{'passed' if v.certificate else 'FAILED'}, SDP certificate {sdp}")
    note = getattr(v, "sdp_note", None)
    if v.sdp is not True and note:
        out.append(f"  SDP certificate {sdp.split(' (')[0]}: {note}")
    if result.status == "solved" and v.sdp is not True:
        out.append("  (solved = the exact eigenvalues and the Lyapunov certificate pass; the SDP is a second, "
                   "optional check)")
    s = result.solver
    if v.bracket is not None and s.get("name") != "bracketing":
        b = v.bracket
        if b.root is not None:
            out.append(f"  bracketing (brentq): boundary at {b.root:.6g}, NLP answer {b.answer:.6g} "
                       f"(relative difference {b.relative_difference:.1e})")
        else:
            out.append(f"  bracketing: {b.note}")
    if s.get("name") == "bracketing":
        out.append(f"  bracketing: {s['method']}, {s['evaluations']} evaluations, {s['seconds']:.2f} s")
    else:
        status = solver_status_text(str(s["return_status"]))
        out.append(f"  IPOPT: {status}, {s['iterations']} iterations, {s['seconds']:.2f} s "
                   f"({s['variables']} variables, {s['constraints']} constraints; start: {s['start']}; "
                   f"{s.get('formulation')})")
    out += continuation_lines(result)
    out += optimality_lines(result)
    cc = result.cross_check
    if cc is not None:
        out.append(f"  cross-check with network-dynamic: {cc.get('message', '')}")
    for w in result.warnings:
        out.append(f"  warning: {without_stage_labels(w)}")
    return out


def continuation_lines(result: Any) -> list[str]:
    """The stages of the continuation side by side (model, objective, Z or m of the varied DGs, verdict)."""
    stages = getattr(result, "continuation", ()) or ()
    if len(stages) < 2:
        return []
    vm = result.verify_model
    varied = [d["name"] for d in result.dgs if d["varied"]]
    key = "Z" if result.command == "min-Z" else "m"
    out = [f"  continuation ({key} of the varied DGs; verdict in {vm}):"]
    for st in stages:
        vals = {d["name"]: d[key] for d in st.get("dgs", [])}
        shown = " ".join(f"{nm} {vals[nm]:.5g}" for nm in varied[:6] if nm in vals)
        more = " ..." if len(varied) > 6 else ""
        verdict = st.get(f"meets_constraints_in_{vm}", st.get("verified"))
        verdict_txt = {True: "meets", False: "VIOLATES", None: "-"}[verdict]
        if not st.get("converged") and st.get("source") == "IPOPT":
            verdict_txt += f", IPOPT stopped: {solver_status_text(str(st.get('solver_status')))}"
        obj = st.get("objective")
        out.append(f"    {st['model']:<16} {st.get('source', ''):<40} objective "
                   f"{obj if obj is None else format(obj, '.6g'):>10}  {shown}{more}  [{verdict_txt}]")
    return out


def optimality_lines(result: Any) -> list[str]:
    """The evidence of optimality: 1 % steps per DG, multipliers, the common-scale comparison."""
    op = getattr(result, "optimality", None)
    if not op:
        return []
    parts = []
    for st in op.get("steps", []):
        if st["at_bound"]:
            parts.append(f"{st['dg']} at its bound")
        else:
            verdict = "breaks a constraint" if st["breaks"] else "still FEASIBLE"
            margin = "" if st["margin"] is None else f" (margin {st['margin']:.3g})"
            parts.append(f"{st['dg']} {verdict}{margin}")
    out = [f"  optimality ({result.verify_model}): a {100 * op['step']:g} % better step on one DG alone: "
           + "; ".join(parts)]
    if op.get("multipliers"):
        out.append("  multipliers of the binding constraints: " + ", ".join(
            f"{k} {v:.3g}" for k, v in list(op["multipliers"].items())[:4]))
    cmp_ = op.get("common_scale_comparison")
    if cmp_ and cmp_.get("common_scale") is not None:
        out.append(f"  per DG Σ Z/Σ Z⁰ = {cmp_['per_dg']:.6g} vs common scale {cmp_['common_scale']:.6g}")
    return out
