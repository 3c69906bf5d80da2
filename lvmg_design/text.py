"""The text every command prints, as plain strings: the CLI echoes them, ``str(result)`` shows them.

One function per result type, no terminal or file access (:mod:`lvmg_design.cli` prints).
"""

from __future__ import annotations

import math
from typing import Any

from .report.network import branch_rows, has_network, loss_rows, node_rows, v_l_definition


def _fmt(x: float, w: int = 10, d: int = 4) -> str:
    return f"{x:{w}.{d}g}"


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
        name = r["branch"] if r.get("units", 1) == 1 else f"{r['branch']} (x{r['units']})"
        out.append(f"  {name:<14}{r['kind']:<9}{r['from']:<9}{r['to']:<9}{r['|I| (A, peak)']:>9.2f}"
                   f"{r['P from (W)']:>12.1f}{r['Q from (var)']:>13.1f}{_opt(r['P loss (W)'], '.1f', 11)}"
                   f"{_opt(r['Q loss (var)'], '.1f', 13)}")
    parts = []
    for r in loss_rows(op):
        share = r["P share of the load (%)"]
        # no load (or load_scale 0): no share to state, not "nan %"
        of_load = f" ({share:.2f} % of the load)" if math.isfinite(share) else ""
        parts.append(f"{r['losses in']} {r['P (W)']:.1f} W / {r['Q (var)']:.1f} var{of_load}")
    out.append("  losses: " + "; ".join(parts))
    out.append("  (|I| peak phase current; P from, Q from: power entering the branch at its sending end; "
               "a coupling's sending end is its DG's E)")
    if any(r.get("units", 1) > 1 for r in branch_rows(op, shunts=False)):
        out.append("  (a class's coupling (xk) carries its k units together: current, power and losses of all "
                   "of them; the DG table is per unit)")
    return out


def analysis_lines(result: Any) -> list[str]:
    """Equilibrium (with the network's nodes, branches and losses), modes and verdict per scenario."""
    from .gfl_tables import equilibrium_lines as gfl_equilibrium_lines

    lines = [f"{result.name}: model {result.model}, equilibrium {result.equilibrium_method}"]
    vb = getattr(result, "voltage_basis", None)
    if vb:
        from .perunit import basis_line

        lines.append(f"basis: {basis_line(vb['phases'], vb['nominal_voltage'])}")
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
        lines += gfl_equilibrium_lines(op)          # grid-following units (lvmg_design.gfl_tables)
        if net:
            lines += network_lines(op)
        lines.append(f"  {'Re λ (1/s)':>12}{'Im λ (rad/s)':>14}{'ζ (-)':>9}{'f (Hz)':>9}  dominant states")
        for m in s.modal.eigenvalues:
            if m.im < 0:
                continue
            dom = ("structural zero (angle reference)" if m.structural
                   else f"{m.artefact} (artefact, not physical)" if m.artefact else ", ".join(m.dominant()))
            zeta = "" if m.structural else f"{m.damping_ratio:.4f}"
            mult = f" (x{m.multiplicity})" if m.multiplicity != 1 else ""
            pm = "±" if m.im > 0 else " "
            lines.append(f"  {_num(m.re):>12}{pm}{_num(abs(m.im)):>13}{zeta:>9}{m.frequency_hz:>9.3f}"
                         f"  {dom}{mult}")
        lines += [f"  note: {n}" for n in s.modal.notes if "decoupling" in n]    # lvmg_design.accuracy
        c = s.modal.critical
        verdict = "stable" if s.stable else "UNSTABLE"
        lines.append(f"  critical mode {c.re:.4f} ± {abs(c.im):.4f}j (ζ = {c.damping_ratio:.4f}): {verdict}")
    return lines



def analysis_text(result) -> str:
    """Human-readable tables of the equilibrium and modes of every scenario."""
    return "\n".join(analysis_lines(result))


