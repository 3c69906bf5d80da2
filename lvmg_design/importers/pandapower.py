"""A pandapower network (buses, lines, loads) -> an lvmg-design spec with DGs at named buses.

Only pandapower's documented element tables are read (``net.bus``: ``name``, ``vn_kv``,
``in_service``; ``net.line``: ``from_bus``, ``to_bus``, ``length_km``, ``r_ohm_per_km``,
``x_ohm_per_km``, ``c_nf_per_km``, ``parallel``, ``in_service``; ``net.load``: ``bus``, ``p_mw``,
``q_mvar``, ``scaling``, ``in_service``; ``net.switch``: ``bus``, ``element``, ``et``, ``closed``;
``net.f_hz``), so any object with those pandas DataFrames works; pandapower itself is only
needed to build or read a net (the optional extra ``lvmg-design[pandapower]``).

The islanded feeder is the part of the network reachable from the DG buses over in-service
lines and closed bus-bus switches (transformers, external grids and generators end it). Loads
become constant-impedance P/Q loads at nominal voltage; line shunt capacitance is neglected (the
output says so where it is non-zero). Each DG gets droops in per unit of its rating
(``m = m_pu·ω_n/S``, ``n = n_pu·V_n/S``: the frequency and voltage drop at rated power) and a
coupling impedance in per unit of its base ``Z_base = p·V_n²/S`` (:mod:`lvmg_design.perunit`, the
conversion the spec's ``m_pu``, ``n_pu``, ``coupling: {R_pu, X_pu}`` use too). The set-points sit half a
droop above nominal (``E_s = V_n·(1 + n_pu/2)``, ``ω_s = ω_n·(1 + m_pu/2)``), so that frequency
and voltage are near nominal at half load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import SpecError
from ..perunit import coupling_si, droop_si


@dataclass(frozen=True)
class DGPlacement:
    """A DG to place: at ``bus`` (name or index), with ``rating`` in VA."""

    bus: str
    rating: float
    name: str | None = None


def _bus_names(net) -> dict[int, str]:
    names: dict[int, str] = {}
    used: set[str] = set()
    for idx, row in net.bus.iterrows():
        raw = row.get("name")
        name = str(raw) if isinstance(raw, str) and raw.strip() else f"bus{idx}"
        if name in used:
            name = f"{name} ({idx})"
        used.add(name)
        names[int(idx)] = name
    return names


def _in_service(row) -> bool:
    value = row.get("in_service", True)
    return bool(True if value is None or (isinstance(value, float) and math.isnan(value)) else value)


def spec_from_pandapower(net: Any, dgs: list[DGPlacement], *, name: str = "pandapower-feeder",
                         m_pu: float = 0.01, n_pu: float = 0.05, coupling_pu: tuple[float, float] = (0.02, 0.1),
                         power_filter_cutoff: float = 2 * math.pi * 5.0, phases: int = 3,
                         loads: str = "impedance") -> tuple[dict, list[str]]:
    """Build a spec (as a dict ready for YAML) from a pandapower net.

    Parameters
    ----------
    net
        A pandapower net, or any object with its ``bus``, ``line``, ``load`` (and optionally
        ``switch``) DataFrames and ``f_hz``.
    dgs
        Where the DGs go and their ratings (VA).
    m_pu, n_pu
        Droops in per unit: frequency drop ``m_pu·ω_n`` and voltage drop ``n_pu·V_n`` at rated
        power (proportional sharing, ``m, n ∝ 1/rating``).
    coupling_pu
        Coupling ``(r, x)`` in per unit of each DG's base impedance ``p·V_n²/S``.
    loads
        ``"impedance"`` (default): every load a constant impedance drawing its P, Q at nominal
        voltage; ``"net"``: the net's own voltage characteristic, ``model: {z, i, p}`` from
        ``const_z_percent``, ``const_i_percent`` (pandapower 3: ``const_z_p_percent``,
        ``const_i_p_percent``), the rest constant power as in pandapower's power flow
        (docs/loads.md).

    Returns
    -------
    (spec, notes)
        The spec data and plain-words notes on what was left out.

    Raises
    ------
    SpecError
        A DG bus does not exist, the DG buses are not connected, or the feeder mixes voltages.
    """
    if not dgs:
        raise SpecError([("--dg", "name at least one bus to place a DG at")])
    if loads not in ("impedance", "net"):
        raise SpecError([("--loads", f"expected impedance or net, got {loads!r}")])
    names = _bus_names(net)
    by_name = {v: k for k, v in names.items()}
    notes: list[str] = []

    def bus_index(label: str, field: str) -> int:
        if label in by_name:
            return by_name[label]
        if str(label).isdigit() and int(label) in names:
            return int(label)
        known = ", ".join(list(by_name)[:12]) + (", ..." if len(by_name) > 12 else "")
        raise SpecError([(field, f"no bus named {label!r} in the network (known: {known})")])

    dg_bus = [bus_index(d.bus, f"--dg[{i}]") for i, d in enumerate(dgs)]
    # graph over in-service lines and closed bus-bus switches
    open_lines = set()
    bus_links: list[tuple[int, int]] = []
    switch = getattr(net, "switch", None)
    if switch is not None and len(switch):
        for _, sw in switch.iterrows():
            closed = bool(sw.get("closed", True))
            if sw.get("et") == "l" and not closed:
                open_lines.add(int(sw["element"]))
            elif sw.get("et") == "b" and closed:
                bus_links.append((int(sw["bus"]), int(sw["element"])))
    lines = []
    for idx, ln in net.line.iterrows():
        if not _in_service(ln) or int(idx) in open_lines:
            continue
        lines.append((int(idx), ln))
    adj: dict[int, set[int]] = {k: set() for k in names}
    for _, ln in lines:
        a, b = int(ln["from_bus"]), int(ln["to_bus"])
        adj[a].add(b)
        adj[b].add(a)
    for a, b in bus_links:
        adj[a].add(b)
        adj[b].add(a)
    reach, stack = {dg_bus[0]}, [dg_bus[0]]
    while stack:
        for nb in adj[stack.pop()] - reach:
            reach.add(nb)
            stack.append(nb)
    for i, b in enumerate(dg_bus):
        if b not in reach:
            raise SpecError([(f"--dg[{i}]", f"bus {names[b]!r} is not connected by lines to bus "
                              f"{names[dg_bus[0]]!r}; an islanded feeder is one connected network")])
    vn = {float(net.bus.loc[b, "vn_kv"]) for b in reach}
    if len(vn) != 1:
        raise SpecError([("--dg", f"the feeder reached from the DG buses mixes nominal voltages {sorted(vn)} kV")])
    vn_kv = vn.pop()
    V_n = vn_kv * 1e3 * math.sqrt(2) / (math.sqrt(3) if phases == 3 else 1.0)   # peak phase-neutral
    f_hz = float(getattr(net, "f_hz", 50.0) or 50.0)
    w_n = 2 * math.pi * f_hz

    spec_lines = []
    with_c = []
    for idx, ln in lines:
        a, b = int(ln["from_bus"]), int(ln["to_bus"])
        if a not in reach:
            continue
        par = float(ln.get("parallel", 1) or 1)
        length = float(ln["length_km"])
        label = ln.get("name")
        label = str(label) if isinstance(label, str) and label.strip() else f"line{idx}"
        spec_lines.append({"name": label, "from": names[a], "to": names[b],
                           "R": float(ln["r_ohm_per_km"]) * length / par,
                           "X": float(ln["x_ohm_per_km"]) * length / par})
        if float(ln.get("c_nf_per_km", 0.0) or 0.0) > 0:
            with_c.append(label)
    for a, b in bus_links:
        if a in reach:
            spec_lines.append({"name": f"switch {names[a]}-{names[b]}", "from": names[a], "to": names[b],
                               "R": 0.0, "X": 0.0})
    if with_c:
        notes.append(f"line shunt capacitance neglected on {len(with_c)} line(s) ({', '.join(with_c[:5])}"
                     f"{', ...' if len(with_c) > 5 else ''})")
    load_model, spec_loads, differ = loads, [], []
    skipped = 0
    for idx, ld in net.load.iterrows():
        if int(ld["bus"]) not in reach:
            continue
        if not _in_service(ld):
            skipped += 1
            continue
        scaling = float(ld.get("scaling", 1.0) if ld.get("scaling") is not None else 1.0)
        P = float(ld["p_mw"]) * 1e6 * scaling
        Q = float(ld["q_mvar"]) * 1e6 * scaling
        if P == 0 and Q == 0:
            continue
        label = ld.get("name")
        label = str(label) if isinstance(label, str) and label.strip() else f"load{idx}"
        entry = {"name": label, "node": names[int(ld["bus"])], "P": P, "Q": Q}
        if load_model == "net":
            entry["model"] = _zip_of(ld, idx, differ)
        spec_loads.append(entry)
    if skipped:
        notes.append(f"{skipped} load(s) out of service left out")
    if load_model == "net":
        notes.append("loads with the net's voltage characteristic: constant-impedance and constant-current "
                     "shares from const_z/const_i percent, the rest constant power")
        if differ:
            notes.append(f"{len(differ)} load(s) give other shares for Q than for P ({', '.join(differ[:5])}"
                         f"{', ...' if len(differ) > 5 else ''}); the P shares are used for both")
    else:
        notes.append("loads modelled as constant impedance drawing their P, Q at nominal voltage")
    spec_dgs = []
    r_pu, x_pu = coupling_pu
    for i, (d, b) in enumerate(zip(dgs, dg_bus, strict=True)):
        S = float(d.rating)
        if not S > 0:
            raise SpecError([(f"--dg[{i}]", f"rating must be positive, got {d.rating!r}")])
        m, n = droop_si(m_pu, n_pu, S, w_n, V_n)          # the spec's m_pu, n_pu: the same conversion
        R, X = coupling_si(r_pu, x_pu, S, V_n, phases)
        spec_dgs.append({
            "name": d.name or f"DG{i + 1}", "node": names[b], "rating": S,
            "m": m, "n": n, "coupling": {"R": R, "X": X},
        })
    spec = {
        "name": name,
        "system": {"phases": phases, "nominal_voltage": V_n, "nominal_frequency": w_n,
                   "voltage_setpoint": V_n * (1 + n_pu / 2), "frequency_setpoint": w_n * (1 + m_pu / 2),
                   "power_filter_cutoff": power_filter_cutoff},
        "dgs": spec_dgs, "loads": spec_loads, "lines": spec_lines,
        "analysis": {"model": "network-dynamic"},
    }
    return spec, notes


def _percent(row, *names: str) -> float:
    for key in names:
        value = row.get(key)
        if value is not None and not (isinstance(value, float) and math.isnan(value)):
            return float(value)
    return 0.0


def _zip_of(row, idx, differ: list[str]) -> dict:
    """``{z, i, p}`` of a pandapower load row (percent of P; the rest constant power)."""
    z = _percent(row, "const_z_p_percent", "const_z_percent")
    i = _percent(row, "const_i_p_percent", "const_i_percent")
    zq = _percent(row, "const_z_q_percent", "const_z_percent")
    iq = _percent(row, "const_i_q_percent", "const_i_percent")
    if not (0 <= z <= 100 and 0 <= i <= 100 and z + i <= 100 + 1e-9):
        raise SpecError([(f"load[{idx}].const_z_percent", f"constant-impedance {z:g} % and constant-current "
                          f"{i:g} % must be shares in 0..100 % with a sum of at most 100 %")])
    if (zq, iq) != (z, i):
        differ.append(str(row.get("name") or f"load{idx}"))
    z, i = z / 100, i / 100
    return {"z": z, "i": i, "p": max(0.0, 1.0 - z - i)}


def load_net(source: str):
    """A pandapower net from a JSON file (``pandapower.to_json``) or ``networks:FUNCTION``."""
    try:
        import pandapower
        import pandapower.networks
    except ImportError:
        raise SpecError([("SOURCE", "pandapower is not installed; pip install 'lvmg-design[pandapower]'")]) from None
    if source.startswith("networks:"):
        fn = getattr(pandapower.networks, source.split(":", 1)[1], None)
        if not callable(fn):
            raise SpecError([("SOURCE", f"pandapower.networks has no function {source.split(':', 1)[1]!r}")])
        return fn()
    try:
        return pandapower.from_json(source)
    except FileNotFoundError:
        raise SpecError([("SOURCE", f"file not found: {source}")]) from None
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad input file
        raise SpecError([("SOURCE", f"cannot read a pandapower net from {source} ({type(exc).__name__})")]) from None


def rating_warnings(spec: dict) -> list[str]:
    """Plain-words warnings on an imported spec: DG ratings that cannot carry the feeder's load.

    Compares the sum of the DG ratings (VA) with the apparent power of the total load
    ``|ΣP + jΣQ|`` at nominal voltage; a rating is in VA unless it has a unit (``'Bus R11:30'``
    is 30 VA, ``'Bus R11:30 kVA'`` 30 kVA).
    """
    P = sum(float(ld.get("P") or 0.0) for ld in spec.get("loads", []))
    Q = sum(float(ld.get("Q") or 0.0) for ld in spec.get("loads", []))
    S_load = math.hypot(P, Q)
    ratings = [float(d["rating"]) for d in spec.get("dgs", []) if d.get("rating")]
    S_dg = sum(ratings)
    out = []
    if S_load > 0 and S_dg < S_load:
        smallest = min(spec["dgs"], key=lambda d: d.get("rating") or math.inf)
        out.append(
            f"the DG ratings sum to {S_dg / 1e3:.4g} kVA, below the feeder load of {S_load / 1e3:.4g} kVA "
            f"(P {P / 1e3:.4g} kW, Q {Q / 1e3:.4g} kvar): the DGs cannot carry it, they would run at "
            f"{S_load / max(S_dg, 1e-300):.3g} times their ratings; a rating without a unit is in VA "
            f"({smallest['name']} has {smallest['rating']:g} VA; write e.g. '30 kVA')"
        )
    share = S_load / max(len(ratings), 1)
    for d in spec.get("dgs", []):
        S = float(d.get("rating") or 0.0)
        if out == [] and 0 < S < 1e-2 * share:
            out.append(f"{d['name']} is rated {S:g} VA, under 1 % of an even share of the load "
                       f"({share / 1e3:.4g} kVA): a rating without a unit is in VA (write e.g. '{S:g} kVA')")
    return out


def parse_placements(items: list[str], field: str) -> list[DGPlacement]:
    """``BUS:RATING`` requests (``"Bus R1:200 kVA"``) as placements; errors name ``field[i]``."""
    from ..errors import SpecError
    from ..units import to_si

    placements = []
    for i, item in enumerate(items):
        bus, sep, rating = item.rpartition(":")
        if not sep or not bus:
            raise SpecError([(f"{field}[{i}]", f"expected BUS:RATING, got {item!r}")])
        try:
            S = to_si(rating.strip(), "apparent_power")
        except (ValueError, TypeError) as exc:
            raise SpecError([(f"{field}[{i}]", f"rating {rating!r}: {exc}")]) from None
        placements.append(DGPlacement(bus=bus.strip(), rating=S))
    return placements
