"""Operating limits an engineer signs off: node voltages, DG loading, frequency band, load served.

Margins from an operating point (:class:`lvmg_design.core.OperatingPoint`) against the optional
``constraints`` of the spec, positive where a limit holds (docs/limits.md):

==========================  ==================================  ===============================================
margin key                  spec field                          margin (at every scenario)
==========================  ==================================  ===============================================
``node voltage (pu)``       ``constraints.node_voltage``        ``min_k min(V_k/V_n − v_min, v_max − V_k/V_n)``
``loading (-)``             ``constraints.max_loading``         ``max_loading − max_i |S_i|/rating_i`` (rated)
``frequency band (rad/s)``  ``constraints.frequency_band``      ``min(w_e − w_min, w_max − w_e)``
``load served (-)``         ``constraints.min_load_served``     ``P_L/P_L,nom − min_load_served``
==========================  ==================================  ===============================================

- The **nodes** are every node of the network models (``equilibrium.nodes``) and every DG terminal
  (the inverter voltage ``E`` behind its coupling: the droop value ``E_s − n·Q``); in the simplified
  model the common load bus (``V_L``) and the DG terminals. ``V_n`` is ``system.nominal_voltage``.
  The analytic equilibrium of the simplified model takes ``V_L = V_n`` by assumption (16): there the
  load bus always sits at 1 pu and only the DG terminals move.
- **Loading** ``|S_i| = sqrt(P_i² + Q_i²)`` is the apparent power of one unit where the inverter
  measures it (the equilibrium ``P``, ``Q``: per unit of a class), over ``dgs[].rating``; DGs without
  a rating are not limited.
- The **frequency band** is on the equilibrium frequency ``w_e`` against absolute values (a grid code's
  band around nominal), in rad/s as every angular frequency of the spec. ``max_frequency_deviation``
  keeps its meaning: ``|w_e − w_s|``, the deviation from the droop set-point.
- **Load served**: the active power the loads draw at the operating point over what they draw at
  nominal voltage (``P_L,nom = p·V_n²·Re Y_L`` of the scenario's load scale, nominal frequency): the
  share of the load a constant-impedance load keeps when the voltage sags.

Each margin is compared with the others (binding limit, worst margin) relative to its natural size
(:func:`scale`), as :func:`lvmg_design.constraints.relative_margins` does for the mode margins.

The same quantities as CasADi expressions of a model's symbolic linearisation give the rows of the
design NLP (:func:`nlp_rows`); a test evaluates both at one point. Computation only: nothing here
prints or writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: margin key -> spec field
FIELDS = {
    "node voltage (pu)": "constraints.node_voltage",
    "loading (-)": "constraints.max_loading",
    "frequency band (rad/s)": "constraints.frequency_band",
    "load served (-)": "constraints.min_load_served",
}

#: the NLP rows hold every limit this far inside (relative to its natural size, :func:`scale`): IPOPT relaxes
#: bounds by ~1e-8 and the verification needs a margin ≥ 0 (measured: a network-static min-Z with node_voltage
#: [0.9, 1.008] ended on 1.008 + 1e-10 and failed it); the one-parameter answers keep the same 1e-6
#: (design.problems.TARGET_MARGIN)
ROW_MARGIN = 1e-6

#: without ``constraints.node_voltage`` a design or check warns when a node leaves this band (pu): the EN 50160
#: band. (The physics guard, lvmg_design.safety.VOLTAGE_BAND = 0.5-1.5 pu, already refuses points beyond it.)
ADVISORY_VOLTAGE_BAND = (0.9, 1.1)
#: without ``constraints.max_loading`` a design or check warns when a rated DG carries more than this
ADVISORY_LOADING = 1.0


@dataclass(frozen=True)
class LimitMargin:
    """One limit's margin at one operating point, and where it is smallest.

    Attributes
    ----------
    key
        The margin key (:data:`FIELDS`).
    margin
        In the key's unit; ``≥ 0`` where the limit holds.
    where
        What binds: ``{"node": ..}``, ``{"dg": ..}``, or ``{}`` for the frequency and the load.
    value
        The quantity reached there (pu, -, rad/s, -).
    bound
        The limit it is measured against (the nearer end of a band).
    """

    key: str
    margin: float
    where: dict = field(default_factory=dict)
    value: float = math.nan
    bound: float = math.nan

    @property
    def field(self) -> str:
        return FIELDS[self.key]

    def to_dict(self) -> dict:
        return {"constraint": self.field, **self.where, "value": self.value, "limit": self.bound,
                "margin": self.margin}

    def text(self) -> str:
        """``node Bus R18 at 0.8998 pu (limit 0.9)``: where and what, in plain words."""
        unit = {"node voltage (pu)": " pu", "frequency band (rad/s)": " rad/s"}.get(self.key, "")
        at = " ".join(f"{k} {v}" if k == "node" else str(v) for k, v in self.where.items())
        what = {"node voltage (pu)": "voltage", "loading (-)": "loading |S|/rating",
                "frequency band (rad/s)": "frequency w_e", "load served (-)": "load served"}[self.key]
        return f"{(at + ' ') if at else ''}{what} {self.value:.5g}{unit} (limit {self.bound:.5g}{unit})"


def any_limit(c: Any) -> bool:
    """Whether ``c`` (``Constraints``) sets any operating limit of this module."""
    return any(getattr(c, f.split(".")[1], None) is not None for f in FIELDS.values())


def scale(key: str, c: Any) -> float:
    """Natural size of a limit's margin (the half-width of a band, the loading limit, ``1 − min`` served)."""
    if key == "node voltage (pu)":
        return (c.node_voltage[1] - c.node_voltage[0]) / 2
    if key == "frequency band (rad/s)":
        return (c.frequency_band[1] - c.frequency_band[0]) / 2
    if key == "loading (-)":
        return c.max_loading
    if key == "load served (-)":
        return max(1.0 - c.min_load_served, 0.01)
    raise KeyError(key)


