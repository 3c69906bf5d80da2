"""Nonlinear models for time-domain simulation: the interface every fidelity provides.

``model.nonlinear(scenario) -> NonlinearModel``: an explicit ODE ``dx/dt = f(x, p)`` written in
CasADi, in a frame rotating at the equilibrium frequency ``w_e`` of the scenario (so that the
equilibrium ``x0`` is a fixed point: ``f(x0, p0) = 0``), and an ``outputs(x, p)`` function with
the quantities users look at (per-DG frequency, voltage, powers and node voltages).

The parameter vector ``p`` holds what events change, named by one convention shared by every
model (:data:`PARAMETER_KINDS`), so that :mod:`lvmg_design.simulate` can compute ``p`` for any
model from a (modified) spec with :func:`parameter_values`:

==========================  ======  ===============================================================
name                        unit    meaning
==========================  ======  ===============================================================
``load_scale``              -       factor on every load admittance (as a scenario's load_scale)
``load.NAME.G``             S       conductance of load NAME (``Y = G − jB``, reactance at w_n)
``load.NAME.B``             S       susceptance of load NAME (> 0 inductive)
``load.NAME.R``             ohm     series resistance of load NAME (``1/Y``)
``load.NAME.L``             H       series inductance of load NAME (``Im(1/Y)/w_n``, may be < 0)
``load.NAME.Pn``, ``.Qn``   W, var  what load NAME draws at nominal voltage (its non-impedance part:
                                    docs/loads.md; the shares and exponents are fixed by the spec)
``UNIT.R``, ``UNIT.L``      ohm, H  coupling of DG unit UNIT (``Z = R + jωL``)
``UNIT.m``, ``UNIT.n``      ...     droop gains (rad/s per W, V per var)
``UNIT.w_f``                rad/s   power filter cut-off
``UNIT.online``             -       1 connected, 0 disconnected (its current is zero)
``E_s``                     V       droop voltage set-point (system)
``w_s``                     rad/s   droop frequency set-point (system)
``line.NAME.R``, ``.L``     ohm, H  line NAME (network models)
``UNIT.Kpv`` … ``UNIT.F``   ...     inner loops and LC filter of a DG with ``inner:`` (``Lf``,
                                    ``rLf``, ``Cf``, ``Kpv``, ``Kiv``, ``Kpc``, ``Kic``, ``F``;
                                    the ``detailed`` model)
``GFL.P``, ``GFL.Q``        W, var  set-point of grid-following unit GFL (``NAME#k`` with count > 1)
``GFL.online``              -       1 connected, 0 disconnected (no current)
==========================  ======  ===============================================================

``UNIT`` is the DG name, or ``NAME#k`` for the k-th unit of a DG with ``count > 1`` (as in
:class:`lvmg_design.models.simplified.CommonBus`). A model uses the subset it needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .spec import Spec

UNIT_KINDS = ("R", "L", "m", "n", "w_f", "online")
INNER_KINDS = ("Lf", "rLf", "Cf", "Kpv", "Kiv", "Kpc", "Kic", "F")   # units with inner: only
LOAD_KINDS = ("G", "B", "R", "L", "Pn", "Qn")
LINE_KINDS = ("R", "L")
GLOBAL_PARAMS = ("load_scale", "E_s", "w_s")
PARAMETER_KINDS = {"unit": UNIT_KINDS, "load": LOAD_KINDS, "line": LINE_KINDS, "global": GLOBAL_PARAMS}


@dataclass(frozen=True)
class NonlinearModel:
    """An explicit nonlinear ODE of the microgrid, ready to integrate.

    Attributes
    ----------
    model, scenario
        Fidelity name and scenario the equilibrium belongs to.
    f
        CasADi ``Function("f", [x, p], [dxdt])`` with inputs named ``x``, ``p`` and output
        ``ode``: the right-hand side in the frame rotating at ``w_e``.
    outputs
        CasADi ``Function("outputs", [x, p], [w, E, P, Q, V])``: per unit (in ``units`` order)
        the frequency ``w`` (rad/s, absolute, not relative to the frame), the droop voltage
        ``E`` (V, peak phase-neutral), the measured active and reactive powers ``P`` (W) and
        ``Q`` (var) (0 when the unit is offline); ``V`` (V) the voltage magnitude of every node
        in ``nodes`` order.
    x0, p0
        Equilibrium state and the parameters it belongs to: ``f(x0, p0) = 0``.
    states, params
        Names of the entries of ``x`` and ``p`` (params follow the module's convention).
    units, nodes
        Names of the DG units and of the nodes whose voltages ``outputs`` returns.
    w_e
        Frame frequency (rad/s): the equilibrium frequency of the scenario.
    notes
        Modelling remarks the report should show (e.g. an added shunt resistance).
    """

    model: str
    scenario: str
    f: Any
    outputs: Any
    x0: np.ndarray
    p0: np.ndarray
    states: tuple[str, ...]
    params: tuple[str, ...]
    units: tuple[str, ...]
    nodes: tuple[str, ...]
    w_e: float
    notes: tuple[str, ...] = field(default_factory=tuple)

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in ``p``."""
        return self.params.index(name)

    def rhs(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``f(x, p)`` as a numpy vector."""
        return np.asarray(self.f(x, p), dtype=float).ravel()

    def jacobian(self, x: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
        """``∂f/∂x`` by CasADi's automatic differentiation (at ``x0, p0`` by default)."""
        import casadi as ca

        xs = ca.MX.sym("x", len(self.states))
        ps = ca.MX.sym("p", len(self.params))
        J = ca.Function("J", [xs, ps], [ca.jacobian(self.f(xs, ps), xs)])
        x = self.x0 if x is None else x
        p = self.p0 if p is None else p
        return np.asarray(J(x, p), dtype=float)


def unit_names(spec: Spec) -> list[tuple[str, str]]:
    """``(unit, dg)`` pairs in CommonBus order: a DG with count k gives ``NAME#1..NAME#k``."""
    out = []
    for d in spec.dgs:
        for k in range(d.count):
            out.append((d.name if d.count == 1 else f"{d.name}#{k + 1}", d.name))
    return out


def gfl_unit_names(spec: Spec) -> list[tuple[str, str]]:
    """``(unit, gfl)`` pairs of the grid-following units: a GFL with count k gives ``NAME#1..NAME#k``."""
    return [(g.name if g.count == 1 else f"{g.name}#{k + 1}", g.name) for g in spec.gfls for k in range(g.count)]


def parameter_values(spec: Spec, load_scale: float, online: dict[str, bool] | None = None) -> dict[str, float]:
    """Every parameter of the convention above, computed from ``spec`` (SI).

    ``online`` maps unit names to their connection state (default: all connected). Units of
    the spec that ``online`` does not name are connected.
    """
    online = online or {}
    w_n = spec.system.nominal_frequency
    values: dict[str, float] = {"load_scale": float(load_scale), "E_s": spec.system.E_s,
                                "w_s": spec.system.w_s}
    for ld in spec.loads:
        Y = ld.admittance(spec.system)
        z = 1.0 / Y
        S = ld.nominal_power(spec.system)
        values.update({f"load.{ld.name}.G": Y.real, f"load.{ld.name}.B": -Y.imag,
                       f"load.{ld.name}.R": z.real, f"load.{ld.name}.L": z.imag / w_n,
                       f"load.{ld.name}.Pn": S.real, f"load.{ld.name}.Qn": S.imag})
    for ln in spec.lines:
        values.update({f"line.{ln.name}.R": ln.R, f"line.{ln.name}.L": ln.inductance(w_n)})
    by_name = {d.name: d for d in spec.dgs}
    for unit, dg in unit_names(spec):
        d = by_name[dg]
        z = d.coupling.impedance(w_n)
        values.update({f"{unit}.R": z.real, f"{unit}.L": z.imag / w_n, f"{unit}.m": d.m,
                       f"{unit}.n": d.n, f"{unit}.w_f": spec.w_f(d),
                       f"{unit}.online": 1.0 if online.get(unit, True) else 0.0})
        if d.inner is not None:
            values.update({f"{unit}.{k}": float(getattr(d.inner, k)) for k in INNER_KINDS})
    by_gfl = {g.name: g for g in spec.gfls}
    for unit, name in gfl_unit_names(spec):
        g = by_gfl[name]
        values.update({f"{unit}.P": g.P, f"{unit}.Q": g.Q, f"{unit}.online": 1.0 if online.get(unit, True) else 0.0})
    return values


def parameter_vector(spec: Spec, params: tuple[str, ...], load_scale: float,
                     online: dict[str, bool] | None = None) -> np.ndarray:
    """``p`` in the order of ``params`` (a model's parameter names), from ``spec``.

    Raises
    ------
    KeyError
        A name outside the convention (a programming error in the model).
    """
    values = parameter_values(spec, load_scale, online)
    missing = [n for n in params if n not in values]
    if missing:
        raise KeyError(f"parameters outside the naming convention of lvmg_design.dynamics: {missing}")
    return np.array([values[n] for n in params], dtype=float)