def check_text(result) -> str:
    out: list[str] = []
    a = result.analysis
    c = result.constraints
    floors = [f"Re λ <= -{c['min_decay_rate']:g} 1/s" if c["min_decay_rate"] > 0 else "Re λ < 0",
              f"ζ >= {c['min_damping_ratio']:g}"]
    if c.get("max_frequency_deviation") is not None:
        floors.append(f"|w_e - w_s| <= {c['max_frequency_deviation']:g} rad/s")
    if c.get("max_voltage_deviation") is not None:
        floors.append(f"|E - E_s| <= {c['max_voltage_deviation']:g} V")
    from .oplimits import constraint_phrases, observed_lines

    floors += constraint_phrases(c)
    out.append(f"{a.name}: model {a.model}, equilibrium {a.equilibrium_method}; constraints {', '.join(floors)}")
    if c.get("min_damping_ratio", 0) > 0 and any(s.check.exempt for s in result.scenarios):
        from .constraints import damping_rule_text

        out.append(f"  {damping_rule_text(c.get('damping_modes', 'droop'))}")
    for w in result.warnings:
        out.append(f"warning: {w}")
    for s in result.scenarios:
        chk = s.check
        cr = chk.critical
        verdict = "pass" if s.passed else "FAIL (" + ", ".join(chk.violations) + ")"
        out.append("")
        out.append(f"scenario {s.name}: {verdict}; binding {chk.binding}, mode "
                   f"{cr['re']:.4f} ± {abs(cr['im']):.4f}j (ζ = {cr['damping_ratio']:.4f})"
                   + (f", dominant states {', '.join(s.binding_states)}" if getattr(s, "binding_states", None)
                      else ""))
        width = max([20] + [len(k) + 1 for k in chk.margins])
        for k, v in chk.margins.items():
            out.append(f"  margin {k:<{width}}{v:>12.4f}" + (f"  {chk.limits[k].text()}" if k in chk.limits else ""))
        out += observed_lines(chk.observed)
        if chk.exempt and c.get("min_damping_ratio", 0) > 0:
            out.append("  exempt from the damping floor (network current modes): " + ", ".join(
                f"{m['re']:.4g} ± {abs(m['im']):.4g}j (dq ζ = {m['damping_ratio']:.3f})" for m in chk.exempt))
        for k, f in s.factors.items():
            what = {"Z": "every coupling Z", "m": "every droop m"}[k[0]]
            if f.value is None:
                out.append(f"  {k:<27}{'-':>12}  {f.note}")
            else:
                out.append(f"  {k:<27}{f.value:>12.4f}  {what} x {f.value:.4g}: {f.binding} binds"
                           + (f" ({f.note})" if f.note else ""))
    out.append("")
    out.append("PASS" if result.passed else "FAIL")
    return "\n".join(out)


def sweep_text(result) -> str:
    out: list[str] = []
    out.append(f"{result.name}: sweep of {result.param_label} ({result.grid} grid, {len(result.points)} "
               f"points), model {result.model}, scenario {result.scenario}")
    for w in result.warnings:
        out.append(f"warning: {w}")
    head = result.param_label
    out.append(f"  {head:>24}{'max Re λ (1/s)':>16}{'Im λ (rad/s)':>14}{'min ζ (-)':>11}  verdict")
    for p in result.points:
        if not p.feasible:
            out.append(f"  {p.value:>24.6g}{'':>41}  {p.label}")
            continue
        c = p.critical
        out.append(f"  {p.value:>24.6g}{c.real:>16.4f}{abs(c.imag):>14.4f}{p.min_damping:>11.4f}  {p.label}")
    if not result.crossings:
        out.append("no crossing in the range")
    for c in result.crossings:
        what = c.constraint or "stability"
        out.append(f"crossing ({what}) at {result.param} = {c.value:.7g} {result.unit}: {c.from_} -> {c.to}")
    return "\n".join(out)


