"""sweep: eigenvalue trajectories of one scenario as one spec parameter varies (root locus).

Any numeric field of the spec by its path (``dgs.DG1.m``, ``dgs.*.coupling.Z`` for every DG at
once, ``system.nominal_voltage``): every matched field is set to the grid value
(:meth:`lvmg_design.spec.Spec.replace`; a coupling's ``Z`` keeps its angle θ). At every grid point
the scenario is analysed with the chosen model (METHOD.md A3-A5); the stability statements use the
reduced model (structural zero removed by construction, A5).

Between grid points, the crossings of the spectral abscissa ``α = max Re λ`` through zero (and
through ``−σ_min``, and of ``min ζ`` through ``ζ_min``, when the spec sets these floors) are
located by Brent's method (:func:`scipy.optimize.brentq`) to 1e-6 relative of the root on any
grid (the tolerance is relative to the root, not to the bracket), not just reported at the nearest
grid point.

Computation only: progress is reported through an optional callback; nothing is printed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .analysis import analyze_scenario
from .constraints import damping_modes
from .core import Result
from .errors import IllConditioned, InfeasibleOperatingPoint, SolverFailure, SpecError
from .modal import damping_ratio
from .models import build_model
from .paths import is_wildcard, split_path
from .spec import Spec, input_rows

# brentq stops when |x - x*| <= xtol + rtol·|x|; rtol = 1e-7 and xtol = 1e-7 of the smaller
# bracket end (a lower bound of |x*| when both ends have one sign) keep the located value within
# 2e-7 relative of the root on any grid, well inside the 1e-6 relative that CONTRACT.md promises.
# (A tolerance relative to the *larger* end let a root at 0.0089 in the bracket [1e-4, 25000] of a
# wide linear grid come out as 0.0092.)
_RTOL = 1e-7


def _xtol(a: float, b: float) -> float:
    """The absolute tolerance of brentq in the bracket [a, b]: relative to the root, not the bracket.

    When the bracket holds zero (ends of opposite sign or one end 0) no positive lower bound of
    |x*| exists; then 1e-13 of the bracket (absolute) is the best that can be promised.
    """
    if a * b > 0:
        return _RTOL * min(abs(a), abs(b))
    return 1e-13 * max(abs(a), abs(b))


@dataclass(frozen=True)
class SweepPoint:
    """One grid point: the scenario analysed at ``value`` of the swept parameter."""

    value: float
    feasible: bool
    eigenvalues: tuple[complex, ...] = ()          # full model, structural zero excluded
    critical: complex | None = None                 # rightmost eigenvalue of the reduced model
    min_damping: float | None = None                # smallest ζ of the reduced model
    equilibrium_method: str | None = None
    error: str | None = None
    multiplicities: tuple[int, ...] = ()            # per eigenvalue (empty: every one is 1)
    #: why a point has no analysis (``feasible`` false): ``no operating point`` (the power flow has none),
    #: ``ill-conditioned`` (an operating point, but a stability verdict double precision cannot support:
    #: :class:`lvmg_design.errors.IllConditioned`), ``solver failure`` (a solver did not converge); None
    #: where the point was analysed
    outcome: str | None = None

    @property
    def label(self) -> str:
        """The verdict column of the text table: ``stable``/``UNSTABLE``, or why there is none."""
        if self.feasible:
            return "stable" if self.stable else "UNSTABLE"
        if self.outcome in (None, "no operating point"):
            return "no operating point"
        return f"no verdict: {self.outcome}"

    @property
    def stable(self) -> bool:
        return self.feasible and self.critical is not None and self.critical.real < 0

    @property
    def multiplicity_list(self) -> tuple[int, ...]:
        """Multiplicity of every entry of ``eigenvalues`` (1 where none is stored)."""
        return self.multiplicities or (1,) * len(self.eigenvalues)

    def to_dict(self) -> dict:
        out: dict = {"value": self.value, "stable": self.stable, "feasible": self.feasible}
        if self.feasible:
            c = self.critical
            out["critical"] = {"re": c.real, "im": abs(c.imag), "damping_ratio": _zeta(c)}
            out["min_damping_ratio"] = self.min_damping
            out["eigenvalues"] = [{"re": 0.0, "im": 0.0, "structural": True}] + [
                {"re": lam.real, "im": lam.imag} | ({"multiplicity": k} if k != 1 else {})
                for lam, k in zip(self.eigenvalues, self.multiplicity_list, strict=True)
            ]
            out["equilibrium_method"] = self.equilibrium_method
        else:
            out["critical"] = None
            out["eigenvalues"] = []
            out["error"] = self.error
            out["outcome"] = self.outcome or "no operating point"
        return out


@dataclass(frozen=True)
class Crossing:
    """A located crossing: ``quantity`` passes ``level`` at ``value`` (between two grid points)."""

    value: float
    from_: str
    to: str
    constraint: str | None = None     # None: stability (α = 0); else the constraint's spec key
    bracket: tuple[float, float] = (math.nan, math.nan)

    def to_dict(self) -> dict:
        out = {"value": self.value, "from": self.from_, "to": self.to}
        if self.constraint is not None:
            out["constraint"] = self.constraint
        out["bracket"] = list(self.bracket)
        return out


@dataclass(frozen=True, repr=False)
class SweepResult(Result):
    """Eigenvalue trajectories over a grid of one parameter, with located crossings."""

    main_table = "Sweep"

    name: str
    param: str
    unit: str
    model: str
    scenario: str
    grid: str                                      # "linear" | "log"
    points: tuple[SweepPoint, ...]
    crossings: tuple[Crossing, ...]
    floors: dict = field(default_factory=dict)     # min_decay_rate, min_damping_ratio used
    warnings: tuple[str, ...] = ()
    scale: bool = False                            # True: the grid values are factors on the spec's values

    @property
    def quantity(self) -> str:
        """What the grid values are: the path, or ``factor on PATH`` for ``--scale``."""
        return f"factor on {self.param}" if self.scale else self.param

    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from .text import sweep_text

        return sweep_text(self)

    def brief(self) -> dict:
        return {"name": self.name, "param": self.param, "points": len(self.points),
                "crossings": [round(c.value, 7) for c in self.crossings]}

    @property
    def param_label(self) -> str:
        if self.scale:
            return f"{self.quantity} (-)"
        return f"{self.param} ({self.unit})" if self.unit else self.param

    def to_dict(self) -> dict:
        return {
            "name": self.name, "param": self.param, "unit": self.unit, "model": self.model,
            "mode": "scale" if self.scale else "set",
            "scenario": self.scenario, "grid": self.grid, "constraints": dict(self.floors),
            "points": [p.to_dict() for p in self.points],
            "crossings": [c.to_dict() for c in self.crossings],
            "warnings": list(self.warnings),
        }

    def summary(self) -> list[str]:
        """One line per located crossing (the report's summary)."""
        if not self.crossings:
            return [f"no crossing between {self.points[0].value:g} and {self.points[-1].value:g}"]
        return [f"{c.constraint or 'stability'}: {c.from_} -> {c.to} at {self.quantity} = {c.value:.7g} {self.unit}"
                for c in self.crossings]

    def tables(self) -> dict:
        """``Sweep`` (one row per grid point), ``Sweep eigenvalues`` (root locus), ``Crossings``."""
        import pandas as pd

        x = self.param_label
        rows, eig = [], []
        for p in self.points:
            row = {x: p.value, "feasible": p.feasible, "stable": p.stable,
                   "equilibrium method": p.equilibrium_method or ""}
            if p.feasible:
                c = p.critical
                row.update({"critical Re λ (1/s)": c.real, "critical Im λ (rad/s)": abs(c.imag),
                            "critical ζ (-)": _zeta(c), "min damping ratio ζ (-)": p.min_damping})
                for lam, k in zip(p.eigenvalues, p.multiplicity_list, strict=True):
                    eig.append({x: p.value, "Re λ (1/s)": lam.real, "Im λ (rad/s)": lam.imag,
                                "damping ratio ζ (-)": _zeta(lam),
                                "frequency (Hz)": abs(lam.imag) / (2 * math.pi), "multiplicity (-)": k})
            else:
                row["note"] = f"{p.label}: {p.error}" if p.outcome not in (None, "no operating point") else p.error
            rows.append(row)
        cross = pd.DataFrame(
            [{x: c.value, "from": c.from_, "to": c.to, "constraint": c.constraint or "stability (Re λ = 0)",
              "bracket low": c.bracket[0], "bracket high": c.bracket[1]} for c in self.crossings],
            columns=[x, "from", "to", "constraint", "bracket low", "bracket high"],
        )
        return {"Sweep": pd.DataFrame(rows), "Sweep eigenvalues": pd.DataFrame(eig), "Crossings": cross}


_zeta = damping_ratio       # ζ of one eigenvalue (lvmg_design.modal.damping_ratio)


def param_unit(spec: Spec, path: str) -> str:
    """Unit of the field at ``path`` (``*`` matches any item name), from :func:`input_rows`."""
    parts = split_path(path)
    for row in input_rows(spec):
        fp = row["field"].split(".")
        if len(fp) == len(parts) and all(is_wildcard(p) or p == f for p, f in zip(parts, fp, strict=True)):
            return row["unit"]
    return ""


def _check_model_uses(param: str, model_name: str) -> None:
    """``SpecError`` naming the path when ``model_name`` does not use the field (a flat curve is no answer).

    The inner loops (``dgs.*.inner.*``) exist in the detailed model only; the lines (``lines.*``) in
    the network models and the detailed model, not in the simplified model (one common load bus).
    """
    parts = split_path(param)
    if len(parts) >= 3 and parts[0] == "dgs" and parts[2] == "inner" and model_name != "detailed":
        raise SpecError([(f"param {param}", f"the {model_name} model has no inner loops; sweep an inner-loop "
                                            "field with --model detailed")])
    if parts[0] == "lines" and model_name == "simplified":
        raise SpecError([(f"param {param}", "the simplified model neglects the lines (one common load bus); sweep "
                                            "a line field with --model network-static, network-dynamic or detailed")])


def grid(start: float, stop: float, steps: int, log: bool = False) -> np.ndarray:
    """The sweep grid; ``SpecError`` naming the option when it cannot be built."""
    if steps < 2:
        raise SpecError([("steps", f"need at least 2 grid points, got {steps}")])
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise SpecError([("start" if not math.isfinite(start) else "stop", "must be a finite number")])
    if start == stop:
        raise SpecError([("stop", f"equals `start` ({start:g}); give a range")])
    if log:
        if start <= 0 or stop <= 0:
            bad = "start" if start <= 0 else "stop"
            raise SpecError([(bad, "`log` needs positive bounds")])
        return np.geomspace(start, stop, steps)
    return np.linspace(start, stop, steps)


def _spec_at(spec: Spec, param: str, value: float, scale: bool = False) -> Spec:
    """``spec`` with every field at ``param`` set to ``value`` (``scale``: multiplied by it)."""
    return spec.scale(param, float(value)) if scale else spec.replace(param, float(value))


def sweep(spec: Spec, param: str, start: float, stop: float, steps: int, log: bool = False,
          model: str | None = None, equilibrium: str | None = None, scenario: str | None = None,
          progress: Callable[[int], None] | None = None, scale: bool = False) -> SweepResult:
    """Analyse ``scenario`` (default: the spec's first) on a grid of ``param`` and locate crossings.

    Parameters
    ----------
    spec
        The base spec; every field matched by ``param`` is set to each grid value.
    param
        Spec path of a numeric field (``dgs.DG1.m``, ``dgs.*.coupling.Z``, ``system.nominal_voltage``).
    start, stop, steps, log
        Grid: ``steps`` points from ``start`` to ``stop``, geometric when ``log``.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    scenario
        Name of the scenario to sweep (default: the spec's first).
    progress
        Called with 1 after every grid point (the CLI's progress bar); ``None``: silent.
    scale
        ``True`` (``sweep --scale PATH``): the grid values are a common factor multiplying every
        value matched by ``param`` (different values keep their ratios; a coupling's ``Z``
        keeps its angle); ``False``: every matched field is set to the grid value.

    Raises
    ------
    SpecError
        Bad path (names it), bad grid (names ``steps``, ``start`` or ``stop``), or a grid bound
        that makes the spec invalid (names ``start``/``stop`` and the field); the CLI shows
        these as ``--steps``, ``--from``, ``--to``.
    """
    values = grid(start, stop, steps, log)
    sc_name = _validated(spec, param, start, stop, scale, scenario)
    model_name = build_model(spec, model, equilibrium).name
    _check_model_uses(param, model_name)
    c = spec.constraints
    floors = {"min_decay_rate": c.min_decay_rate, "min_damping_ratio": c.min_damping_ratio}

    def evaluate(v: float) -> SweepPoint:
        s = _spec_at(spec, param, v, scale)
        mdl = build_model(s, model, equilibrium)
        sc = next(x for x in s.scenarios if x.name == sc_name)
        try:
            with np.errstate(invalid="ignore"):
                res = analyze_scenario(mdl, sc, participation=False)
        except InfeasibleOperatingPoint as exc:
            return SweepPoint(value=float(v), feasible=False, error=str(exc), outcome="no operating point")
        except IllConditioned as exc:
            return SweepPoint(value=float(v), feasible=False, error=str(exc), outcome="ill-conditioned")
        except SolverFailure as exc:
            return SweepPoint(value=float(v), feasible=False, error=str(exc), outcome="solver failure")
        kept = [m for m in res.modal.eigenvalues if not m.structural]
        eig = tuple(m.eigenvalue for m in kept)
        mult = tuple(m.multiplicity for m in kept)
        crit = res.modal.critical.eigenvalue
        # the damping floor's modes by the one rule of constraints.damping_modes (check, design alike)
        zmin = min(m.damping_ratio for m in damping_modes(res.modal, res.state_matrix, c.damping_modes)[0])
        return SweepPoint(value=float(v), feasible=True, eigenvalues=eig, critical=crit,
                          min_damping=zmin, equilibrium_method=res.op.method,
                          multiplicities=mult if any(k != 1 for k in mult) else ())

    points = []
    for v in values:
        points.append(evaluate(float(v)))
        if progress is not None:
            progress(1)

    crossings, warnings = _crossings(points, _located(c), evaluate)
    for a, b in zip(points[:-1], points[1:], strict=True):
        if a.feasible and b.feasible and a.equilibrium_method != b.equilibrium_method:
            msg = (f"equilibrium method changes from {a.equilibrium_method} to {b.equilibrium_method} "
                   f"between {a.value:g} and {b.value:g}")
            warnings.append(msg)
    crossings.sort(key=lambda c_: (c_.value, c_.constraint or ""))
    return SweepResult(
        name=spec.name, param=param, unit="" if scale else param_unit(spec, param), model=model_name,
        scenario=sc_name, scale=scale,
        grid="log" if log else "linear", points=tuple(points), crossings=tuple(crossings),
        floors=floors, warnings=tuple(dict.fromkeys(warnings)),
    )


def _crossings(points: list[SweepPoint], checks: list, evaluate: Callable[[float], SweepPoint]):
    """Every sign change of a located quantity between neighbouring grid points, by brentq
    (:func:`lvmg_design.design.search.root`): ``(crossings, warnings)``."""
    from .design.search import root as brentq_root

    crossings: list[Crossing] = []
    warnings: list[str] = []
    cache: dict[float, SweepPoint] = {}

    def at(v: float) -> SweepPoint:
        if v not in cache:
            cache[v] = evaluate(v)
        return cache[v]

    for a, b in zip(points[:-1], points[1:], strict=True):
        if not (a.feasible and b.feasible):
            if a.feasible != b.feasible:
                gone = b if a.feasible else a
                what = ("operating point" if gone.outcome in (None, "no operating point")
                        else f"stability verdict ({gone.outcome})")
                warnings.append(f"{what} {'lost' if a.feasible else 'regained'} between "
                                f"{a.value:g} and {b.value:g}; crossings there are not located")
            continue
        for key, fn, (good, bad) in checks:
            fa, fb = fn(a), fn(b)
            if (fa > 0) == (fb > 0):
                continue

            def g(v: float, fn=fn) -> float:
                p = at(v)
                if not p.feasible:
                    raise InfeasibleOperatingPoint(p.label)
                return fn(p)

            try:
                if fa == 0 or fb == 0:
                    root = a.value if fa == 0 else b.value
                else:
                    root = brentq_root(g, a.value, b.value, xtol=_xtol(a.value, b.value), rtol=_RTOL, maxiter=200)
            except InfeasibleOperatingPoint as exc:
                why = ("the operating point is infeasible inside the interval" if str(exc) == "no operating point"
                       else f"{exc} at a point inside the interval")
                warnings.append(f"crossing between {a.value:g} and {b.value:g} not located: {why}")
                continue
            if a.equilibrium_method != b.equilibrium_method:
                warnings.append(f"the equilibrium method changes between {a.value:g} and {b.value:g} "
                                f"({a.equilibrium_method} -> {b.equilibrium_method}); the crossing at "
                                f"{root:.6g} may sit at that switch")
            frm, to = (good, bad) if fa > 0 else (bad, good)
            crossings.append(Crossing(value=float(root), from_=frm, to=to, constraint=key,
                                      bracket=(a.value, b.value)))
    return crossings, warnings


def _validated(spec: Spec, param: str, start: float, stop: float, scale: bool, scenario: str | None) -> str:
    """The swept scenario's name, after the checks of :func:`sweep` (``SpecError`` naming the field)."""
    current = spec.get(param)  # a bad path raises SpecError naming it
    if scale and any(v is None for v in current):
        raise SpecError([(f"scale {param}", "a matched field is not set in the spec (nothing to scale)")])
    for opt, v in (("start", start), ("stop", stop)):
        try:
            _spec_at(spec, param, v, scale)
        except SpecError as exc:
            raise SpecError([(f"{opt} {v:g}", "; ".join(f"{p}: {m}" for p, m in exc.problems))]) from None
    sc_name = scenario or spec.scenarios[0].name
    if sc_name not in [s.name for s in spec.scenarios]:
        known = ", ".join(s.name for s in spec.scenarios)
        raise SpecError([("scenario", f"no scenario named {sc_name!r} (known: {known})")])
    return sc_name


def _located(c) -> list[tuple[str | None, Callable[[SweepPoint], float], tuple[str, str]]]:
    """The located quantities: (constraint key or None, function of a point whose sign is the verdict, labels)."""
    checks: list[tuple[str | None, Callable[[SweepPoint], float], tuple[str, str]]] = [
        (None, lambda p: -p.critical.real, ("stable", "unstable")),
    ]
    if c.min_decay_rate > 0:
        checks.append(("min_decay_rate", lambda p: -p.critical.real - c.min_decay_rate, ("satisfied", "violated")))
    if c.min_damping_ratio > 0:
        checks.append(("min_damping_ratio", lambda p: p.min_damping - c.min_damping_ratio, ("satisfied", "violated")))
    return checks
