"""min-Z and max-droop: the two design problems, their variables, and the verified answer.

Both go the same way (:func:`_design`): pick a start (the spec's own values,
else the most stable corner of the bounds), solve the NLP of
:mod:`lvmg_design.design.nlp` with IPOPT, write the answer back into a spec,
and verify it independently (:func:`lvmg_design.certify.verify`: exact
eigenvalues of every scenario's ``A_r``, Lyapunov-equation and SDP
certificates, and brentq bracketing for one-parameter answers). A design is
"solved" only when the verification passes.
"""

from __future__ import annotations

import math

import numpy as np

from ..certify import bracket, verify, worst_margin
from ..errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from ..models import build_model
from ..spec import Spec
from . import classes, nlp, starts
from .crosscheck import cross_check
from .result import DesignResult

#: ``design.formulation: auto`` uses the Lyapunov-certificate NLP up to this many reduced states and the
#: per-mode spectral constraints above. Measured by benchmarks/bench_design.py: the LMI NLP takes ~1 s at
#: 5 states (2 DGs) but 4-9 s at 8 and 15 s to over 60 s at 14, the spectral one 0.01-0.6 s of IPOPT up to
#: 29 states; at 5 states both are about as fast and the certificates stay smooth where modes coalesce
LMI_MAX_STATES = 5

#: ``auto`` takes ``ssa`` directly from this many reduced states on (20 DGs) when there are several variables
SSA_MIN_STATES = 59

#: IPOPT iteration limit of the per-mode spectral rows under ``design.formulation: auto`` with several
#: design variables, before the ssa fallback: they converge in 25-300 iterations where they converge
#: (benchmarks/bench_design_scale.py, 5-10 DGs) and stall where modes coalesce
AUTO_SPECTRAL_MAX_ITER = 300

#: margin key of :func:`lvmg_design.constraints.evaluate` -> spec field it comes from
_CONSTRAINT_OF = {
    "decay (1/s)": "constraints.min_decay_rate",
    "damping (-)": "constraints.min_damping_ratio",
    "frequency (rad/s)": "constraints.max_frequency_deviation",
    "voltage (V)": "constraints.max_voltage_deviation",
}


def _units(spec: Spec) -> list[int]:
    """Index of the spec DG of every unit, in :class:`CommonBus` order (a DG with count k: k units)."""
    return [i for i, d in enumerate(spec.dgs) for _ in range(d.count)]


def _per_unit(spec: Spec, per_dg: list) -> object:
    import casadi as ca

    return ca.vertcat(*[ca.SX(per_dg[i]) for i in _units(spec)])


def _resolve_equilibrium(spec: Spec, model: str | None, equilibrium: str | None) -> str | None:
    """``auto`` decided once for the whole design: analytic if (17) is feasible in every scenario."""
    name = model or spec.analysis.model
    eq = equilibrium or spec.analysis.equilibrium
    if name != "simplified" or eq != "auto":
        return eq
    from ..models.simplified import SimplifiedModel

    mdl = SimplifiedModel(spec, "analytic")
    try:
        for sc in spec.scenarios:
            mdl.operating_point(sc)
    except InfeasibleOperatingPoint:
        return "exact"
    return "analytic"


# -- min-Z --------------------------------------------------------------------------------------