def simulation_text(result) -> str:
    """Human-readable summary of a simulation."""
    out: list[str] = []
    d = result.to_dict()
    out.append(f"{result.name}: nonlinear response, model {result.model}, scenario {result.scenario}, "
               f"t_end = {result.t_end:g} s ({d['status']}: {d['message']})")
    s = d["solver"]
    out.append(f"  solver {s['integrator']}, rtol {s['rtol']:g}, atol {s['atol']:g}, "
               f"output step {s['output_step']:g} s")
    for note in d["notes"]:
        out.append(f"  note: {note}")
    for w in d["warnings"]:
        out.append(f"  warning: {w}")
    out.append(f"  equilibrium before: w_e = {result.w_e:.4f} rad/s ({result.w_e / (2 * math.pi):.4f} Hz)")
    for e in result.events:
        out.append(f"  event at t = {e.t:g} s: {e.describe()}")
    nad = d["frequency_nadir"]
    if nad:
        out.append(f"  frequency nadir {nad['frequency']:.4f} rad/s ({nad['frequency_hz']:.4f} Hz) at "
                   f"t = {nad['time']:.4f} s ({nad['dg']}), {nad['drop']:.4g} rad/s below w_e")
    st = d["settling_time"]
    if result.events:
        out.append(f"  settling time (2 % band) {'not settled by t_end' if st is None else f'{st:.4f} s'}"
                   f" after the last event; largest power excursion {100 * d['max_power_excursion']:.2f} %")
    out.append(f"  {'DG':<12}{'f (rad/s)':>12}{'E (V)':>10}{'P (W)':>11}{'Q (var)':>11}"
               f"{'P eq. (W)':>12}{'Q eq. (var)':>13}")
    for r in d["final"]["dgs"]:
        eq = r.get("equilibrium")
        tail = f"{eq['P']:>12.2f}{eq['Q']:>13.2f}" if eq else f"{'offline' if not r['online'] else '':>12}"
        out.append(f"  {r['name']:<12}{r['frequency']:>12.4f}{r['E']:>10.3f}{r['P']:>11.2f}{r['Q']:>11.2f}{tail}")
    if d["equilibrium_after_error"]:
        out.append(f"  no equilibrium after the events: {d['equilibrium_after_error']}")
    ag = d["agreement"]
    if ag:
        f, e = ag["fitted"], ag["eigenvalue"]
        out.append(f"  fitted mode (matrix pencil) {f['re']:.4f} ± {abs(f['im']):.4f}j (ζ = {f['damping_ratio']:.4f}), "
                   f"critical eigenvalue {e['re']:.4f} ± {abs(e['im']):.4f}j (ζ = {e['damping_ratio']:.4f}): "
                   f"{100 * ag['relative_error']:.2f} % apart")
        out.append(f"  {ag['regime']}")
    elif result.events:
        out.append("  no oscillation to fit after the last event")
    return "\n".join(out)


def study_text(result) -> str:
    """Human-readable summary of a Monte Carlo study."""
    out: list[str] = []
    samples, seed = result.samples, result.seed
    d = result.to_dict(per_sample=False)
    lo, hi = d["probability_ci95"]
    out.append(f"{d['name']}: {samples} samples (seed {seed}), model {d['model']}, tolerances "
               + ", ".join(f"{k} ±{100 * v:g} %" for k, v in d["tolerances"].items()))
    out.append(f"  probability of meeting the constraints: {d['probability']:.4f} "
               f"(95 % interval {lo:.4f} .. {hi:.4f}); {d['passed']} passed, {d['failed']} failed, "
               f"{d['infeasible']} with an infeasible operating point")
    w = d["worst"]
    out.append(f"  worst case: sample {w['sample']} (relative margin {w['relative_margin']:.4g})")
    for k, v in w["factors"].items():
        out.append(f"    {k:<32} x {v:.4f}")
    for sc in w["scenarios"]:
        if not sc["feasible"]:
            out.append(f"    scenario {sc['name']}: infeasible operating point")
            continue
        c = sc["critical"]
        margins = ", ".join(f"{k} {v:.4g}" for k, v in sc["margins"].items())
        out.append(f"    scenario {sc['name']}: critical {c['re']:.4f} ± {c['im']:.4f}j, "
                   f"min ζ {sc['min_damping_ratio']:.4f}; margins {margins}")
    for note in d["notes"]:
        out.append(f"  note: {note}")
    return "\n".join(out)


