"""simulate: nonlinear time-domain response from the equilibrium, with events.

spec -> model -> ``model.nonlinear(scenario)`` (:class:`lvmg_design.dynamics.NonlinearModel`)
-> integrate with CVODES between events -> outputs -> summary, and the agreement check: a
matrix-pencil fit of the dominant oscillation of the simulated frequencies after the last event,
compared with the critical eigenvalue of the same model at the equilibrium after the events.

Works for any model that offers ``nonlinear(scenario)``; events become parameter changes
through the naming convention of :mod:`lvmg_design.dynamics`.

Event syntax (``--event``, repeatable): ``"t=T KEY=VALUE [KEY=VALUE ...]"`` (spaces or commas)
with

- ``t=0.5``: time in s (required, ``0 < t < t_end``);
- ``load_scale=1.2``: factor on every load's admittance (absolute, as a scenario's load_scale);
- a spec path of a numeric field, as in the spec: ``dgs.DG1.m=0.006``, ``dgs.*.n=0.02``,
  ``dgs.DG2.coupling.L=2mH``, ``loads.load1.R=30``, ``system.frequency_setpoint=381``,
  ``lines.line12.R=0.1`` (network models); unit strings are accepted; a name with spaces or
  dots is quoted (:mod:`lvmg_design.paths`): ``"t=0.5 loads['Load R18'].P=50kW"``;
- ``trip=DG2`` (every unit of DG2) or ``trip=DG2#1`` (one unit of a fleet): disconnection; a
  grid-following unit trips the same way (``trip=PV1``), and ``gfls.PV1.P=100`` changes its set-point.

An event must change the simulated model (a line change in the simplified model, which
neglects lines, is an error).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .core import Result
from .dynamics import NonlinearModel, gfl_unit_names, parameter_vector, unit_names
from .errors import SolverFailure, SpecError
from .modal import damping_ratio
from .paths import split_items, split_key_value
from .spec import Scenario, Spec
from .units import RANGES

OPTION = "events"          # the parameter (the CLI calls it --event)
RTOL = 1e-10         # CVODES relative tolerance (default): the fit needs noise far below the response
ATOL = 1e-10         # CVODES absolute tolerance on states in V, rad, rad/s (default)
SMALL = 0.05         # largest relative power excursion still called a small disturbance
# fitted mode vs critical eigenvalue, |λ_fit − λ_c|/|λ_c|, beyond which the agreement is flagged: one
# dominant mode after a small step fits to about 1e-4 (README table, paper microgrid); 2 % leaves room
# for the fit window while a blend of close modes or a nonlinear response (several %) stands out
FIT_TOLERANCE = 0.02
CLOSE_MODES = 0.3    # another eigenvalue within 30 % of |λ_c| of the critical one: closely spaced modes
SYNC_BAND = 0.1      # a DG frequency beyond w_s ± 10 %: synchronism lost (warning)
SETTLING_BAND = 0.02  # settling: within 2 % of the largest frequency excursion after the last event


# -- events ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """One event: at time ``t`` (s), the ``changes`` (key, raw value) in the order given."""

    t: float
    changes: tuple[tuple[str, str], ...]
    text: str

    def describe(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.changes)


_KEY = re.compile(r"^(t|load_scale|trip|(dgs|gfls|loads|lines|system)[.\[].+)$")


def parse_event(text: str) -> Event:
    """Parse ``"t=0.5 load_scale=1.2 trip=DG2"`` (the module docstring gives the syntax).

    Raises
    ------
    SpecError
        Field ``events`` (the CLI shows ``--event``): missing ``t``, a bad number, an unknown key.
    """
    items = split_items(text, OPTION)
    t = None
    changes: list[tuple[str, str]] = []
    for item in items:
        kv = split_key_value(item)
        if kv is None:
            raise SpecError([(OPTION, f"{item!r} in {text!r} is not KEY=VALUE")])
        key, value = kv
        if not _KEY.match(key):
            raise SpecError([(OPTION, f"unknown key {key!r} in {text!r} (expected t, load_scale, trip, or a spec "
                                      "path dgs.NAME.FIELD, gfls.NAME.FIELD, loads.NAME.FIELD, lines.NAME.FIELD, "
                                      "system.FIELD)")])
        if not value:
            raise SpecError([(OPTION, f"{key!r} has no value in {text!r}")])
        if key == "t":
            t = _number(value, "t", text)
            if t is None:
                raise SpecError([(OPTION, f"t must be a time in s, got {value!r} in {text!r}")])
        else:
            if key == "load_scale":
                s = _number(value, key, text)
                if s is None or s < 0 or s > RANGES["dimensionless"][1]:
                    raise SpecError([(OPTION, f"load_scale must be a number in [0, {RANGES['dimensionless'][1]:g}], "
                                              f"got {value!r} in {text!r}")])
            changes.append((key, value))
    if t is None:
        raise SpecError([(OPTION, f"no time t=... in {text!r} (e.g. \"t=0.5 load_scale=1.2\")")])
    if not changes:
        raise SpecError([(OPTION, f"nothing changes in {text!r} (give load_scale=, trip= or a spec path)")])
    return Event(t=t, changes=tuple(changes), text=text)


def _value(v: str) -> float | str:
    try:
        return float(v)
    except ValueError:
        return v


def _number(value: str, key: str, text: str) -> float | None:
    try:
        x = float(value)
    except ValueError:
        return None
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class _State:
    """What the events have made of the system: spec, load scale, units connected."""

    spec: Spec
    load_scale: float
    online: dict[str, bool]


def _apply(state: _State, event: Event) -> _State:
    spec, scale, online = state.spec, state.load_scale, dict(state.online)
    for key, value in event.changes:
        if key == "load_scale":
            scale = float(value)
        elif key == "trip":
            every = unit_names(spec) + gfl_unit_names(spec)
            units = [u for u, dg in every if value in (u, dg)]
            if not units:
                known = ", ".join(u for u, _ in every)
                raise SpecError([(OPTION, f"trip={value}: no DG or unit named {value!r} (known: {known})")])
            for u in units:
                online[u] = False
        else:
            v: Any = value
            try:
                v = float(value)
            except ValueError:
                pass                      # a unit string: the spec converts it ("2 mH" given as 2mH)
            try:
                spec = spec.replace(key, v)
            except SpecError as exc:
                raise SpecError([(OPTION, f"{key}={value}: " + "; ".join(m for _, m in exc.problems))]) from None
    return _State(spec, scale, online)


def _reduced_spec(state: _State) -> Spec:
    """The spec of the connected units only (a fleet keeps its remaining count)."""
    remaining: dict[str, int] = {}
    for u, dg in unit_names(state.spec) + gfl_unit_names(state.spec):
        if state.online.get(u, True):
            remaining[dg] = remaining.get(dg, 0) + 1
    data = state.spec.model_dump(by_alias=True, exclude_none=True)
    data["dgs"] = [dict(d, count=remaining[d["name"]]) for d in data["dgs"] if d["name"] in remaining]
    if data.get("gfls"):
        data["gfls"] = [dict(g, count=remaining[g["name"]]) for g in data["gfls"] if g["name"] in remaining]
    if data.get("design", {}).get("min_Z", {}).get("vary"):
        data["design"]["min_Z"]["vary"] = [n for n in data["design"]["min_Z"]["vary"] if n in remaining]
    return Spec.from_mapping(data, source=OPTION)


# -- the result ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModeFit:
    """Dominant oscillation fitted to the simulated frequencies (matrix pencil)."""

    eigenvalue: complex
    order: int               # number of exponentials in the fit
    residual: float          # relative RMS residual of the fit
    window: tuple[float, float]
    samples: int

    @property
    def damping_ratio(self) -> float:
        return damping_ratio(self.eigenvalue)

    @property
    def frequency_hz(self) -> float:
        return abs(self.eigenvalue.imag) / (2 * math.pi)


def _fmt_mode(lam: complex) -> str:
    return f"{lam.real:.4g} ± {abs(lam.imag):.4g}j"


def _mode_dict(lam: complex) -> dict:
    lam = complex(lam)
    return {"re": lam.real, "im": lam.imag, "damping_ratio": damping_ratio(lam),
            "frequency_hz": abs(lam.imag) / (2 * math.pi)}


@dataclass(frozen=True, repr=False)
class SimulationResult(Result):
    """Trajectories and summary of one simulation (immutable).

    Arrays are (samples × units) for ``w`` (rad/s), ``E`` (V), ``P`` (W), ``Q`` (var),
    ``online`` (bool), and (samples × nodes) for ``V`` (V).
    """

    main_table = "Simulation"

    name: str
    model: str
    scenario: str
    status: str                      # "completed" | "stopped"
    message: str
    t: np.ndarray
    units: tuple[str, ...]
    nodes: tuple[str, ...]
    w: np.ndarray
    E: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    V: np.ndarray
    online: np.ndarray
    events: tuple[Event, ...]
    t_end: float
    solver: dict
    w_e: float                       # equilibrium (and frame) frequency before the events, rad/s
    critical_before: complex
    critical_after: complex | None
    eigenvalues_after: tuple[complex, ...]
    equilibrium_after: Any           # OperatingPoint after the events, or None
    equilibrium_after_error: str | None
    fit: ModeFit | None
    excursion: float                 # largest relative power excursion after the first event
    notes: tuple[str, ...] = field(default_factory=tuple)
    warnings: tuple[str, ...] = field(default_factory=tuple)
    ratings: tuple[float | None, ...] = ()   # VA per unit (its DG's rating), None where the spec has none

    @property
    def per_unit_ok(self) -> bool:
        """Whether every unit has a rating (the plots can then show P per unit of rating)."""
        return bool(self.ratings) and all(r is not None and r > 0 for r in self.ratings)

    # -- summary numbers ----------------------------------------------------------------------
    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from .text import simulation_text

        return simulation_text(self)

    def brief(self) -> dict:
        return {"name": self.name, "model": self.model, "scenario": self.scenario, "status": self.status,
                "t_end": self.t_end, "samples": int(self.t.size), "events": len(self.events)}

    @property
    def t_last_event(self) -> float | None:
        return max((e.t for e in self.events), default=None)

    @property
    def small_disturbance(self) -> bool:
        return self.excursion <= SMALL

    def settling_time(self) -> float | None:
        """Time after the last event until every online DG frequency stays within 2 % of the
        largest excursion from its final value; ``None`` if it has not settled by ``t_end``
        (still outside the band in the last 10 % of the window)."""
        t0 = self.t_last_event
        if t0 is None or self.status != "completed":
            return None
        sel = self.t >= t0
        t = self.t[sel]
        dev = np.abs(self.w[sel] - self.w[-1])[:, self.online[-1]]
        peak = float(dev.max()) if dev.size else 0.0
        if peak == 0.0:
            return 0.0
        outside = np.flatnonzero(np.any(dev > SETTLING_BAND * peak, axis=1))
        if outside.size == 0:
            return 0.0
        t_out = float(t[outside[-1]])
        if t_out > t0 + 0.9 * (t[-1] - t0):
            return None
        return t_out - t0

    def nadir(self) -> dict | None:
        """Lowest frequency of any online DG after the first event."""
        if not self.events:
            return None
        t0 = min(e.t for e in self.events)
        sel = np.flatnonzero(self.t >= t0)
        w = np.where(self.online[sel], self.w[sel], np.inf)
        k, j = np.unravel_index(int(np.argmin(w)), w.shape)
        value = float(w[k, j])
        return {"frequency": value, "frequency_hz": value / (2 * math.pi), "time": float(self.t[sel][k]),
                "dg": self.units[j], "drop": self.w_e - value}

    def agreement(self) -> dict | None:
        """Fitted mode vs the critical eigenvalue after the events (relative errors)."""
        if self.fit is None or self.critical_after is None:
            return None
        lf, le = self.fit.eigenvalue, self.critical_after
        near = min(self.eigenvalues_after, key=lambda z: abs(z - lf)) if self.eigenvalues_after else le
        return {
            "fitted": _mode_dict(lf), "eigenvalue": _mode_dict(le), "nearest_eigenvalue": _mode_dict(near),
            "relative_error": abs(lf - le) / abs(le),
            "frequency_error": abs(abs(lf.imag) - abs(le.imag)) / abs(le.imag) if le.imag else None,
            "decay_error": abs(lf.real - le.real) / abs(le.real) if le.real else None,
            "small_disturbance": self.small_disturbance,
            "tolerance": FIT_TOLERANCE,
            "mismatch": abs(lf - le) / abs(le) > FIT_TOLERANCE,
            "likely_cause": self._mismatch_cause(),
            "regime": self._regime(),
        }

    def _mismatch_cause(self) -> str | None:
        """Why the fitted mode is more than :data:`FIT_TOLERANCE` off the critical eigenvalue, or None."""
        if self.fit is None or self.critical_after is None:
            return None
        lf, le = self.fit.eigenvalue, self.critical_after
        err = abs(lf - le) / abs(le)
        if err <= FIT_TOLERANCE:
            return None
        upper = [z for z in self.eigenvalues_after if z.imag > 0]
        near = min(upper, key=lambda z: abs(z - lf)) if upper else le
        if abs(near - le) > 1e-9 * abs(le) and abs(lf - near) / abs(near) <= FIT_TOLERANCE:
            return (f"a second mode: the fit follows {_fmt_mode(near)} ({100 * abs(lf - near) / abs(near):.2f} % "
                    f"away), which this event excites more than the critical mode")
        causes = []
        if not self.small_disturbance:
            causes.append(f"nonlinearity: the power excursion ({100 * self.excursion:.1f} %) is beyond the "
                          f"small-signal range ({100 * SMALL:g} %)")
        close = [z for z in upper if abs(z - le) > 1e-9 * abs(le) and abs(z - le) <= CLOSE_MODES * abs(le)]
        if close:
            what = ", ".join(_fmt_mode(z) for z in sorted(close, key=lambda z: abs(z - le))[:3])
            causes.append(f"a second mode: {what} lie(s) within {100 * CLOSE_MODES:g} % of the critical "
                          "eigenvalue; the response is their sum, and one fitted pair of poles blends them")
        if causes:
            return "; ".join(causes)
        return (f"nonlinearity or a weakly excited mode (relative residual of the fit {self.fit.residual:.2e}); "
                "a smaller or longer disturbance tells them apart")

    def _regime(self) -> str:
        if self.critical_after is not None and self.critical_after.real > 0:
            return "unstable equilibrium after the events: the response grows (nonlinear response)"
        cause = self._mismatch_cause()
        if cause is not None:
            err = abs(self.fit.eigenvalue - self.critical_after) / abs(self.critical_after)
            size = "small" if self.small_disturbance else "large"
            return (f"FIT MISMATCH: {100 * err:.2f} % apart, above the {100 * FIT_TOLERANCE:g} % tolerance "
                    f"({size} disturbance); likely cause: {cause}")
        if self.small_disturbance:
            return (f"small disturbance: the fit matches the eigenvalue within the {100 * FIT_TOLERANCE:g} % "
                    "tolerance")
        return "large disturbance: nonlinear response, the fit may differ from the eigenvalue"

    def final(self) -> list[dict]:
        """State of every unit at ``t_end``, beside the equilibrium after the events."""
        op = self.equilibrium_after
        idx = _match_units(self.units, self.online[-1], op.names if op is not None else ())
        rows = []
        for j, u in enumerate(self.units):
            row = {"name": u, "online": bool(self.online[-1, j]), "frequency": float(self.w[-1, j]),
                   "E": float(self.E[-1, j]), "P": float(self.P[-1, j]), "Q": float(self.Q[-1, j])}
            if op is not None and idx.get(j) is not None:
                i = idx[j]
                row["equilibrium"] = {"frequency": op.w_e, "E": float(op.E[i]), "P": float(op.P[i]),
                                      "Q": float(op.Q[i])}
            rows.append(row)
        return rows

    def to_dict(self) -> dict:
        fin = self.final()
        devs = [abs(r["P"] - r["equilibrium"]["P"]) for r in fin if "equilibrium" in r]
        op = self.equilibrium_after
        return {
            "name": self.name, "model": self.model, "scenario": self.scenario, "status": self.status,
            "message": self.message, "t_end": self.t_end, "samples": int(self.t.size),
            "solver": self.solver,
            "events": [{"t": e.t, "changes": [{"key": k, "value": _value(v)} for k, v in e.changes],
                        "text": e.text} for e in self.events],
            "response": "nonlinear",
            "equilibrium_before": {
                "frequency": self.w_e,
                "dgs": [{"name": u, "P": float(self.P[0, j]), "Q": float(self.Q[0, j]), "E": float(self.E[0, j])}
                        for j, u in enumerate(self.units)]},
            "critical_before": _mode_dict(self.critical_before),
            "settling_time": self.settling_time(),
            "frequency_nadir": self.nadir(),
            "max_power_excursion": self.excursion,
            "final": {"dgs": fin, "V": {n: float(self.V[-1, k]) for k, n in enumerate(self.nodes)},
                      "max_P_deviation_from_equilibrium": max(devs) if devs else None},
            "equilibrium_after": None if op is None else {
                "method": op.method, "frequency": op.w_e, "V_L": op.V_L,
                "dgs": [{"name": n, "P": float(op.P[i]), "Q": float(op.Q[i]), "E": float(op.E[i])}
                        for i, n in enumerate(op.names)]},
            "equilibrium_after_error": self.equilibrium_after_error,
            "fit": None if self.fit is None else {
                **_mode_dict(self.fit.eigenvalue), "order": self.fit.order, "residual": self.fit.residual,
                "window": list(self.fit.window), "samples": self.fit.samples, "method": "matrix pencil"},
            "critical_after": None if self.critical_after is None else _mode_dict(self.critical_after),
            "agreement": self.agreement(),
            "notes": list(self.notes),
            "warnings": list(self.warnings),
        }

    # -- tables --------------------------------------------------------------------------------
    def frame(self):
        """Tidy trajectories: one row per time and DG unit, units in the headers."""
        import pandas as pd

        nt, nu = self.w.shape
        return pd.DataFrame({
            "time (s)": np.repeat(self.t, nu),
            "DG": np.tile(np.array(self.units, dtype=object), nt),
            "online (-)": self.online.ravel(),
            "frequency (rad/s)": self.w.ravel(),
            "frequency (Hz)": self.w.ravel() / (2 * math.pi),
            "E (V)": self.E.ravel(),
            "P (W)": self.P.ravel(),
            "Q (var)": self.Q.ravel(),
            **({"P (pu of rating)": (self.P / np.array(self.ratings, float)).ravel()} if self.per_unit_ok else {}),
        })

    def voltage_frame(self):
        """Tidy node voltages: one row per time and node."""
        import pandas as pd

        nt, nn = self.V.shape
        return pd.DataFrame({"time (s)": np.repeat(self.t, nn),
                             "node": np.tile(np.array(self.nodes, dtype=object), nt),
                             "V (V)": self.V.ravel()})

    def tables(self) -> dict:
        """Sheets for the report layer: trajectories, node voltages, events, agreement, final state."""
        import pandas as pd

        events = pd.DataFrame([{"time (s)": e.t, "change": f"{k}={v}"} for e in self.events for k, v in e.changes],
                              columns=["time (s)", "change"])
        rows = []
        for label, lam in (("eigenvalue before events", self.critical_before),
                           ("eigenvalue after events", self.critical_after),
                           ("fitted to simulation", self.fit.eigenvalue if self.fit else None)):
            if lam is not None:
                d = _mode_dict(lam)
                rows.append({"source": label, "Re λ (1/s)": d["re"], "Im λ (rad/s)": d["im"],
                             "damping ratio ζ (-)": d["damping_ratio"], "frequency (Hz)": d["frequency_hz"]})
        final = []
        for r in self.final():
            eq = r.get("equilibrium", {})
            final.append({"DG": r["name"], "online (-)": r["online"],
                          "frequency (rad/s)": r["frequency"], "E (V)": r["E"], "P (W)": r["P"],
                          "Q (var)": r["Q"], "equilibrium frequency (rad/s)": eq.get("frequency"),
                          "equilibrium E (V)": eq.get("E"), "equilibrium P (W)": eq.get("P"),
                          "equilibrium Q (var)": eq.get("Q")})
        return {"Simulation": self.frame(), "Node voltages": self.voltage_frame(), "Events": events,
                "Agreement": pd.DataFrame(rows), "Final state": pd.DataFrame(final)}


def _match_units(units: tuple[str, ...], online: np.ndarray, names: tuple[str, ...]) -> dict[int, int]:
    """Simulated unit index -> index in an operating point of the connected units only.

    Units of a fleet are renumbered when some trip (``DG2#2`` may become ``DG2``), so units are
    matched by DG class in order.
    """
    def cls(n: str) -> str:
        return n.split("#")[0]

    pool: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        pool.setdefault(cls(n), []).append(i)
    out: dict[int, int] = {}
    for j, u in enumerate(units):
        if online[j] and pool.get(cls(u)):
            out[j] = pool[cls(u)].pop(0)
    return out


# -- matrix pencil ---------------------------------------------------------------------------


def matrix_pencil(y: np.ndarray, dt: float, sv_tol: float = 1e-4, max_order: int | None = None):
    """Fit ``y_c[k] ≈ Σ_i R_ci·z_i^k`` to every channel ``c`` (Hua & Sarkar's matrix pencil).

    The Hankel matrices of the channels (pencil parameter ``L = n/3``) are stacked; the order is
    the number of singular values above ``sv_tol`` times the largest. Poles ``s_i = ln z_i/dt``.

    Parameters
    ----------
    y
        (samples × channels), uniformly sampled with step ``dt`` (s).

    Returns
    -------
    tuple
        ``(s, R, residual)``: poles (1/s), residues (order × channels), relative RMS residual.
    """
    y = np.atleast_2d(np.asarray(y, dtype=float).T).T
    n, nc = y.shape
    L = max(2, n // 3)
    H = np.vstack([np.lib.stride_tricks.sliding_window_view(y[:, c], L + 1) for c in range(nc)])
    _, sv, Vh = np.linalg.svd(H, full_matrices=False)
    M = int(np.sum(sv > sv_tol * sv[0]))
    if max_order is not None:
        M = min(M, max_order)
    M = max(M, 1)
    V = Vh[:M].conj().T                      # (L+1) × M
    z = np.linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    k = np.arange(n)
    Zm = z[None, :] ** k[:, None]
    R, *_ = np.linalg.lstsq(Zm, y.astype(complex), rcond=None)
    resid = float(np.linalg.norm(Zm @ R - y) / max(np.linalg.norm(y), 1e-300))
    s = np.log(z.astype(complex)) / dt
    return s, R, resid


def fit_dominant_mode(t: np.ndarray, y: np.ndarray, max_samples: int = 600) -> ModeFit | None:
    """Dominant oscillation (largest residue among poles with ``Im s > 0``) of ``y(t)``.

    The final value of each channel is removed first (the new steady state); samples are
    decimated to at most ``max_samples``. ``None`` when the response holds no oscillation.
    """
    step = max(1, int(math.ceil(t.size / max_samples)))
    t, y = t[::step], y[::step]
    if t.size < 12:
        return None
    dt = float(t[1] - t[0])
    y = y - y[-1]
    if not np.any(np.abs(y) > 0):
        return None
    s, R, resid = matrix_pencil(y, dt, max_order=min(40, t.size // 3))
    amp = np.sum(np.abs(R), axis=1)
    osc = np.flatnonzero(s.imag > 1e-6 * np.abs(s) + 1e-9)
    # a pole near the Nyquist frequency is an artefact of sampling, not a mode
    osc = [i for i in osc if abs(s[i].imag) < 0.8 * math.pi / dt]
    if not osc:
        return None
    i = max(osc, key=lambda k: amp[k])
    return ModeFit(eigenvalue=complex(s[i]), order=int(s.size), residual=resid,
                   window=(float(t[0]), float(t[-1])), samples=int(t.size))


# -- integration -----------------------------------------------------------------------------


class _Integrators:
    """CVODES integrators of ``dx/dτ = T·f(x, p)`` on τ ∈ [0, 1] with K output points.

    Scaling time by the segment length ``T`` (an extra parameter) lets one integrator serve
    every segment with the same number of samples; they are built once per K and kept.
    """

    def __init__(self, nl: NonlinearModel, rtol: float, atol: float):
        import casadi as ca

        x = ca.MX.sym("x", len(nl.states))
        p = ca.MX.sym("p", len(nl.params))
        T = ca.MX.sym("T")
        self.dae = {"x": x, "p": ca.vertcat(p, T), "ode": T * nl.f(x, p)}
        self.opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000}
        self.cache: dict[int, Any] = {}

    def get(self, K: int):
        import casadi as ca

        if K not in self.cache:
            grid = list(np.linspace(0.0, 1.0, K + 1)[1:])
            self.cache[K] = ca.integrator(f"sim{K}", "cvodes", self.dae, 0.0, grid, self.opts)
        return self.cache[K]


def simulate(spec: Spec, model: str | None = None, scenario: str | None = None,
             events: list[str] | tuple[str, ...] = (), t_end: float = 1.0, dt: float = 1e-3,
             rtol: float = RTOL, atol: float = ATOL,
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Integrate the nonlinear model from the equilibrium of ``scenario`` with ``events``.

    Parameters
    ----------
    spec
        The microgrid.
    model
        Fidelity (default ``spec.analysis.model``); the simplified model starts at its exact
        equilibrium (A4), which is the fixed point of its nonlinear equations.
    scenario
        Name of the starting scenario (default: the first).
    events
        Event strings (module docstring), at times in ``(0, t_end)``.
    t_end, dt
        End time and output step (s); each segment between events is sampled uniformly with
        a step of at most ``dt``.
    rtol, atol
        CVODES (BDF, Newton, dense direct linear solver) relative and absolute tolerances.
    progress
        Called with the simulated time (s) after every chunk of samples (progress bars).

    Raises
    ------
    SpecError
        A bad event, ``t_end`` or ``dt`` (fields ``events``, ``t_end``, ``dt``; the CLI shows
        ``--event``, ``--t-end``, ``--dt``).
    """
    from .analysis import analyze_scenario
    from .models import build_model

    if not (t_end > 0 and math.isfinite(t_end)):
        raise SpecError([("t_end", f"must be a positive time in s, got {t_end!r}")])
    if not (0 < dt <= t_end):
        raise SpecError([("dt", f"must be in (0, t_end = {t_end:g}] s, got {dt!r}")])
    if not (0 < rtol < 1):
        raise SpecError([("rtol", f"must be in (0, 1), got {rtol!r}")])
    if not (0 < atol and math.isfinite(atol)):
        raise SpecError([("atol", f"must be a positive finite number, got {atol!r}")])
    parsed = sorted((parse_event(e) if isinstance(e, str) else e for e in events), key=lambda e: e.t)
    for e in parsed:
        if not 0 < e.t < t_end:
            raise SpecError([(OPTION, f"t={e.t:g} in {e.text!r} is outside (0, t_end = {t_end:g}) s")])
    if scenario is None:
        sc = spec.scenarios[0]
    else:
        sc = next((s for s in spec.scenarios if s.name == scenario), None)
        if sc is None:
            known = ", ".join(s.name for s in spec.scenarios)
            raise SpecError([("scenario", f"no scenario named {scenario!r} (known: {known})")])

    mdl = build_model(spec, model, "exact")
    if not hasattr(mdl, "nonlinear"):
        raise SpecError([("model", f"model {mdl.name!r} has no nonlinear form in this version")])
    nl: NonlinearModel = mdl.nonlinear(sc)
    _check_equilibrium(nl)

    # parameter vectors of the segments; every event must change the model
    states = [_State(spec, sc.load_scale, {})]
    p_segments = [nl.p0]
    for e in parsed:
        st = _apply(states[-1], e)
        p = parameter_vector(st.spec, nl.params, st.load_scale, st.online)
        if np.array_equal(p, p_segments[-1]):
            raise SpecError([(OPTION, f"{e.text!r} changes nothing in the {nl.model} model"
                                      + (" (it neglects lines)" if any(k.startswith("lines.") for k, _ in e.changes)
                                         and not any(n.startswith("line.") for n in nl.params) else ""))])
        if all(not st.online.get(u, True) for u in nl.units):
            raise SpecError([(OPTION, f"{e.text!r} disconnects every DG")])
        if not _defined(nl, p):
            raise SpecError([(OPTION, f"{e.text!r} leaves the {nl.model} model undefined (its right-hand side "
                                      "is not finite: an inductance that is a state set to 0, or a node left "
                                      "without a resistive path); use a small nonzero value instead")])
        states.append(st)
        p_segments.append(p)

    # the analysis before and after the events (same model, equilibrium of the nonlinear model)
    before = analyze_scenario(mdl, sc, participation=False)
    after_state = states[-1]
    after_sc = Scenario(name=sc.name, load_scale=after_state.load_scale)
    op_after, crit_after, eig_after, after_error = None, None, (), None
    if parsed:
        try:
            after = analyze_scenario(build_model(_reduced_spec(after_state), model, "exact"), after_sc,
                                     participation=False)
            op_after = after.unit_op
            crit_after = after.modal.critical.eigenvalue
            eig_after = tuple(m.eigenvalue for m in after.modal.modes)
        except (SolverFailure, ValueError) as exc:   # InfeasibleOperatingPoint is a ValueError
            after_error = str(exc)
    else:
        op_after, crit_after = before.unit_op, before.modal.critical.eigenvalue
        eig_after = tuple(m.eigenvalue for m in before.modal.modes)

    # integrate segment by segment
    integ = _Integrators(nl, rtol, atol)
    bounds = [0.0] + [e.t for e in parsed] + [t_end]
    ts, xs, ps = [np.array([0.0])], [nl.x0[:, None]], [nl.p0[:, None]]
    x = nl.x0.copy()
    status, message = "completed", f"integrated to t_end = {t_end:g} s"
    chunk = 100
    for k in range(len(bounds) - 1):
        t0, t1 = bounds[k], bounds[k + 1]
        if t1 <= t0:
            continue                      # events at the same time: applied in order
        n = max(1, int(math.ceil((t1 - t0) / dt - 1e-9)))
        h = (t1 - t0) / n
        done = 0
        while done < n:
            K = min(chunk, n - done)
            try:
                res = integ.get(K)(x0=x, p=np.concatenate([p_segments[k], [K * h]]))
            except RuntimeError as exc:
                status = "stopped"
                message = (f"CVODES stopped after t = {t0 + done * h:.6g} s "
                           f"({str(exc).splitlines()[-1][:200]}); the response diverges or is too stiff")
                break
            X = np.asarray(res["xf"], dtype=float)
            if not np.all(np.isfinite(X)):
                status, message = "stopped", f"the state left the finite range after t = {t0 + done * h:.6g} s"
                break
            ts.append(t0 + h * (done + np.arange(1, K + 1)))
            xs.append(X)
            ps.append(np.repeat(p_segments[k][:, None], K, axis=1))
            x = X[:, -1]
            done += K
            if progress is not None:
                progress(t0 + done * h)
        if status != "completed":
            break
    t = np.concatenate(ts)
    Xa, Pa = np.hstack(xs), np.hstack(ps)
    out = nl.outputs.map(t.size)(Xa, Pa)
    w, E, P, Q, V = (np.atleast_2d(np.asarray(o, dtype=float)).T for o in out)
    online = (Pa[[nl.index(f"{u}.online") for u in nl.units]] > 0.5).T if all(
        f"{u}.online" in nl.params for u in nl.units) else np.ones_like(w, dtype=bool)

    # fitted mode after the last event, excursion after the first
    fit, excursion = None, 0.0
    if parsed and status == "completed":
        sel = t >= parsed[-1].t - 1e-12
        fit = fit_dominant_mode(t[sel] - t[sel][0] + parsed[-1].t, w[sel][:, online[-1]])
        sel0 = t >= parsed[0].t
        P_ref = np.maximum(np.abs(P[0]), 1e-9 * max(1.0, float(np.max(np.abs(P[0])))))
        excursion = float(np.max(np.abs(P[sel0] - P[0]) / P_ref))
    warnings = []
    band = SYNC_BAND * spec.system.w_s
    lost = np.flatnonzero(np.any(online & (np.abs(w - spec.system.w_s) > band), axis=1))
    if lost.size:
        warnings.append(f"a DG frequency left w_s ± {100 * SYNC_BAND:g} % at t = {t[lost[0]]:.4g} s: the droop "
                        "control lost synchronism and the model (no current or power limits) means little after that")
    return SimulationResult(
        name=spec.name, model=nl.model, scenario=sc.name, status=status, message=message, t=t,
        units=nl.units, nodes=nl.nodes, w=w, E=E, P=P, Q=Q, V=V, online=online, events=tuple(parsed),
        t_end=t_end, solver={"integrator": "CVODES (SUNDIALS, BDF with Newton iterations) via CasADi",
                             "rtol": rtol, "atol": atol, "output_step": dt},
        w_e=nl.w_e, critical_before=before.modal.critical.eigenvalue, critical_after=crit_after,
        eigenvalues_after=eig_after, equilibrium_after=op_after, equilibrium_after_error=after_error,
        fit=fit, excursion=excursion, notes=nl.notes, warnings=tuple(warnings),
        ratings=tuple(_ratings(spec, nl.units)),
    )


def _ratings(spec: Spec, units: tuple[str, ...]) -> list[float | None]:
    """Each unit's rating (VA) from its DG (``None`` where the spec gives none)."""
    dg_of = dict(unit_names(spec))
    return [spec.dg(dg_of.get(u, u.split("#")[0])).rating for u in units]


def _defined(nl: NonlinearModel, p: np.ndarray) -> bool:
    """``f(x0, p)`` is finite (the model's structure, fixed by the starting spec, admits ``p``)."""
    try:
        return bool(np.all(np.isfinite(nl.rhs(nl.x0, p))))
    except RuntimeError:          # CasADi: a singular linear solve (the network's algebraic part)
        return False


def _check_equilibrium(nl: NonlinearModel) -> None:
    """``f(x0, p0) = 0``: the simulation must start at rest (else the model is inconsistent).

    Row ``i`` may be off by ``1e-6·max|x0|`` times ``max(1, max_j |∂f_i/∂x_j|)``: the residual
    of a stiff row (a network-dynamic current behind a shunt, ``|∂f/∂x|`` up to 1e12 1/s) is
    the round-off of ``x0`` times that rate, while the state it stands for is displaced by
    ``|f_i|/|∂f_i/∂x|`` only (the criterion is on that displacement, per row).
    """
    r = nl.rhs(nl.x0, nl.p0)
    scale = max(1.0, float(np.max(np.abs(nl.x0))))
    rate = np.maximum(1.0, np.max(np.abs(nl.jacobian()), axis=1)) if np.all(np.isfinite(r)) else 1.0
    if not np.all(np.isfinite(r)) or float(np.max(np.abs(r) / rate)) > 1e-6 * scale:
        i = int(np.nanargmax(np.abs(r)))
        raise SolverFailure(f"the {nl.model} model is not at rest at its equilibrium: "
                            f"d{nl.states[i]}/dt = {r[i]:.3g}")