def min_z_parametrisation(spec: Spec) -> nlp.Parametrisation:
    """Variables of min-Z: coupling magnitudes of the varied DGs (``design.min_Z``).

    - ``common_scale``: one factor ``s`` on every varied ``Z_i∠θ_i`` (angles kept whatever ``keep`` says);
    - ``keep: angle``: ``x_i = Z_i/Z_i⁰`` per varied DG;
    - ``keep: none``: ``R_i/Z_i⁰`` and ``X_i/Z_i⁰`` free (``R_i > 0``, ``X_i ≥ 0``).

    The objective is ``Σ Z_i / Σ Z_i⁰`` over the varied DGs (``Z⁰`` the spec's value),
    within ``bounds.Z`` for every varied coupling.
    """
    import casadi as ca

    cfg = spec.design.min_Z
    w_n = spec.system.nominal_frequency
    names = cfg.vary if cfg.vary is not None else spec.dg_names
    varied = [spec.dg_names.index(nm) for nm in names]
    z = [d.coupling.impedance(w_n) for d in spec.dgs]
    Z0 = np.array([abs(v) for v in z])
    th0 = np.array([math.atan2(v.imag, v.real) for v in z])
    lo, hi = cfg.bounds.Z
    Zsum = float(sum(Z0[i] for i in varied))
    Z_dg: list = list(Z0)
    th_dg: list = list(th0)
    constraints = []
    one = None
    if cfg.common_scale:
        s_lo = max(lo / Z0[i] for i in varied)
        s_hi = min(hi / Z0[i] for i in varied)
        if s_lo > s_hi:
            raise SpecError([("design.min_Z.bounds.Z", "no common scale keeps every varied coupling "
                              f"within [{lo:g}, {hi:g}] ohm (their ratio is too large)")])
        x = ca.SX.sym("s")
        for i in varied:
            Z_dg[i] = x * Z0[i]
        lbx, ubx = np.array([s_lo]), np.array([s_hi])
        starts = [("spec", np.clip([1.0], s_lo, s_hi)), ("upper bound", np.array([s_hi]))]
        objective = x
        one = ("scale", s_lo, s_hi, True)

        def values(xv):
            return {i: (float(xv[0]) * Z0[i], th0[i]) for i in varied}
    elif cfg.keep == "angle":
        x = ca.SX.sym("z", len(varied))
        for k, i in enumerate(varied):
            Z_dg[i] = x[k] * Z0[i]
        lbx = np.array([lo / Z0[i] for i in varied])
        ubx = np.array([hi / Z0[i] for i in varied])
        starts = [("spec", np.clip(np.ones(len(varied)), lbx, ubx)), ("upper bound", ubx.copy())]
        objective = ca.sum1(x * ca.DM(Z0[varied])) / Zsum

        def values(xv):
            return {i: (float(xv[k]) * Z0[i], th0[i]) for k, i in enumerate(varied)}
    else:
        k_ = len(varied)
        x = ca.SX.sym("rx", 2 * k_)
        r, xx = x[:k_], x[k_:]
        Zs = []
        for k, i in enumerate(varied):
            Zk = Z0[i] * ca.sqrt(r[k] ** 2 + xx[k] ** 2)
            Z_dg[i] = Zk
            th_dg[i] = ca.atan2(xx[k], r[k])
            Zs.append(Zk)
            constraints.append((Zk, lo, hi, f"design.min_Z.bounds.Z of {spec.dgs[i].name}"))
        lbx = np.concatenate([np.full(k_, 1e-6), np.zeros(k_)])
        ubx = np.concatenate([[hi / Z0[i] for i in varied]] * 2)
        base = np.concatenate([np.cos(th0[varied]), np.sin(th0[varied])])
        f_spec = np.clip(1.0, max(lo / Z0[i] for i in varied), min(hi / Z0[i] for i in varied))
        f_hi = min(hi / Z0[i] for i in varied)
        starts = [("spec", base * f_spec), ("upper bound", base * f_hi)]
        objective = sum(Zs) / Zsum

        def values(xv):
            out = {}
            for k, i in enumerate(varied):
                R, X = Z0[i] * xv[k], Z0[i] * xv[k_ + k]
                out[i] = (math.hypot(R, X), math.atan2(X, R))
            return out

    def apply(sp: Spec, xv) -> Spec:
        for i, (Z, th) in values(np.asarray(xv, float)).items():
            name = sp.dgs[i].name
            sp = sp.replace(f"dgs.{name}.coupling.Z", float(Z)).replace(f"dgs.{name}.coupling.theta", float(th))
        return sp

    params = {"Z": _per_unit(spec, Z_dg), "theta": _per_unit(spec, th_dg)}
    return nlp.Parametrisation(x=x, lbx=lbx, ubx=ubx, starts=starts, params=params, objective=objective,
                               apply=apply, constraints=constraints, one_parameter=one)