def verification_lines(v) -> list[str]:
    """The verification of a design: one line, plus one short note where the optional SDP check
    could not conclude.

    The SDP is a second, optional certificate: where its solver is inaccurate (very stiff ``A_r``)
    the exact eigenvalues and the Lyapunov-equation certificate still decide, so an inconclusive SDP
    is a note (its per-scenario statuses are in JSON ``verification.sdp_note``), not a verdict.
    """
    lines = [f"  verification: eigenvalues {'passed' if v.eigenvalues else 'FAILED'}, Lyapunov certificate "
             f"{'passed' if v.certificate else 'FAILED'}"]
    note = getattr(v, "sdp_note", None)
    if v.sdp is True:
        lines[0] += ", SDP certificate passed"
    elif v.sdp is None:
        lines[0] += ", SDP certificate skipped" + (f" ({note})" if note else "")
    elif v.certificate:
        from collections import Counter

        counts = Counter(item.rsplit(": ", 1)[-1] for item in (note or "").split("; ") if item)
        why = ", ".join(f"{k} x{c}" if c > 1 else k for k, c in counts.items()) or "no status"
        lines.append(f"  note: the optional SDP check did not conclude ({why}); the eigenvalues and the "
                     "Lyapunov certificate decide")
    else:
        lines[0] += ", SDP certificate FAILED" + (f" ({note})" if note else "")
    return lines


#: the words of each kind of subproblem (:class:`lvmg_design.design.records.StageStatus`) in the text
_STAGE_WORDS = {"smoothing": "smoothing stages", "epsilon": "ε stages"}


def stages_text(stages) -> str:
    """The subproblems of a solve (:class:`lvmg_design.design.records.StageStatus`) in words: the final
    status and the number of stages, without their labels.

    The spectral rows are one stage at smoothing ``t = 0``: its status alone. A continuation of several
    (smoothing ``t`` down to 0; the ``ssa`` stages in ``ε_rel``, each from the previous answer) reads
    ``Solve_Succeeded (each of 2 smoothing stages)``, or where the statuses differ
    ``Maximum_Iterations_Exceeded (last of 5 ε stages, ε_rel 0.1 to 0.001; before: Solve_Succeeded x4)``
    (consecutive repeats counted). The JSON ``solver.return_status`` keeps every stage's label.
    """
    statuses = [s.return_status for s in stages]
    if len(statuses) <= 1:
        return statuses[0] if statuses else ""
    last = stages[-1]
    word = _STAGE_WORDS.get(last.kind, "stages")
    if last.kind == "epsilon":
        word += f", ε_rel {stages[0].value:g} to {last.value:g}"
    if len(set(statuses)) == 1:
        return f"{statuses[-1]} (each of {len(statuses)} {word})"
    return f"{statuses[-1]} (last of {len(statuses)} {word}; before: {_counted(statuses[:-1])})"


def _counted(items: list[str]) -> str:
    """``a x3, b``: the items, consecutive repeats counted."""
    from itertools import groupby

    out = []
    for item, run in groupby(items):
        n = len(list(run))
        out.append(f"{item} x{n}" if n > 1 else item)
    return ", ".join(out)


def message_text(message) -> str:
    """A solver status, reason or warning for the text: the subproblem statuses of a
    :class:`lvmg_design.design.records.Message` folded (:func:`stages_text`), any other string as it is."""
    from .design.records import Message

    if not isinstance(message, Message):
        return str(message)
    return "".join(message_text(p) if isinstance(p, str) else stages_text(p) if isinstance(p, tuple) else str(p)
                   for p in message.parts)


def design_lines(result: Any) -> list[str]:
    """Summary of a min-Z / max-droop result: status, design table, verification, solver, continuation."""
    out: list[str] = []
    out.append(f"{result.command}: {result.status} (model {result.model}, "
               f"equilibrium {result.equilibrium_method})")
    c = result.constraints
    from .oplimits import constraint_phrases

    out.append(f"  constraints: Re λ <= -{c['min_decay_rate']:g} 1/s, ζ >= {c['min_damping_ratio']:g}"
               + (f", |Δw| <= {c['max_frequency_deviation']:g} rad/s" if c["max_frequency_deviation"] else "")
               + (f", |ΔE| <= {c['max_voltage_deviation']:g} V" if c["max_voltage_deviation"] else "")
               + "".join(f", {p}" for p in constraint_phrases(c)))
    vm, dm = getattr(result, "verify_model", None), getattr(result, "design_model", None)
    if vm:
        why = getattr(result, "verify_model_reason", None) or "design.verify_model"
        out.append(f"  verify_model: {vm} ({why})")
    if vm and (vm != dm or vm == "simplified"):
        out.append(f"  designed with {dm}, verified with {vm}")
    if c.get("min_damping_ratio", 0) > 0 and result.model != "simplified":
        from .constraints import damping_rule_text

        out.append(f"  {damping_rule_text(c.get('damping_modes', 'droop'))}")
    # the design is shown, with its worst point (not-robust) or what the more faithful model finds (optimistic
    # after the cross-fidelity re-check: a design verified in the verification model, issue 25)
    shown = result.status == "not-robust" or getattr(result, "status_in_verify_model", None) not in (None, "optimistic")
    if result.reason and shown:
        out.append(f"  reason: {message_text(result.reason)}")
    elif result.reason:
        out.append(f"  reason: {message_text(result.reason)}")
        out += continuation_lines(result)
        for w in result.warnings:
            out.append(f"  warning: {message_text(w)}")
        return out
    out += _design_table_lines(result)
    if result.critical is not None:
        out += _binding_lines(result.critical)
    out += verification_lines(result.verification)
    out += _solver_lines(result)
    out += continuation_lines(result)
    out += optimality_lines(result)
    if getattr(result, "robust", None) is not None:
        out += robust_lines(result.robust, result.command)
    cc = result.cross_check
    if cc is not None:
        out.append(f"  cross-check with network-dynamic: {cc.get('message', '')}")
    for w in result.warnings:
        out.append(f"  warning: {message_text(w)}")
    return out