# -- the quantities at an operating point ---------------------------------------------------------


def _dg_of(spec: Any, unit: str) -> Any:
    """The spec DG of an operating-point entry (``DG1``, a unit ``DG1#2`` of a class, a class ``DG1``)."""
    name = unit.split("#", 1)[0]
    for d in spec.dgs:
        if d.name == name:
            return d
    return None


def node_voltages(op: Any, spec: Any) -> list[tuple[str, float]]:
    """``[(node, V/V_n)]``: every network node (or the common load bus) and every DG terminal."""
    V_n = spec.system.nominal_voltage
    nodes = (op.extra or {}).get("nodes") if getattr(op, "extra", None) else None
    out: list[tuple[str, float]] = []
    if nodes:
        out += [(str(nd["name"]), float(nd["V"]) / V_n) for nd in nodes]
    else:
        out.append(("load bus", float(op.V_L) / V_n))
    out += [(f"{name} terminal", float(e) / V_n) for name, e in zip(op.names, np.ravel(op.E_droop), strict=True)]
    return out


def loadings(op: Any, spec: Any) -> list[tuple[str, float, float]]:
    """``[(DG entry, |S|/rating, |S| in VA)]`` of every rated DG (per unit of a class)."""
    out = []
    for name, P, Q in zip(op.names, np.ravel(op.P), np.ravel(op.Q), strict=True):
        d = _dg_of(spec, name)
        if d is not None and d.rating is not None:
            S = math.hypot(float(P), float(Q))
            out.append((name, S / d.rating, S))
    return out


def nominal_load_power(spec: Any, load_scale: float) -> float:
    """``P_L,nom = p·V_n²·Re Y_L``: what the scenario's loads draw at nominal voltage (and frequency), W."""
    return float(spec.system.p * spec.system.nominal_voltage**2 * spec.load_admittance(load_scale).real)


def _load_scale(spec: Any, scenario: str) -> float:
    for s in spec.scenarios:
        if s.name == scenario:
            return s.load_scale
    raise KeyError(scenario)


def load_served(op: Any, spec: Any) -> float:
    """``P_L/P_L,nom`` at ``op`` (1 where the scenario has no load to serve)."""
    P_nom = nominal_load_power(spec, _load_scale(spec, op.scenario))
    return float(op.P_L) / P_nom if P_nom > 0 else 1.0


def limit_margins(op: Any, spec: Any, c: Any = None) -> dict[str, LimitMargin]:
    """The margin of every limit ``c`` (default ``spec.constraints``) sets, at ``op`` (module docstring)."""
    c = spec.constraints if c is None else c
    out: dict[str, LimitMargin] = {}
    if c.node_voltage is not None:
        lo, hi = c.node_voltage
        best = None
        for name, v in node_voltages(op, spec):
            for m, bound in ((v - lo, lo), (hi - v, hi)):
                if best is None or m < best.margin:
                    best = LimitMargin("node voltage (pu)", m, {"node": name}, v, bound)
        out[best.key] = best
    if c.max_loading is not None:
        rows = loadings(op, spec)
        if rows:
            name, ld, _S = max(rows, key=lambda r: r[1])
            out["loading (-)"] = LimitMargin("loading (-)", c.max_loading - ld, {"dg": name}, ld, c.max_loading)
    if c.frequency_band is not None:
        lo, hi = c.frequency_band
        w = float(op.w_e)
        m, bound = min((w - lo, lo), (hi - w, hi))
        out["frequency band (rad/s)"] = LimitMargin("frequency band (rad/s)", m, {}, w, bound)
    if c.min_load_served is not None:
        share = load_served(op, spec)
        out["load served (-)"] = LimitMargin("load served (-)", share - c.min_load_served, {}, share,
                                             c.min_load_served)
    return out