# -- max-droop ----------------------------------------------------------------------------------


def droop_profile(spec: Spec) -> tuple[np.ndarray, np.ndarray]:
    """Base droop gains ``(m⁰, n⁰)`` per spec DG: the spec's own, or ∝ 1/rating where every DG has one.

    With ratings, ``m_i⁰ = m_1·S_1/S_i`` (and ``n`` alike), so that DG 1 keeps its gain at
    factor 1 and the sharing follows the ratings.
    """
    m = np.array([d.m for d in spec.dgs])
    n = np.array([d.n for d in spec.dgs])
    if all(d.rating is not None for d in spec.dgs):
        S = np.array([d.rating for d in spec.dgs])
        m = m[0] * S[0] / S
        n = n[0] * S[0] / S
    return m, n


def max_droop_parametrisation(spec: Spec) -> nlp.Parametrisation:
    """Variables of max-droop (``design.max_droop``).

    ``proportional``: one factor ``k`` with ``m_i = k·m_i⁰`` (and/or ``n_i = k·n_i⁰``),
    so ``m_i/m_j`` is kept exactly; otherwise one factor per DG and gain. The
    objective is ``−k`` (or minus the mean factor), within ``bounds.m``/``bounds.n``.
    """
    import casadi as ca

    cfg = spec.design.max_droop
    m0, n0 = droop_profile(spec)
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[cfg.vary]
    base = {"m": m0, "n": n0}
    bounds = {"m": cfg.bounds.m, "n": cfg.bounds.n}
    gains: dict[str, list] = {"m": [d.m for d in spec.dgs], "n": [d.n for d in spec.dgs]}
    D = len(spec.dgs)
    one = None
    if cfg.proportional:
        lo = max(bounds[g][0] / base[g][i] for g in which for i in range(D))
        hi = min(bounds[g][1] / base[g][i] for g in which for i in range(D))
        if lo > hi:
            raise SpecError([("design.max_droop.bounds", "no common droop factor keeps every DG's gain "
                              "within its bounds (the gains' ratio is too large)")])
        x = ca.SX.sym("k")
        for g in which:
            gains[g] = [x * base[g][i] for i in range(D)]
        lbx, ubx = np.array([lo]), np.array([hi])
        k_spec = float(np.clip(spec.dgs[0].m / m0[0] if "m" in which else spec.dgs[0].n / n0[0], lo, hi))
        starts = [("spec", np.array([k_spec])), ("lower bound", np.array([lo]))]
        objective = -x
        one = ("k", lo, hi, False)

        def values(xv):
            return {g: [float(xv[0]) * base[g][i] for i in range(D)] for g in which}
    else:
        x = ca.SX.sym("k", D * len(which))
        lbx_l, ubx_l, start = [], [], []
        for a, g in enumerate(which):
            for i in range(D):
                gains[g][i] = x[a * D + i] * base[g][i]
                lbx_l.append(bounds[g][0] / base[g][i])
                ubx_l.append(bounds[g][1] / base[g][i])
                start.append(getattr(spec.dgs[i], g) / base[g][i])
        lbx, ubx = np.array(lbx_l), np.array(ubx_l)
        starts = [("spec", np.clip(start, lbx, ubx)), ("lower bound", lbx.copy())]
        objective = -ca.sum1(x) / x.numel()

        def values(xv):
            return {g: [float(xv[a * D + i]) * base[g][i] for i in range(D)] for a, g in enumerate(which)}

    def apply(sp: Spec, xv) -> Spec:
        for g, vals in values(np.asarray(xv, float)).items():
            for i, v in enumerate(vals):
                sp = sp.replace(f"dgs.{sp.dgs[i].name}.{g}", float(v))
        return sp

    params = {"m": _per_unit(spec, gains["m"]), "n": _per_unit(spec, gains["n"])}
    return nlp.Parametrisation(x=x, lbx=lbx, ubx=ubx, starts=starts, params=params, objective=objective,
                               apply=apply, one_parameter=one)


# -- the shared driver ------------------------------------------------------------------------