def _design_table_lines(result: Any) -> list[str]:
    """The designed DGs (varied ones starred) and the common factor."""
    out = [f"  {'DG':<10}{'Z (ohm)':>11}{'theta (deg)':>13}{'R (ohm)':>11}{'L (mH)':>10}"
           f"{'m (rad/s/W)':>14}{'n (V/var)':>12}"]
    for d in result.dgs:
        mark = "*" if d["varied"] else " "
        out.append(f"  {d['name'] + mark:<10}{d['Z']:>11.5g}{math.degrees(d['theta']):>13.4g}{d['R']:>11.5g}"
                   f"{d['L'] * 1e3:>10.5g}{d['m']:>14.5g}{d['n']:>12.5g}")
    if result.scale is not None:
        out.append(f"  common factor: {result.scale:.6g}")
    return out


def _binding_lines(cr: dict) -> list[str]:
    """The binding constraint (or bound), the constraints also active, the critical mode."""
    bl = cr.get("binding_limit") or {}
    where = bl.get("nearest_constraint", bl) if bl.get("kind") == "design bound" else bl
    out = [f"  binding: {cr['binding']}"
           + (f" in scenario {where['scenario']!r}" if where.get("scenario") else "")
           + (f": {where['text']}" if where.get("text") and bl.get("kind") != "design bound" else "")
           + (f" (nearest constraint: {where['constraint']}, {where.get('text', '')})"
              if bl.get("kind") == "design bound" and where.get("constraint") else "")]
    for a in where.get("also_active", []):
        out.append(f"    also active: {a['constraint']} in scenario {a['scenario']!r}"
                   + (f": {a['text']}" if a.get("text") else ""))
    out.append(f"  critical mode: {cr['re']:.4f} ± {abs(cr['im']):.4f}j (ζ = {cr['damping_ratio']:.4f}) in "
               f"scenario {cr['scenario']!r}" + (f", at the {cr['at']}" if cr.get("at") else ""))
    return out