def observed(op: Any, spec: Any) -> dict:
    """What ``check`` reports whether or not a limit is set: the loading of every rated DG, the lowest and
    highest node voltage (pu), the frequency, the load served."""
    volts = node_voltages(op, spec)
    lo = min(volts, key=lambda r: r[1])
    hi = max(volts, key=lambda r: r[1])
    out: dict = {"node_voltage_min": {"node": lo[0], "V_pu": lo[1]},
                 "node_voltage_max": {"node": hi[0], "V_pu": hi[1]},
                 "frequency": {"w_e": float(op.w_e), "hz": float(op.w_e) / (2 * math.pi)},
                 "load_served": load_served(op, spec)}
    rows = loadings(op, spec)
    if rows:
        out["loading"] = [{"dg": n, "loading": ld, "S": S} for n, ld, S in rows]
    return out


def protective_warnings(op: Any, spec: Any) -> list[str]:
    """Warnings where no limit is set and the operating point overloads a rated DG or takes a node out of
    :data:`ADVISORY_VOLTAGE_BAND` (naming the DG or node and the scenario)."""
    c = spec.constraints
    out = []
    if c.max_loading is None:
        over = [(n, ld) for n, ld, _S in loadings(op, spec) if ld > ADVISORY_LOADING]
        if over:
            out.append(f"scenario {op.scenario!r}: " + ", ".join(f"{n} at {ld:.3g} x its rating" for n, ld in over)
                       + " (no constraints.max_loading set; max_loading: 1.0 keeps every rated DG within it)")
    if c.node_voltage is None:
        lo, hi = ADVISORY_VOLTAGE_BAND
        bad = [(n, v) for n, v in node_voltages(op, spec) if not lo <= v <= hi]
        if bad:
            bad.sort(key=lambda r: abs(r[1] - 1.0), reverse=True)
            shown = ", ".join(f"{n} at {v:.4g} pu" for n, v in bad[:5]) + (
                f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            out.append(f"scenario {op.scenario!r}: {shown}, outside {lo:g}-{hi:g} pu (no constraints.node_voltage "
                       f"set; node_voltage: [{lo:g}, {hi:g}] keeps every node within it)")
    return out


def warnings_of(analysis: Any, spec: Any) -> list[str]:
    """:func:`protective_warnings` of every scenario of an analysis (``AnalysisResult``)."""
    out: list[str] = []
    for s in analysis.scenarios:
        out += protective_warnings(s.op, spec)
    return out


# -- the same limits as rows of the design NLP -------------------------------------------------------


def nlp_rows(spec: Any, scenario: Any, outputs: dict, subs: Any) -> list[tuple[Any, Any, Any, str]]:
    """``[(expr, lb, ub, label)]``: every limit of ``spec.constraints`` as NLP rows of one scenario.

    ``outputs``: the symbolic linearisation's quantities (CasADi): ``w_e``, ``E`` (droop value, per
    entry), ``P``, ``Q`` (per entry: per unit, or per class of the class path), ``V_nodes`` (network
    node magnitudes) or ``V_L`` (simplified), ``P_L`` (load power). ``subs`` maps an expression onto the
    NLP's scaled unknowns. Each row is scaled to order one (by the limit's natural size). A quantity a
    model does not give (a model without ``P_L``) leaves its row out; the verification still judges it
    through :func:`limit_margins`.
    """
    import casadi as ca

    c = spec.constraints
    V_n = spec.system.nominal_voltage
    rows: list[tuple[Any, Any, Any, str]] = []
    if c.node_voltage is not None:
        lo, hi = c.node_voltage
        parts = [ca.SX(outputs["E"])]
        if outputs.get("V_nodes") is not None:
            parts.append(ca.SX(outputs["V_nodes"]))
        elif outputs.get("V_L") is not None:
            parts.append(ca.SX(outputs["V_L"]))
        v = subs(ca.vertcat(*parts)) / V_n
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        rows.append(((v - mid) / half, -1.0 + ROW_MARGIN, 1.0 - ROW_MARGIN, "constraints.node_voltage"))
    if c.max_loading is not None and outputs.get("P") is not None:
        P, Q = subs(ca.SX(outputs["P"])), subs(ca.SX(outputs["Q"]))
        ratings = _entry_ratings(spec, P.numel())
        idx = [k for k, r in enumerate(ratings) if r is not None]
        if idx:
            r = ca.DM([ratings[k] for k in idx])
            ld2 = (P[idx] ** 2 + Q[idx] ** 2) / (r**2)              # (|S|/rating)², smooth at S = 0
            rows.append((ld2 / c.max_loading**2, -np.inf, (1.0 - ROW_MARGIN) ** 2, "constraints.max_loading"))
    if c.frequency_band is not None:
        lo, hi = c.frequency_band
        w = subs(ca.SX(outputs["w_e"]))
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        rows.append(((w - mid) / half, -1.0 + ROW_MARGIN, 1.0 - ROW_MARGIN, "constraints.frequency_band"))
    if c.min_load_served is not None and outputs.get("P_L") is not None:
        P_nom = nominal_load_power(spec, scenario.load_scale)
        if P_nom > 0:
            share = subs(ca.SX(outputs["P_L"])) / P_nom
            lo = c.min_load_served + ROW_MARGIN * scale("load served (-)", c)
            rows.append((share, lo, np.inf, "constraints.min_load_served"))
    return rows


def _entry_ratings(spec: Any, n: int) -> list[float | None]:
    """Rating of each entry of the NLP's per-entry outputs: per spec DG (class path) or per unit."""
    if n == len(spec.dgs):
        return [d.rating for d in spec.dgs]
    return [d.rating for d in spec.dgs for _ in range(d.count)]


# -- plain words for output -----------------------------------------------------------------------


def constraint_phrases(c: dict) -> list[str]:
    """The operating limits of a constraints dump (``Constraints.model_dump()``) in plain words."""
    out = []
    if c.get("node_voltage") is not None:
        lo, hi = c["node_voltage"]
        out.append(f"{lo:g} <= V/V_n <= {hi:g} pu at every node")
    if c.get("max_loading") is not None:
        out.append(f"|S|/rating <= {c['max_loading']:g}")
    if c.get("frequency_band") is not None:
        lo, hi = c["frequency_band"]
        out.append(f"{lo:.6g} <= w_e <= {hi:.6g} rad/s ({lo / (2 * math.pi):.4g}-{hi / (2 * math.pi):.4g} Hz)")
    if c.get("min_load_served") is not None:
        out.append(f"load served >= {c['min_load_served']:g}")
    return out


def observed_lines(obs: dict) -> list[str]:
    """``check``'s report of the loading of every rated DG and the node-voltage range (no verdict)."""
    out = []
    if obs.get("loading"):
        out.append("  loading |S|/rating: " + ", ".join(f"{r['dg']} {r['loading']:.3g}" for r in obs["loading"]))
    if obs.get("node_voltage_min"):
        lo, hi = obs["node_voltage_min"], obs["node_voltage_max"]
        out.append(f"  node voltages {lo['V_pu']:.4g} pu ({lo['node']}) .. {hi['V_pu']:.4g} pu ({hi['node']}); "
                   f"load served {obs['load_served']:.4g}; frequency {obs['frequency']['hz']:.5g} Hz")
    return out


# -- the binding limit of a verified design ------------------------------------------------------------

#: the kind of each margin of :func:`lvmg_design.constraints.evaluate`, as the outputs name it
KIND = {"decay (1/s)": "mode", "damping (-)": "mode", "frequency (rad/s)": "frequency deviation",
        "voltage (V)": "voltage deviation", "node voltage (pu)": "node voltage", "loading (-)": "loading",
        "frequency band (rad/s)": "frequency", "load served (-)": "load served"}


def _dgs_of_states(states, dg_names) -> list[str]:
    """The DGs a list of state names belongs to (``DG1.phi``, ``coupling.DG1.i_d``, a unit ``DG1#2.w``)."""
    out: list[str] = []
    for s in states:
        for part in s.split("."):
            name = part.split("#", 1)[0]
            if name in dg_names and name not in out:
                out.append(name)
    return out


def _mode_of(analysis_scenario, critical: dict):
    """The mode of an analysed scenario that a ``critical`` dict (re, im) names (nearest)."""
    lam = complex(critical["re"], abs(critical["im"]))
    modes = list(analysis_scenario.modal.modes)
    return min(modes, key=lambda m: abs(complex(m.re, abs(m.im)) - lam)) if modes else None


def binding_detail(check, analysis_scenario, spec, c, constraint_of: dict, key: str | None = None) -> dict:
    """What binds in one verified scenario, named: a mode (its DGs and dominant states), a node voltage
    (the node), a loading (the DG), the frequency (band or deviation), the load served.

    ``check``: the scenario's :class:`lvmg_design.constraints.ScenarioCheck`; ``constraint_of``: margin key
    -> spec field; ``key``: the margin to describe (default the scenario's binding one).
    """
    key = check.binding if key is None else key
    out: dict = {"constraint": constraint_of.get(key, key), "kind": KIND.get(key, key), "scenario": check.scenario,
                 "margin": check.margins[key]}
    if key in check.limits:
        lm = check.limits[key]
        out.update({**lm.where, "value": lm.value, "limit": lm.bound})
        out["text"] = lm.text()
    elif KIND.get(key) == "mode":
        cr = check.critical
        out["mode"] = {k: cr[k] for k in ("re", "im", "damping_ratio")}
        mode = _mode_of(analysis_scenario, cr) if analysis_scenario is not None else None
        states = mode.dominant(3) if mode is not None and mode.participation else []
        out["states"] = list(states)
        out["dgs"] = _dgs_of_states(states, set(spec.dg_names))
        what = "damping ratio" if key == "damping (-)" else "decay rate"
        out["text"] = (f"mode {cr['re']:.4g} ± {abs(cr['im']):.4g}j ({what}"
                       + (f"; {', '.join(out['dgs'])}" if out["dgs"] else "")
                       + (f"; states {', '.join(states)}" if states else "") + ")")
    elif key == "voltage (V)" and analysis_scenario is not None:
        op = analysis_scenario.op
        dev = np.abs(np.asarray(op.E_droop, float) - spec.system.E_s)
        j = int(np.argmax(dev))
        out.update(dg=op.names[j], value=float(dev[j]), limit=c.max_voltage_deviation)
        out["text"] = f"{op.names[j]} |E - E_s| {dev[j]:.6g} V (limit {c.max_voltage_deviation:.6g} V)"
    elif key == "frequency (rad/s)" and analysis_scenario is not None:
        dw = abs(float(analysis_scenario.op.w_e) - spec.system.w_s)
        out.update(value=dw, limit=c.max_frequency_deviation)
        out["text"] = f"|w_e - w_s| {dw:.6g} rad/s (limit {c.max_frequency_deviation:.6g} rad/s)"
    return out


#: a constraint whose relative margin at a design answer is at most this is reported as active too
#: (``binding_limit.also_active``): the answers sit 1e-7-1e-6 of the natural size inside every active
#: constraint (ROW_MARGIN, TARGET_MARGIN, the certificates' margin), far below this
ACTIVE = 1e-4

#: the margins of the modes (the others are limits on the operating point)
MODE_MARGINS = ("decay (1/s)", "damping (-)")


def critical_and_binding(ver, spec, c, constraint_of: dict, scale_of) -> dict:
    """``critical`` of a design answer: the critical mode over every scenario (smallest decay or damping
    margin relative to its size) with its scenario, plus ``binding`` (the spec field of the constraint with
    the smallest relative margin over every scenario) and ``binding_limit`` (:func:`binding_detail`).

    ``scale_of(key, c)``: the natural size of each margin (:func:`lvmg_design.constraints.margin_scale`).
    """

    def rel(s, keys) -> float:
        return min(s.check.margins[k] / scale_of(k, c) for k in keys)

    s_b = min(ver.scenarios, key=lambda s: rel(s, [s.check.binding]))
    s_c = min(ver.scenarios, key=lambda s: rel(s, MODE_MARGINS))
    by_name = {a.name: a for a in getattr(ver.analysis, "scenarios", ())}
    detail = binding_detail(s_b.check, by_name.get(s_b.scenario), spec, c, constraint_of)
    # other constraints active at the answer too (several bind at once: a mode and a loading, say)
    also = []
    for s in ver.scenarios:
        for k in s.check.margins:
            if (s is s_b and k == s.check.binding) or not 0 <= s.check.margins[k] / scale_of(k, c) <= ACTIVE:
                continue
            d = binding_detail(s.check, by_name.get(s.scenario), spec, c, constraint_of, key=k)
            also.append({x: d[x] for x in ("constraint", "kind", "scenario", "margin", "text", "node", "dg")
                         if x in d})
    if also:
        detail["also_active"] = also
    return {**s_c.check.critical, "scenario": s_c.scenario, "binding": detail["constraint"],
            "binding_limit": detail}


def design_warnings(ver) -> list[str]:
    """The protective warnings of a verification's scenarios (:func:`protective_warnings`), once each."""
    return list(dict.fromkeys(w for s in ver.scenarios for w in getattr(s.check, "warnings", ())))
