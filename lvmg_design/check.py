"""check: pass/fail of a proposed DG fleet against the spec's ``constraints``, with margins.

Every scenario is analysed (METHOD.md A3-A5) and evaluated by
:func:`lvmg_design.constraints.evaluate` (decay ``Re λ ≤ −σ_min``, damping ``ζ ≥ ζ_min`` on the
reduced model; optional frequency and voltage deviation limits). Two further margins say how far
the fleet is from a binding constraint along the two design directions of METHOD.md C:

- ``Z factor (-)``: the common factor ``k`` on every coupling impedance magnitude (angles kept,
  :meth:`Spec.scale` of ``dgs.*.coupling.Z``) at which the first constraint binds. For a passing
  scenario ``k < 1`` (the couplings may fall to ``k`` times their value); for a failing one
  ``k > 1`` (they must rise by ``k``).
- ``m factor (-)``: the same for a common factor on every droop gain ``m`` (``dgs.*.m``): ``k > 1``
  when passing (m may rise by ``k``), ``k < 1`` when failing.

Each factor is bracketed by stepping geometrically away from 1 until the smallest relative margin
changes sign, then located by Brent's method to 1e-6 relative. The search stops at a factor of
1e-3 or 1e3 (then the factor is reported as ``None`` with the reason), and where the operating point
ceases to exist (then the factor is that feasibility limit, bisected, and ``limited_by`` says so).
The first binding point along the direction is found; a constraint that binds only beyond a
stretch that passes again would be missed if both lie within one geometric step (ratio 1.25).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .analysis import AnalysisResult, analyze, analyze_scenario
from .constraints import ScenarioCheck, evaluate, relative_margins
from .core import Result
from .errors import InfeasibleOperatingPoint, SolverFailure
from .models import build_model
from .spec import Spec

FACTOR_PATHS = {"Z factor (-)": "dgs.*.coupling.Z", "m factor (-)": "dgs.*.m"}
_STEP = 1.25            # geometric step of the bracketing search
_LIMITS = (1e-3, 1e3)   # factors beyond these are "no limit found"
_RTOL = 1e-7            # brentq tolerance (1e-6 relative promised, with headroom)


@dataclass(frozen=True)
class Factor:
    """Where a common factor on ``path`` makes the first constraint bind."""

    path: str
    value: float | None
    binding: str | None          # the constraint that binds there (or "operating point")
    note: str = ""

    def to_dict(self) -> dict:
        return {"path": self.path, "factor": self.value, "binding": self.binding, "note": self.note}


@dataclass(frozen=True)
class ScenarioVerdict:
    check: ScenarioCheck
    factors: dict[str, Factor] = field(default_factory=dict)
    binding_states: tuple[str, ...] = ()     # the states that participate most in the binding mode

    @property
    def name(self) -> str:
        return self.check.scenario

    @property
    def passed(self) -> bool:
        return self.check.passed

    def to_dict(self) -> dict:
        margins = dict(self.check.margins)
        for key, f in self.factors.items():
            margins[key] = f.value
        return {
            "name": self.name, "pass": self.passed, "critical": dict(self.check.critical),
            "binding": self.check.binding, "violations": list(self.check.violations),
            "margins": margins, "factors": {k: f.to_dict() for k, f in self.factors.items()},
            "binding_states": list(self.binding_states),
            "damping_rule": self.check.damping_rule, "damping_exempt": [dict(m) for m in self.check.exempt],
            "limits": {k: lm.to_dict() for k, lm in self.check.limits.items()},
            "observed": dict(self.check.observed),
        }


@dataclass(frozen=True, repr=False)
class CheckResult(Result):
    """The verdict of every scenario and the analysis it is based on."""

    main_table = "Check"

    analysis: AnalysisResult
    constraints: dict
    scenarios: tuple[ScenarioVerdict, ...]

    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from .text import check_text

        return check_text(self)

    def brief(self) -> dict:
        return {"name": self.analysis.name, "model": self.analysis.model, "passed": self.passed,
                "scenarios": {s.name: s.check.binding for s in self.scenarios}}

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.scenarios)

    @property
    def warnings(self) -> list[str]:
        """The analysis's warnings and the operating limits' (a rated DG overloaded, a node out of band,
        with no limit set: :func:`lvmg_design.oplimits.protective_warnings`)."""
        return list(self.analysis.warnings) + [w for s in self.scenarios for w in s.check.warnings]

    def to_dict(self) -> dict:
        a = self.analysis
        scenarios = []
        for verdict, res in zip(self.scenarios, a.scenarios, strict=True):
            d = verdict.to_dict()
            # the eigenvalues as analyze lists them (a class fleet: with multiplicities), and the
            # multiplicity of the critical mode where it is not 1
            d["eigenvalues"] = res.to_dict(participation=False)["eigenvalues"]
            k = _multiplicity(res.modal, d["critical"])
            if k != 1:
                d["critical"]["multiplicity"] = k
            scenarios.append(d)
        return {
            "pass": self.passed, "name": a.name, "model": a.model,
            "equilibrium_method": a.equilibrium_method, "constraints": dict(self.constraints),
            "warnings": self.warnings, "scenarios": scenarios,
        }

    def summary(self) -> list[str]:
        """The verdict of every scenario (the report's summary)."""
        out = []
        for s in self.scenarios:
            c = s.check
            verdict = "pass" if s.passed else "FAIL (" + ", ".join(c.violations) + ")"
            line = f"scenario {s.name}: {verdict}, binding {c.binding}"
            for k, f in s.factors.items():
                if f.value is not None:
                    line += f"; {k} {f.value:.4g} ({f.binding})"
            out.append(line)
        return out

    def tables(self) -> dict:
        """``Check`` (one row per scenario: verdict, critical mode, margins) and the analysis tables."""
        import pandas as pd

        rows = []
        for s in self.scenarios:
            c = s.check
            row = {"scenario": s.name, "pass": s.passed, "binding": c.binding,
                   "violations": ", ".join(c.violations),
                   "critical Re λ (1/s)": c.critical["re"], "critical Im λ (rad/s)": c.critical["im"],
                   "critical ζ (-)": c.critical["damping_ratio"],
                   "binding mode's dominant states": ", ".join(s.binding_states)}
            for k, v in c.margins.items():
                row[f"margin {k}"] = v
            for k, lm in c.limits.items():
                row[f"{k.split(' (')[0]} binds at"] = lm.text()
            for r in c.observed.get("loading", []):
                row[f"{r['dg']} loading |S|/rating (-)"] = r["loading"]
            if c.observed:
                row["lowest node voltage (pu)"] = c.observed["node_voltage_min"]["V_pu"]
                row["lowest node"] = c.observed["node_voltage_min"]["node"]
                row["load served (-)"] = c.observed["load_served"]
            for k, f in s.factors.items():
                row[k] = f.value
                row[f"{k.split(' ')[0]} binds on"] = f.binding or f.note
            rows.append(row)
        return {"Check": pd.DataFrame(rows), **self.analysis.tables()}


def _binding_states(res, chk: ScenarioCheck, k: int = 3) -> tuple[str, ...]:
    """The ``k`` states with the largest participation in the mode that binds."""
    lam = complex(chk.critical["re"], abs(chk.critical["im"]))
    modes = [m for m in res.modal.modes if m.participation]
    if not modes:
        return ()
    mode = min(modes, key=lambda m: abs(complex(m.re, abs(m.im)) - lam))
    return tuple(mode.dominant(k))


def _multiplicity(modal, critical: dict) -> int:
    """Multiplicity of the mode of ``modal`` that ``critical`` (re, im) names (1 if none matches)."""
    for m in modal.modes:
        if m.re == critical["re"] and m.im == critical["im"]:
            return m.multiplicity
    return 1


#: the two factor searches of a check cost about this many times its analysis (measured: 36 to 62 margin
#: evaluations, 1.6 s / 0.32 s / 5.3 s against 0.01 s / 0.01 s / 0.12 s for the analysis of the two-DG,
#: paper and paper-detailed specs; the larger ratios come from the model build in every evaluation)
FACTOR_COST = 50.0


def check(spec: Spec, model: str | None = None, equilibrium: str | None = None,
          factors: bool = True) -> CheckResult:
    """Check every scenario of ``spec`` against ``spec.constraints`` (with margins and factors).

    Parameters
    ----------
    spec
        The fleet to check; ``spec.constraints`` says what "stable enough" means.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    factors
        Also locate the ``Z factor`` and ``m factor`` margins (the module docstring); without them
        the check costs one analysis.
    """
    import time

    from .limits import Limits

    t0 = time.perf_counter()
    with np.errstate(invalid="ignore"):     # acos outside [-1, 1] under auto: the exact fallback follows
        analysis = analyze(spec, model=model, equilibrium=equilibrium)
    seconds = time.perf_counter() - t0
    s = spec.system
    verdicts = []
    # the factor searches fit a budget (LVMG_MAX_FACTOR_SECONDS): skipped when the estimate exceeds it,
    # and any left when the budget runs out are reported as not located (the verdict does not depend on them)
    budget = Limits.from_env().factor_seconds
    predicted = FACTOR_COST * seconds
    deadline = t0 + seconds + budget
    for sc_spec, res in zip(spec.scenarios, analysis.scenarios, strict=True):
        chk = evaluate(res, spec.constraints, s.E_s, s.w_s, spec=spec)
        fac = {}
        if factors:
            for key, path in FACTOR_PATHS.items():
                if predicted > budget or time.perf_counter() > deadline:
                    why = (f"about {predicted:.3g} s estimated" if predicted > budget else "the budget was used up")
                    fac[key] = Factor(path, None, None, f"not located: {why}, beyond the {budget} s of "
                                                        "LVMG_MAX_FACTOR_SECONDS (the verdict does not depend on it)")
                    continue
                sp_f, note = _free_virtual(spec) if key.startswith("Z") else (spec, "")
                f = binding_factor(sp_f, path, sc_spec.name, model, equilibrium,
                                   rising=(key.startswith("m")) == chk.passed)
                fac[key] = Factor(f.path, f.value, f.binding, "; ".join(x for x in (f.note, note) if x))
        verdicts.append(ScenarioVerdict(check=chk, factors=fac, binding_states=_binding_states(res, chk)))
    return CheckResult(analysis=analysis, constraints=spec.constraints.model_dump(),
                       scenarios=tuple(verdicts))


def _free_virtual(spec: Spec) -> tuple[Spec, str]:
    """``spec`` without explicit ``inner.Rv``/``inner.Lv`` (for the Z factor search), and a note saying so.

    A virtual coupling's ``Rv = coupling.R − rLc`` and ``Lv = coupling.L − Lc`` follow from the coupling
    (:class:`lvmg_design.spec.Inner`); given explicitly, they must equal those values, so a common factor
    on the coupling would contradict them (a spec error at the first step). Dropped, the same fleet is
    scaled with the virtual impedance following the coupling (the physical inductor kept).
    """
    fixed = [d.name for d in spec.dgs if d.inner is not None and (d.inner.Rv is not None or d.inner.Lv is not None)]
    if not fixed:
        return spec, ""
    def drop_virtual(data: dict) -> None:
        for d in data["dgs"]:
            if d.get("name") in fixed and isinstance(d.get("inner"), dict):
                d["inner"].pop("Rv", None)
                d["inner"].pop("Lv", None)

    return spec.edited(drop_virtual), (f"inner.Rv/Lv of {', '.join(fixed)} follow the scaled coupling in this search "
                                   "(the virtual impedance absorbs the factor, the physical inductor kept)")


def scenario_margin(spec: Spec, scenario: str, model: str | None = None,
                    equilibrium: str | None = None) -> tuple[float, str]:
    """Smallest relative margin of one scenario (< 0: fails) and its constraint.

    Each margin of :func:`evaluate` is divided by its natural size (the one that picks the binding
    constraint), so the minimum is a continuous function of the spec's parameters whose sign is the
    verdict (continuous as long as the equilibrium method does not switch, see
    :func:`binding_factor`). Raises ``InfeasibleOperatingPoint`` where no operating point exists.
    """
    value, key, _ = _margin(spec, scenario, model, equilibrium)
    return value, key


def _margin(spec: Spec, scenario: str, model: str | None, equilibrium: str | None) -> tuple[float, str, str]:
    mdl = build_model(spec, model, equilibrium)
    sc = next(x for x in spec.scenarios if x.name == scenario)
    with np.errstate(invalid="ignore"):
        res = analyze_scenario(mdl, sc, participation=False)
    chk = evaluate(res, spec.constraints, spec.system.E_s, spec.system.w_s, spec=spec)
    rel = relative_margins(chk.margins, spec.constraints)
    key = min(rel, key=lambda k: rel[k])
    return rel[key], key, res.op.method


def binding_factor(spec: Spec, path: str, scenario: str, model: str | None = None,
                   equilibrium: str | None = None, rising: bool = True) -> Factor:
    """The common factor on ``path`` nearest to 1 (upwards if ``rising``) where the verdict flips."""
    from .design.search import root as brentq_root

    def g(k: float) -> tuple[float, str, str]:
        return _margin(spec.scale(path, k), scenario, model, equilibrium)

    g1, key1, _ = g(1.0)
    step = _STEP if rising else 1.0 / _STEP
    lo, g_lo, key_lo = 1.0, g1, key1
    k = 1.0
    while True:
        k *= step
        if not (_LIMITS[0] <= k <= _LIMITS[1]):
            side = "rises" if rising else "falls"
            if g1 < 0:
                what = "larger" if rising else "smaller"
                return Factor(path, None, None,
                              f"cannot help: the fleet still fails ({key_lo} binds) with the factor {side} to "
                              f"{k / step:.3g}; a {what} common factor on {path} alone does not make it pass")
            return Factor(path, None, None, f"no constraint binds as the factor {side} to {k / step:.3g}: "
                                            "the fleet passes over that whole range")
        try:
            gk, key_k, _ = g(k)
        except (InfeasibleOperatingPoint, SolverFailure):
            k = _feasibility_limit(g, lo, k)
            gk = g(k)[0]
            if (gk >= 0) == (g_lo >= 0):
                if g1 < 0:
                    return Factor(path, float(k), "operating point",
                                  f"cannot help: the fleet still fails ({key_lo} binds) up to this factor, and "
                                  "beyond it the operating point ceases to exist")
                return Factor(path, float(k), "operating point",
                              "the operating point ceases to exist beyond this factor")
            break
        if (gk >= 0) != (g_lo >= 0) or gk == 0:
            break
        lo, g_lo, key_lo = k, gk, key_k
    try:
        root = brentq_root(lambda x: g(x)[0], lo, k, xtol=_RTOL * max(lo, k), rtol=_RTOL)
    except (InfeasibleOperatingPoint, SolverFailure):  # infeasible inside the bracket
        k = _feasibility_limit(g, lo, k)
        return Factor(path, float(k), "operating point", "the operating point ceases to exist beyond this factor")
    if root is None:                # the margin touches zero without changing sign
        return Factor(path, None, None, f"the margin touches zero between {lo:.6g} and {k:.6g} without a sign change")
    # the constraint that binds: the smallest margin just beyond the root; a switch of the
    # equilibrium method (auto: analytic where feasible, else exact) makes the margin jump there
    eps = 1e-5
    inner, outer = (root * (1 - eps), root * (1 + eps)) if rising else (root * (1 + eps), root * (1 - eps))
    note = ""
    try:
        _, key, m_out = g(outer)
        m_in = g(inner)[2]
        if m_in != m_out:
            note = (f"the verdict flips where the equilibrium method switches ({m_in} -> {m_out}); "
                    "--equilibrium exact gives a continuous margin")
    except (InfeasibleOperatingPoint, SolverFailure):
        key = "operating point"
    return Factor(path, float(root), key, note)


def _feasibility_limit(g, ok: float, bad: float) -> float:
    """Bisect (geometrically, to 1e-6 relative) between a feasible and an infeasible factor."""
    while abs(math.log(bad / ok)) > 1e-6:
        mid = math.sqrt(ok * bad)
        try:
            g(mid)
            ok = mid
        except (InfeasibleOperatingPoint, SolverFailure):
            bad = mid
    return ok