def _solver_lines(result: Any) -> list[str]:
    """How the design was found: bracketing or IPOPT, the polish, the damping rows."""
    out: list[str] = []
    v = result.verification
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
        status = message_text(s["return_status"])
        out.append(f"  IPOPT: {status}, {s['iterations']} iterations, {s['seconds']:.2f} s "
                   f"({s['variables']} variables, {s['constraints']} constraints; start: {s['start']}; "
                   f"{s.get('formulation')})")
    pol = s.get("polish")
    if pol and pol.get("accepted"):
        out.append(f"  polish onto the exact boundary: objective {pol['objective_before']:.6g} -> "
                   f"{pol['objective_after']:.6g} (along the ray x{pol['ray_factor']:.6g}, {pol['groups_moved']} "
                   f"DG(s) moved alone; {pol['evaluations']} exact evaluations, {pol['seconds']:.2f} s)")
    cp = s.get("coordinate_polish")
    if cp and cp.get("moved"):
        out.append(f"  per-DG polish: objective {cp['objective_before']:.6g} -> {cp['objective_after']:.6g} "
                   f"({', '.join(dict.fromkeys(cp['moved']))} moved alone onto the boundary; {cp['rounds']} "
                   f"round(s), {cp['evaluations']} evaluations, {cp['seconds']:.2f} s)")
    if s.get("damping_rule") not in (None, "every mode", "no damping floor"):
        out.append(f"  damping rows of the NLP: {s['damping_rule']}")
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
            verdict_txt += f", IPOPT stopped: {message_text(st.get('solver_status'))}"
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
            verdict = ("undecided (on the boundary within the eigenvalue accuracy)" if st.get("undecided")
                       else "breaks a constraint" if st["breaks"] else "still FEASIBLE")
            margin = "" if st["margin"] is None else f" (margin {st['margin']:.3g})"
            parts.append(f"{st['dg']} {verdict}{margin}")
    out = [f"  optimality ({result.verify_model}): a {100 * op['step']:g} % better step on one DG alone: "
           + "; ".join(parts)]
    if op.get("multipliers"):
        out.append("  multipliers of the binding constraints: " + ", ".join(
            f"{k} {v:.3g}" for k, v in list(op["multipliers"].items())[:4]))
    cmp_ = op.get("common_scale_comparison")
    if cmp_ and cmp_.get("common_scale") is not None and cmp_.get("per_dg") is not None:
        how = ("" if cmp_.get("common_scale_verified", True) else
               " (bracketed, not verified: it does not beat the per-DG answer, so it cannot replace it)")
        out.append(f"  per DG Σ Z/Σ Z⁰ = {cmp_['per_dg']:.6g} vs common scale {cmp_['common_scale']:.6g}{how}")
    cmp_ = op.get("proportional_comparison")
    if cmp_ and cmp_.get("proportional") is not None and cmp_.get("per_dg") is not None:
        out.append(f"  per DG mean droop factor = {cmp_['per_dg']:.6g} vs proportional {cmp_['proportional']:.6g}")
    return out


def design_text(result) -> str:
    """Human-readable summary of a design result."""
    return "\n".join(design_lines(result))


def robust_lines(block: dict, command: str) -> list[str]:
    """Text lines of the ``robust`` block (the design text)."""
    nom = block["nominal"]
    how = block["ray"]
    if block.get("design") == "nlp":
        how = "per-DG robust NLP from " + (how if block["nlp"].get("start") == "ray" else "the nominal design")
    lines = [f"  robust over the tolerances box ({block['model']}, {how}): "
             f"{'yes' if block['robust'] else 'NO'}; {block['iterations']} iterations, "
             f"{block['evaluations']} exact evaluations, {block['seconds']:.2f} s"]
    what = "sum Z of the varied DGs" if command == "min-Z" else "mean m of the DGs"
    if block.get("cost") is not None:
        lines.append(f"  cost of robustness: {what} {block['objective']:.6g} vs nominal {nom['objective']:.6g} "
                     f"(x{block['cost']:.4f})")
    nlp = block.get("nlp")
    if nlp and nlp.get("accepted"):
        ray = nlp.get("ray_objective_value")
        lines.append(f"  per-DG robust NLP: {nlp['scenario_count']} parameter scenarios with shared variables, "
                     f"{nlp['iterations']} NLP(s) ({nlp['formulation']}, {nlp['status']}); {what} "
                     f"{block['objective']:.6g} vs " + (f"{ray:.6g} along the nominal design's ray" if ray is not None
                                                        else "none along the nominal design's ray (started "
                                                        "from the nominal design)"))
    elif nlp:
        lines.append(f"  per-DG robust NLP not taken ({nlp['status']}): {message_text(nlp['reason'])}")
    w = block["worst"]
    if w["margin"] is not None:
        pts = ", ".join(f"{p} x{f:.3f}" for p, f in w["factors"].items())
        lines.append(f"  worst point found: relative margin {w['margin']:.3g} at {pts}")
    for label, c in (("robust design", block.get("certificate")), ("nominal design", nom.get("certificate"))):
        if c:
            lines.append(f"  certificate ({label}): study of {c['samples']} samples (seed {c['seed']}, {c['model']}): "
                         f"probability {c['probability']:.4f} (95 % interval {c['interval'][0]:.4f} .. "
                         f"{c['interval'][1]:.4f}), {c['failed']} failed")
    if block.get("certificate_note"):
        lines.append(f"  note: {block['certificate_note']}")
    return lines
