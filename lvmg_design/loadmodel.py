"""Voltage characteristics of loads: ZIP and exponential (docs/loads.md), written once.

A load draws ``P_n + jQ_n`` at nominal voltage ``V_n`` (its impedance at ``V_n``, or its {P, Q});
with ``u = V/V_n``:

- ``zip`` with shares ``z + i + p = 1``: ``P(V) = P_n·(z·u² + i·u + p)``, the same for Q;
- ``exponential``: ``P(V) = P_n·u^np``, ``Q(V) = Q_n·u^nq``.

Every fidelity splits a load into its constant-impedance part (the admittance ``z·Y``, so a
series R–L branch keeps its inductor current in network-dynamic) and the rest, a power drawn at
the node that depends on the node voltage magnitude (:func:`nonimpedance_power`). The exponential
type has no impedance part. A load without ``model`` (or with ``z = 1``) is a constant impedance and
every model builds exactly the equations it built before.

Functions take an array back-end ``xp`` (:data:`lvmg_design.ops.NP` or :data:`lvmg_design.ops.CA`),
so the numeric and the symbolic paths share one definition.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .ops import NP
from .spec import Load, Spec


@dataclass(frozen=True)
class LoadPart:
    """The non-impedance part of one load at ``load_scale = 1``.

    ``kind`` ``"zip"``: ``a, b`` are the constant-current and constant-power shares ``i, p``;
    ``"exponential"``: the exponents ``np, nq``. ``Pn``, ``Qn``: the whole load at nominal voltage.
    """

    name: str
    node: str | None
    kind: str
    Pn: float
    Qn: float
    a: float
    b: float
    z: float          # the impedance share (0 for the exponential type)
    tau: float = 1e-3  # s: the voltage its power follows is |v| through this lag (network-dynamic)
    scaled: bool = True   # False: not a load (a GFL unit's constant injection): load_scale does not apply
    count: int = 1        # a GFL class: its units (Pn, Qn are the whole class's)


def impedance_share(load: Load) -> float:
    """The share of ``load`` that is a constant impedance: 1 without ``model``."""
    return 1.0 if load.model is None else load.model.impedance_share


def part_of(load: Load, spec: Spec) -> LoadPart | None:
    """The non-impedance part of ``load`` (``None`` for a constant-impedance load)."""
    if load.is_impedance:
        return None
    S = load.nominal_power(spec.system)
    m = load.model
    if m.type == "zip":
        a, b = m.i or 0.0, m.p or 0.0
    else:
        a, b = m.np_, m.nq
    return LoadPart(load.name, load.node, m.type, S.real, S.imag, float(a), float(b), impedance_share(load),
                    float(m.tau))


def parts(spec: Spec) -> list[LoadPart]:
    """The non-impedance parts of every load of ``spec`` that has one."""
    return [pt for ld in spec.loads if (pt := part_of(ld, spec)) is not None]


def gfl_parts(spec: Spec) -> tuple[LoadPart, ...]:
    """The simplified common-bus form of the GFL units (docs/gfl.md): each class a constant-power
    injection of its set-point (a constant-power "load" of ``−count·(P + jQ)``, not scaled by
    ``load_scale``); the PLL, the current loop and the support droop are not modelled there."""
    return tuple(LoadPart(f"gfl:{g.name}", g.node, "zip", -g.count * g.P, -g.count * g.Q, 0.0, 1.0, 0.0,
                          scaled=False, count=g.count) for g in spec.gfls)


def has_nonimpedance(spec: Spec) -> bool:
    return any(not ld.is_impedance for ld in spec.loads)


def nonimpedance_power(kind: str, Pn, Qn, a, b, u, xp=NP) -> tuple[Any, Any]:
    """``(P, Q)`` of a load's non-impedance part at ``u = V/V_n``.

    zip: ``(P_n, Q_n)·(i·u + p)``; exponential: ``(P_n·u^np, Q_n·u^nq)``.
    """
    if kind == "zip":
        g = a * u + b
        return Pn * g, Qn * g
    return Pn * u**a, Qn * u**b


def nonimpedance_slope(kind: str, Pn, Qn, a, b, u, xp=NP) -> tuple[Any, Any]:
    """``(dP/du, dQ/du)`` of :func:`nonimpedance_power` (its voltage sensitivity, for (27))."""
    if kind == "zip":
        return Pn * a, Qn * a
    return Pn * a * u ** (a - 1), Qn * b * u ** (b - 1)


def bus_power(terms, V, V_n, scale=1.0, xp=NP) -> tuple[Any, Any]:
    """Total non-impedance ``(P, Q)`` of ``terms`` (LoadParts) at voltage ``V``, times ``scale``."""
    P, Q = 0.0, 0.0
    for t in terms:
        p_, q_ = nonimpedance_power(t.kind, t.Pn, t.Qn, t.a, t.b, V / V_n, xp)
        c = scale if t.scaled else 1.0
        P, Q = P + c * p_, Q + c * q_
    return P, Q


def bus_slope(terms, V, V_n, scale=1.0, xp=NP) -> tuple[Any, Any]:
    """``(dP/dV, dQ/dV)`` of :func:`bus_power`."""
    P, Q = 0.0, 0.0
    for t in terms:
        p_, q_ = nonimpedance_slope(t.kind, t.Pn, t.Qn, t.a, t.b, V / V_n, xp)
        c = scale if t.scaled else 1.0
        P, Q = P + c * p_, Q + c * q_
    return P / V_n, Q / V_n


def collapse(at, scenario: str, V_n: float, rtol: float = 1e-4):
    """The loss of the operating point under voltage-dependent loads, as an error to raise.

    ``at(f, start) -> (V, node, u)`` solves the equilibrium with every load times ``f`` (from the
    solution ``start``, or the model's own guess with ``None``) and returns the lowest node voltage,
    its node and the solution; it raises :class:`InfeasibleOperatingPoint` where none exists. The
    load factor ``f* < 1`` at the nose of the P-V curve is bracketed (halving ``f`` until a point
    exists) and bisected to ``rtol``, each solve continued from the last one that converged.

    Returns
    -------
    InfeasibleOperatingPoint
        Naming the node and its voltage at the nose: below that voltage the constant-power (and
        constant-current) load shares have no operating point.
    """
    from .errors import InfeasibleOperatingPoint

    ok, bad, found, start = None, 1.0, None, None
    f = 0.5
    while f > 1e-3:
        try:
            found = at(f, None)
            ok, start = f, found[2]
            break
        except InfeasibleOperatingPoint:
            bad, f = f, f / 2
    if ok is None:
        return InfeasibleOperatingPoint(
            f"scenario {scenario!r}: no operating point even at {f:.2g} of the load", scenario=scenario)
    while bad - ok > rtol * bad:
        mid = 0.5 * (ok + bad)
        try:
            found = at(mid, start)
            ok, start = mid, found[2]
        except InfeasibleOperatingPoint:
            bad = mid
    V, node, _ = found
    where = ("half the nominal voltage, the lowest an accepted operating point may have" if V < 0.51 * V_n
             else "the nose of its P-V curve")
    err = InfeasibleOperatingPoint(
        f"scenario {scenario!r}: no operating point: the constant-power/constant-current load shares "
        f"collapse the voltage at node {node!r}; an operating point exists up to {ok:.1%} of this load, "
        f"where that node is at {V:.4g} V ({V / V_n:.1%} of nominal: {where}); no operating point "
        f"exists with the voltage there below {V:.4g} V",
        scenario=scenario,
    )
    err.node, err.voltage, err.load_factor = node, float(V), float(ok)
    return err