def min_z(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
          ipopt: dict | None = None, formulation: str | None = None) -> DesignResult:
    """Smallest coupling impedances meeting ``spec.constraints`` in every scenario (``design.min_Z``).

    ``ipopt``: extra CasADi/IPOPT options (e.g. ``{"ipopt.max_wall_time": 60}``); ``formulation``:
    ``auto|lmi|spectral``, overrides ``design.formulation``.
    """
    return cross_check(spec, _design(spec, "min-Z", min_z_parametrisation(spec), model, equilibrium, sdp, ipopt,
                                     formulation))


def max_droop(spec: Spec, model: str | None = None, equilibrium: str | None = None,
              sdp: bool = True, ipopt: dict | None = None, formulation: str | None = None) -> DesignResult:
    """Largest droop gains meeting ``spec.constraints`` in every scenario (``design.max_droop``)."""
    return cross_check(spec, _design(spec, "max-droop", max_droop_parametrisation(spec), model, equilibrium, sdp,
                                     ipopt, formulation))


def choose_formulation(requested: str, states: int, model: str = "simplified", variables: int = 1) -> str:
    """``lmi``, ``spectral`` or ``ssa``: as requested, or for ``auto`` by measurement.

    - simplified model, at most :data:`LMI_MAX_STATES` reduced states: ``lmi`` (the certificates are
      smooth where modes coalesce and as fast as anything at that size);
    - simplified model, larger: ``spectral`` (per-mode rows: 0.01-0.6 s of IPOPT up to 29 states,
      about 1 s of IPOPT for 1000 units in 10 classes), and when its IPOPT does not converge, the design
      is solved again with ``ssa`` (:func:`_design`): the per-mode rows stall where nearly identical
      units put their modes on the floor together (per-DG min-Z of 10 and 20 DGs, benchmarks/
      bench_design_scale.py), the smoothed spectral abscissa of :mod:`.ssa` is smooth there;
    - several design variables and at least :data:`SSA_MIN_STATES` reduced states: ``ssa`` directly
      (per-DG min-Z of 20 and 50 DGs: the per-mode rows did not converge in any run, and their try
      cost 45 s of the 225 s at 50 DGs);
    - a network model: ``spectral`` (measured on the paper microgrid, 5 reduced states with
      network-static: the LMI NLP stops at IPOPT's iteration limit after 24 s, the spectral one solves
      in 9 iterations, 0.03 s), with the same ``ssa`` fallback when its IPOPT does not converge.
    """
    if requested not in ("auto", "lmi", "spectral", "ssa"):
        raise SpecError([("design.formulation", f"unknown formulation {requested!r} (auto, lmi, spectral or ssa)")])
    if requested != "auto":
        return requested
    if variables > 1 and states >= SSA_MIN_STATES:
        return "ssa"
    if model != "simplified":
        return "spectral"
    return "lmi" if states <= LMI_MAX_STATES else "spectral"


def _dg_rows(spec: Spec, varied: set[str]) -> tuple[dict, ...]:
    w_n = spec.system.nominal_frequency
    rows = []
    for d in spec.dgs:
        z = d.coupling.impedance(w_n)
        rows.append({"name": d.name, "Z": abs(z), "theta": math.atan2(z.imag, z.real), "R": z.real,
                     "L": z.imag / w_n, "m": d.m, "n": d.n, "varied": d.name in varied})
    return tuple(rows)


def _varied_names(spec: Spec, command: str) -> set[str]:
    if command == "min-Z":
        v = spec.design.min_Z.vary
        return set(v if v is not None else spec.dg_names)
    return set(spec.dg_names)


def _worst(spec: Spec, model, equilibrium) -> tuple[float, str, str, float]:
    """(worst relative margin, constraint field, scenario, value reached) of a spec, numerically."""
    from ..analysis import analyze
    from ..constraints import _scale, evaluate

    try:
        result = analyze(spec, model=model, equilibrium=equilibrium, participation=False)
    except InfeasibleOperatingPoint as exc:
        return -math.inf, f"operating point ({exc})", exc.scenario or "?", math.nan
    c = spec.constraints
    worst = (math.inf, "", "", math.nan)
    for s in result.scenarios:
        chk = evaluate(s, c, spec.system.E_s, spec.system.w_s)
        for k, v in chk.margins.items():
            rel = v / _scale(k, c)
            if rel < worst[0]:
                reached = {"decay (1/s)": -max(m.re for m in s.modal.modes),
                           "damping (-)": min(m.damping_ratio for m in s.modal.modes)}.get(k, math.nan)
                worst = (rel, _CONSTRAINT_OF[k], s.name, reached)
    return worst


def _design(spec: Spec, command: str, par: nlp.Parametrisation, model: str | None,
            equilibrium: str | None, sdp: bool, ipopt: dict | None = None,
            formulation: str | None = None) -> DesignResult:
    mdl_name = model or spec.analysis.model
    method = _resolve_equilibrium(spec, model, equilibrium)
    mdl = build_model(spec, model, method)
    if classes.applies(spec, mdl.name):
        mdl = classes.ClassModel(spec, method)       # one variable and 3 states per class, exact
    if not hasattr(mdl, "symbolic"):
        raise SpecError([("analysis.model", f"model {mdl_name!r} has no symbolic linearisation; "
                          "the design commands need one (use --model simplified)")])
    varied = _varied_names(spec, command)
    states = max(mdl.symbolic(sc, par.params).A_r.shape[0] for sc in spec.scenarios)
    form = choose_formulation(formulation or spec.design.formulation, states, mdl.name, par.x.numel())
    c = spec.constraints
    constraints = {"min_decay_rate": c.min_decay_rate, "min_damping_ratio": c.min_damping_ratio,
                   "max_frequency_deviation": c.max_frequency_deviation,
                   "max_voltage_deviation": c.max_voltage_deviation}

    # start: the first candidate that meets the constraints (checked numerically), else the best one
    scored = []
    for label, x0 in par.starts:
        scored.append((label, x0, worst_margin(par.apply(spec, x0), model, method)))
    feasible = [s for s in scored if s[2] >= 0]
    if form == "ssa":
        feasible = starts.with_line_start(spec, par, feasible, model, method)
    # IPOPT from the first feasible start; if it does not converge, once more from the next feasible
    # start or with a monotone barrier (the certificate equalities can make IPOPT zigzag)
    attempts = [(lbl, x0_, None) for lbl, x0_, _m in feasible]
    if not attempts:
        lbl, x0_, _m = max(scored, key=lambda s: s[2])
        attempts = [(lbl, x0_, None)]
    attempts.append((attempts[0][0], attempts[0][1], {"ipopt.mu_strategy": "monotone"}))
    for attempt in attempts[:2] if feasible else attempts[:1]:
        label, x0, opts = attempt
        if form in ("spectral", "ssa") and opts:
            continue           # the monotone-barrier retry is for the certificate equalities
        auto_spectral = form == "spectral" and (formulation or spec.design.formulation) == "auto"
        # under auto the per-mode rows get one short try before the smoothed abscissa takes over (where they
        # stall, they stall for every start: measured 500 iterations at 50 DGs, then 500 more from the next)
        first = {"ipopt.max_iter": AUTO_SPECTRAL_MAX_ITER} if auto_spectral and par.x.numel() > 1 else {}
        out = nlp.solve(spec, mdl, par, x0, ipopt={**first, **(opts or {}), **(ipopt or {})}, formulation=form)
        if out.success or first:
            break
    fallback = None
    if not out.success and form == "spectral" and (formulation or spec.design.formulation) == "auto":
        # the per-mode rows stall where modes coalesce (see choose_formulation): the smoothed abscissa
        fallback = f"spectral: {out.return_status}"
        form = "ssa"
        feasible = starts.with_line_start(spec, par, feasible, model, method)
        label, x0 = (feasible[0][0], feasible[0][1]) if feasible else (label, x0)
        out = nlp.solve(spec, mdl, par, x0, ipopt=ipopt, formulation=form)
    solver = {"name": "ipopt", "formulation": form, "states": states,
              "return_status": out.return_status, "iterations": out.iterations,
              "seconds": out.seconds, "build_seconds": out.build_seconds, "variables": out.variables,
              "constraints": out.constraints, "start": label, "feasible_start": bool(feasible)}
    if fallback:
        solver["fallback_from"] = fallback
    eq_method = "exact" if "exact" in out.methods.values() else (next(iter(out.methods.values()), "") or "")
    if not eq_method and mdl.name != "simplified":
        eq_method = "power-flow"          # the network models' equilibrium is the islanded droop power flow

    def result(status, sp, verification=None, reason=None, scale=None, critical=None):
        return DesignResult(
            command=command, status=status, model=mdl.name, equilibrium_method=eq_method,
            dgs=_dg_rows(sp, varied), scale=scale, critical=critical, verification=verification,
            reason=reason, solver=solver, constraints=constraints, spec=sp,
        )

    x = np.clip(out.x, par.lbx, par.ubx)
    if out.success:
        # retreat towards a verified feasible start if round-off leaves the answer a hair outside
        ver = None
        for t in (0.0, 1e-7, 1e-6, 1e-5, 1e-4):
            xt = x + t * (x0 - x) if feasible else x
            designed = par.apply(spec, xt)
            br = None
            if par.one_parameter is not None:
                _n, lo, hi, above = par.one_parameter
                br = bracket(lambda v: worst_margin(par.apply(spec, np.array([v])), model, method),
                             float(xt[0]), lo, hi, above)
            ver = verify(designed, model, method, sdp=sdp, bracket=br)
            if ver.passed or not feasible:
                break
        if ver.passed:
            solver["retreat"] = t
            return result("solved", designed, ver, scale=float(xt[0]) if par.one_parameter else None,
                          critical=_critical(ver, c))
        raise SolverFailure(
            f"{command}: IPOPT reported {out.return_status}, but the answer failed the independent "
            f"verification ({_failed(ver)}); not reporting it as solved"
        )
    if feasible:
        raise SolverFailure(
            f"{command}: IPOPT stopped with {out.return_status} although the start ({label}) meets the "
            f"constraints; no verified optimum"
        )
    # no feasible start and no converged answer: the design is infeasible; say which constraint binds
    candidates = [(lbl, x0_) for lbl, x0_, _ in scored] + [("last IPOPT iterate", x)]
    best = max(((lbl, xv, _worst(par.apply(spec, xv), model, method)) for lbl, xv in candidates),
               key=lambda item: item[2][0])
    lbl, xb, (rel, field, scen, reached) = best
    bounds_note = "within design bounds"
    reached_txt = f"; the best design found ({lbl}) reaches {reached:.4g}" if math.isfinite(reached) else ""
    reason = (f"{field} cannot be met in scenario {scen!r} {bounds_note}{reached_txt} "
              f"(IPOPT: {out.return_status})")
    if field.startswith("operating point"):
        reason = f"no feasible operating point in scenario {scen!r}: {field} (IPOPT: {out.return_status})"
    return result("infeasible", par.apply(spec, xb), reason=reason)


def _critical(ver, c) -> dict:
    """The binding mode over every scenario (smallest margin relative to its natural size)."""
    from ..constraints import _scale

    s = min(ver.scenarios, key=lambda s: s.check.margins[s.check.binding] / _scale(s.check.binding, c))
    return {**s.check.critical, "scenario": s.scenario,
            "binding": _CONSTRAINT_OF.get(s.check.binding, s.check.binding)}


def _failed(ver) -> str:
    parts = []
    for s in ver.scenarios:
        if not s.check.passed:
            parts.append(f"eigenvalues in {s.scenario!r}: {', '.join(s.check.violations)}")
        if not s.certificate.passed:
            parts.append(f"Lyapunov certificate in {s.scenario!r}")
    if ver.bracket is not None and not ver.bracket.agrees:
        b = ver.bracket
        parts.append(f"bracketing root {b.root} vs answer {b.answer} ({b.note or 'differs'})")
    return "; ".join(parts) or "unknown"
