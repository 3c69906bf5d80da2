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
import time
from dataclasses import dataclass, field

import numpy as np

from ..certify import BracketResult, bracket, verify, worst_margin
from ..errors import IllConditioned, InfeasibleOperatingPoint, SolverFailure, SpecError
from ..models import build_model, network_fleet
from ..spec import Spec
from . import classes, modal, nlp
from .crosscheck import cross_check
from .fidelity import FIDELITY, continuation_models, verification_model  # noqa: F401  (FIDELITY: re-export)
from .outcome import Evidence, Status, decide_status
from .result import DesignResult
from .starts import with_line_start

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
from ..oplimits import FIELDS as _LIMIT_FIELDS  # noqa: E402  (the operating limits, lvmg_design.oplimits)

_CONSTRAINT_OF.update(_LIMIT_FIELDS)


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
    if spec.secondary is not None or any(not ld.is_impedance for ld in spec.loads):
        return "exact"          # the closed form (15)/(19) takes neither (docs/loads.md)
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
        groups = ["common scale"]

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
        groups = [spec.dgs[i].name for i in varied]
        if len(varied) == 1:            # one coupling varied: a one-parameter problem, bracketed
            one = ("z", float(lbx[0]), float(ubx[0]), True)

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
        groups = [spec.dgs[i].name for i in varied] * 2

        def values(xv):
            out = {}
            for k, i in enumerate(varied):
                R, X = Z0[i] * xv[k], Z0[i] * xv[k_ + k]
                out[i] = (math.hypot(R, X), math.atan2(X, R))
            return out

    def apply(sp: Spec, xv) -> Spec:
        items = []
        for i, (Z, th) in values(np.asarray(xv, float)).items():
            name = sp.dgs[i].name
            items += [(f"dgs.{name}.coupling.Z", float(Z)), (f"dgs.{name}.coupling.theta", float(th))]
        return replace_many(sp, items)

    params = {"Z": _per_unit(spec, Z_dg), "theta": _per_unit(spec, th_dg)}
    return nlp.Parametrisation(x=x, lbx=lbx, ubx=ubx, starts=starts, params=params, objective=objective,
                               apply=apply, constraints=constraints, one_parameter=one, groups=groups,
                               better_down=True)


def replace_many(sp: Spec, items: list[tuple[str, float]]) -> Spec:
    """``sp.replace(path, value)`` for every item in turn, with one dump and one validation.

    The same spec as the chained :meth:`Spec.replace` (tested); chained, a design of N DGs validated
    2N specs of N DGs per point (measured: 4400 validations, 4.3 s of a 20-DG per-DG min-Z of 11.6 s).
    """
    return sp.with_values(items)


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
        groups = ["droop factor"]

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
        groups = [f"{spec.dgs[i].name}.{g}" for g in which for i in range(D)]

        def values(xv):
            return {g: [float(xv[a * D + i]) * base[g][i] for i in range(D)] for a, g in enumerate(which)}

    def apply(sp: Spec, xv) -> Spec:
        return replace_many(sp, [(f"dgs.{sp.dgs[i].name}.{g}", float(v))
                                 for g, vals in values(np.asarray(xv, float)).items() for i, v in enumerate(vals)])

    params = {"m": _per_unit(spec, gains["m"]), "n": _per_unit(spec, gains["n"])}
    return nlp.Parametrisation(x=x, lbx=lbx, ubx=ubx, starts=starts, params=params, objective=objective,
                               apply=apply, one_parameter=one, groups=groups, better_down=False)


# -- the shared driver ------------------------------------------------------------------------

#: geometric step of the one-parameter search (as ``check``) and brentq's relative tolerance
_STEP = 1.25
_RTOL = 1e-9
#: the one-parameter answer is where the smallest relative margin reaches this (not 0): exactly on the
#: boundary the Lyapunov-equation certificate fails (P grows like 1/margin; measured: ζ − ζ_min = 1.6e-10
#: fails it on the paper microgrid in network-dynamic); 1e-6 of the natural size moves the answer ~1e-6 relative
TARGET_MARGIN = 1e-6
#: relative size of the optimality step of point 7 (issue 10): a 1 % move of one DG toward a better objective
OPTIMALITY_STEP = 0.01
#: per-DG min-Z counts as worse than the common scale only beyond this relative difference: the LMI
#: certificate keeps its answer ~1e-5 relative inside the boundary, the bracketing ~1e-6
COMMON_SCALE_SLACK = 1e-4
#: class fleets: above this many expanded units the NLP is not run again in a verification model without
#: class aggregation (``detailed``; network-static and network-dynamic aggregate classes exactly,
#: :mod:`lvmg_design.models.network_fleet`, so their NLP is per class at any count: measured before that, on
#: 4 classes of 25 units the expanded network-dynamic NLP did not finish in 400 s); the class design is then
#: moved along its ray until the verification model confirms it
NETWORK_NLP_MAX_UNITS = 20

#: a variable this close (relative) to the bound on its better side is "at its bound" for the optimality step
AT_BOUND = 1e-4


def min_z(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
          ipopt: dict | None = None, formulation: str | None = None) -> DesignResult:
    """Smallest coupling impedances meeting ``spec.constraints`` in every scenario (``design.min_Z``).

    Parameters
    ----------
    spec
        The starting fleet; ``spec.design`` and ``spec.constraints`` define the problem.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    sdp
        Also confirm the answer by the SDP certificate (cvxpy/Clarabel) besides the Lyapunov one.
    ipopt
        Extra CasADi/IPOPT options (e.g. ``{"ipopt.max_wall_time": 60}``).
    formulation
        ``auto`` | ``lmi`` | ``spectral`` | ``ssa`` (overrides ``design.formulation``).

    The answer is verified in ``design.verify_model`` (network-dynamic by default; :func:`_design`).
    """
    result = _design(spec, "min-Z", min_z_parametrisation(spec), model, equilibrium, sdp, ipopt, formulation)
    if not spec.design.min_Z.common_scale:         # also when per-DG found nothing: never a dead end (point 6)
        result = _not_worse_than_common_scale(spec, result, model, equilibrium, sdp)
    return _limit_warnings(cross_check(spec, result))


def max_droop(spec: Spec, model: str | None = None, equilibrium: str | None = None,
              sdp: bool = True, ipopt: dict | None = None, formulation: str | None = None) -> DesignResult:
    """Largest droop gains meeting ``spec.constraints`` in every scenario (``design.max_droop``).

    Parameters
    ----------
    spec
        The starting fleet; ``spec.design`` and ``spec.constraints`` define the problem.
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    sdp
        Also confirm the answer by the SDP certificate (cvxpy/Clarabel) besides the Lyapunov one.
    ipopt
        Extra CasADi/IPOPT options (e.g. ``{"ipopt.max_wall_time": 60}``).
    formulation
        ``auto`` | ``lmi`` | ``spectral`` | ``ssa`` (overrides ``design.formulation``).
    """
    par = max_droop_parametrisation(spec)
    prop = None
    if not spec.design.max_droop.proportional:
        # per-DG max-droop is never worse than proportional (point 6/7 of issue 10): its answer, by bracketing
        # (seconds), is the first start of the per-DG NLP and a candidate answer (_not_worse_than_proportional)
        prop = _proportional_max_droop(spec, model, equilibrium, sdp)
        x_p = _proportional_start(prop, par, model or spec.analysis.model)
        if x_p is not None:
            par.starts.insert(0, ("proportional answer", x_p))
    result = _design(spec, "max-droop", par, model, equilibrium, sdp, ipopt, formulation)
    if prop is not None:
        result = _not_worse_than_proportional(spec, result, prop)
    return _limit_warnings(cross_check(spec, result))


def _limit_warnings(result: DesignResult) -> DesignResult:
    """The design's protective warnings (a rated DG overloaded, a node out of the EN 50160 band, where no limit
    is set: :func:`lvmg_design.oplimits.protective_warnings`) added to its warnings."""
    from dataclasses import replace as dc_replace

    from ..oplimits import design_warnings

    # every design with a verification says so, an optimistic one too (a more faithful model rejecting it
    # does not make an overloaded DG less overloaded)
    if result.verification is None or result.status not in ("solved", "feasible", "optimistic"):
        return result
    extra = [w for w in design_warnings(result.verification) if w not in result.warnings]
    return dc_replace(result, warnings=(*result.warnings, *extra)) if extra else result


#: the per-DG max-droop NLP starts from the proportional answer times this (strictly inside the feasible set:
#: from the boundary point itself IPOPT's first steps leave the set; measured on the 5-DG bus fleet in
#: network-dynamic: the spectral rows stopped with Infeasible_Problem_Detected from it)
PROPORTIONAL_START = 0.95


def _proportional_max_droop(spec: Spec, model, equilibrium, sdp) -> DesignResult | None:
    """Proportional max-droop of ``spec`` by bracketing (None: no common factor fits the bounds)."""
    try:
        prop_spec = spec.edited(lambda data: data["design"]["max_droop"].update(proportional=True))
        par = max_droop_parametrisation(prop_spec)
    except SpecError:
        return None
    return _design(prop_spec, "max-droop", par, model, equilibrium, sdp, None, "auto")


def _proportional_start(prop: DesignResult | None, par: nlp.Parametrisation, design_model: str) -> np.ndarray | None:
    """The proportional factor ``k`` as per-DG variables (every ``x_i = k``), from its verified stage in the
    design model (the per-DG factors share the base gains of :func:`droop_profile`)."""
    if prop is None:
        return None
    for st in prop.continuation or ():
        if st.get("model") == design_model and st.get("verified") and st.get("x"):
            x = np.full(par.lbx.size, PROPORTIONAL_START * float(st["x"][0]))
            return np.clip(x, par.lbx, par.ubx)
    return None


def _mean_factor(spec: Spec, dgs) -> float:
    """Per-DG max-droop objective ``mean(m_i/m_i⁰)`` (and/or ``n``) of the design rows ``dgs``."""
    m0, n0 = droop_profile(spec)
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    base = {"m": m0, "n": n0}
    vals = [row[g] / base[g][i] for g in which for i, row in enumerate(dgs)]
    return float(np.mean(vals))


def _not_worse_than_proportional(spec: Spec, result: DesignResult, prop: DesignResult | None) -> DesignResult:
    """Per-DG max-droop is never worse than proportional max-droop on the same spec (points 6, 7 of issue 10).

    Proportional droop (every factor ``k``) is a special case of the per-DG problem, with objective
    ``mean(k_i) = k``. Where the per-DG answer is worse (a local optimum, a stopped solver) or there is
    none (``infeasible``, ``optimistic``), the verified proportional design is returned with status
    ``feasible`` and a warning saying so.
    """
    from dataclasses import replace as dc_replace

    if prop is None:
        return result
    k = prop.scale if prop.ok else None
    per = _mean_factor(spec, result.dgs) if result.ok else None
    compare = {"proportional": k, "per_dg": per, "proportional_status": prop.status.value}
    opt = dict(result.optimality or {})
    opt["proportional_comparison"] = compare
    if k is not None and (per is None or k > per * (1 + COMMON_SCALE_SLACK)):
        why = (f"the per-DG answer (mean factor {per:.6g}) is worse than the proportional factor {k:.6g}"
               if per is not None else
               f"the per-DG design found none ({result.status}: {result.reason or 'no verified design'})")
        sp = None
        if prop.spec is not None:                  # the designed spec, with the per-DG problem it answers
            sp = prop.spec.edited(lambda data: data["design"]["max_droop"].update(proportional=False))
        return dc_replace(
            prop, status=decide_status(Evidence(verified=True)), spec=sp, scale=None,
            optimality={**(prop.optimality or {}), **opt},
            solver={**prop.solver, "replaced": result.solver, "replaced_by": "proportional bracketing"},
            warnings=(*result.warnings, f"{why}; returning the proportional design (bracketing in "
                      f"{prop.verify_model}), verified, not proven optimal among per-DG designs"),
            continuation=tuple(result.continuation or ()) + tuple(
                {**c, "source": f"proportional {c.get('source', '')}"} for c in prop.continuation or ()),
            dgs=_dg_rows(sp, set(spec.dg_names)) if sp is not None else prop.dgs)
    return dc_replace(result, optimality=opt)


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
    - a network model (below that): ``spectral`` (measured on the paper microgrid, 5 reduced states with
      network-static: the LMI NLP stops at IPOPT's iteration limit after 24 s, the spectral one solves
      in 9 iterations, 0.03 s), with the same ``ssa`` fallback when its IPOPT does not converge.
    """
    if requested not in ("auto", "lmi", "spectral", "ssa", "modal"):
        raise SpecError([("design.formulation",
                          f"unknown formulation {requested!r} (auto, lmi, spectral, ssa or modal)")])
    if requested != "auto":
        return requested
    if variables > 1 and states >= SSA_MIN_STATES:
        return "ssa"
    if model != "simplified":
        return "spectral"
    return "lmi" if states <= LMI_MAX_STATES else "spectral"


def _dg_rows(spec: Spec, varied: set[str]) -> tuple[dict, ...]:
    """One row per spec DG: SI values, and per unit of its rating where it has one (m_pu, n_pu, R_pu, X_pu)."""
    from ..perunit import dg_per_unit

    sysm = spec.system
    w_n = sysm.nominal_frequency
    rows = []
    for d in spec.dgs:
        z = d.coupling.impedance(w_n)
        rows.append({"name": d.name, "Z": abs(z), "theta": math.atan2(z.imag, z.real), "R": z.real,
                     "L": z.imag / w_n, "m": d.m, "n": d.n, "varied": d.name in varied,
                     **dg_per_unit(d.m, d.n, z.real, z.imag, d.rating, w_n, sysm.nominal_voltage, sysm.phases)})
    return tuple(rows)


def _varied_names(spec: Spec, command: str) -> set[str]:
    if command == "min-Z":
        v = spec.design.min_Z.vary
        return set(v if v is not None else spec.dg_names)
    return set(spec.dg_names)


def _worst(spec: Spec, model, equilibrium) -> tuple[float, str, str, float]:
    """(worst relative margin, constraint field, scenario, value reached) of a spec, numerically."""
    from ..analysis import analyze
    from ..constraints import damping_modes, evaluate, relative_margins

    try:
        result = analyze(spec, model=model, equilibrium=equilibrium, participation=False)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        return -math.inf, f"operating point ({exc})", getattr(exc, "scenario", None) or "?", math.nan
    c = spec.constraints
    worst = (math.inf, "", "", math.nan)
    for s in result.scenarios:
        chk = evaluate(s, c, spec.system.E_s, spec.system.w_s, spec=spec)
        for k, rel in relative_margins(chk.margins, c).items():
            if rel < worst[0]:
                if k == "damping (-)":
                    reached = min(m.damping_ratio for m in damping_modes(s.modal, s.state_matrix,
                                                                           c.damping_modes)[0])
                elif k in chk.limits:
                    reached = chk.limits[k].value
                else:
                    reached = {"decay (1/s)": -max(m.re for m in s.modal.modes)}.get(k, math.nan)
                worst = (rel, _CONSTRAINT_OF[k], s.name, reached)
    return worst


def _rel_margin(spec: Spec, model: str, equilibrium: str | None) -> float | None:
    """Smallest relative constraint margin over every scenario (as ``check``); None: no operating point."""
    rel = _worst(spec, model, equilibrium)[0]
    return None if rel == -math.inf else rel


@dataclass
class _Boundary:
    """Answer of a one-parameter search: the best feasible value (or None: none within the bounds)."""

    value: float | None
    at_bound: bool
    root: float | None
    evaluations: int
    seconds: float
    best: float                   # the best value tried when none is feasible
    note: str = ""


def bracket_boundary(margin, start: float, lower: float, upper: float, better_down: bool) -> _Boundary:
    """The best feasible value of one parameter by bracketing the exact margin (point 4 of issue 10).

    ``margin(v)``: smallest relative constraint margin (``≥ 0`` feasible; None where no operating
    point exists). ``better_down``: smaller values are better (min-Z), else larger (max-droop). From
    ``start`` the search steps geometrically (×1.25, as ``check``) toward better values while
    feasible, or toward worse ones until feasible, then locates the boundary with brentq (or by
    bisection where the operating point ceases to exist) to 1e-9 relative and returns the feasible
    end of the final bracket, so the answer itself meets the constraints.
    """
    import time

    from scipy.optimize import brentq

    t0 = time.perf_counter()
    count = 0
    cache: dict[float, float | None] = {}

    def g(v: float) -> float | None:
        nonlocal count
        if v not in cache:
            count += 1
            cache[v] = margin(v)
        return cache[v]

    def ok(v: float) -> bool:
        val = g(v)
        return val is not None and val >= TARGET_MARGIN

    def move(v: float, better: bool) -> float:
        up = (not better_down) if better else better_down
        return min(max(v * _STEP if up else v / _STEP, lower), upper)

    best_end = lower if better_down else upper
    worst_end = upper if better_down else lower
    v = min(max(start, lower), upper)

    def done(value, at_bound, root=None, note=""):
        # none feasible: the value tried with the largest margin (where the constraints come closest)
        tried = [x for x, m in cache.items() if m is not None]
        best = max(tried, key=lambda x: cache[x]) if value is None and tried else v
        return _Boundary(value, at_bound, root, count, time.perf_counter() - t0, best, note)

    if ok(v):
        good = v
        while True:
            if good == best_end:
                return done(good, True, note="the answer is on its bound")
            nv = move(good, True)
            if not ok(nv):
                bad = nv
                break
            good = nv
    else:
        bad = v
        while True:
            if bad == worst_end:
                return done(None, False, note="no value within the bounds meets the constraints")
            nv = move(bad, False)
            if ok(nv):
                good = nv
                break
            bad = nv
    root = None
    if g(bad) is not None:
        try:
            lo_, hi_ = sorted((good, bad))
            root = brentq(lambda x: g(x) - TARGET_MARGIN if g(x) is not None else -1.0, lo_, hi_,
                          xtol=_RTOL * hi_, rtol=_RTOL)
        except ValueError:
            root = None
        if root is not None:
            if ok(root):
                good = root
            else:                      # a hair on the violating side: step back toward the feasible end
                for k in (1, 10, 100, 1000):
                    cand = root + (good - root) * min(1.0, k * _RTOL * abs(root) / max(abs(good - root), 1e-300))
                    if ok(cand):
                        good = cand
                        break
            bad = root if not ok(root) else bad
    # the operating point ceases to exist between them (or brentq left a wide bracket): bisect
    while abs(math.log(bad / good)) > 1e-8 and (root is None or not ok(good)):
        mid = math.sqrt(good * bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return done(good, False, root=root if root is not None else good)


@dataclass
class _Stage:
    """One stage of the continuation: a design made (and verified) in one model."""

    model: str
    method: str | None
    x: np.ndarray | None
    spec: Spec | None
    converged: bool                      # IPOPT converged, or the bracketing found the boundary
    verified: bool                       # verified in this stage's model
    solver: dict
    verification: object | None = None
    boundary: _Boundary | None = None
    outcome: object | None = None
    source: str = ""
    reason: str = ""
    feasible_starts: list = field(default_factory=list)
    repaired: _Stage | None = None


def _objective(par: nlp.Parametrisation):
    import casadi as ca

    f = ca.Function("objective", [par.x], [par.objective])
    return lambda xv: float(f(np.asarray(xv, float)))


def _eq_label(out_methods: dict[str, str], model: str) -> str:
    eq = "exact" if "exact" in out_methods.values() else (next(iter(out_methods.values()), "") or "")
    if not eq and model != "simplified":
        eq = "power-flow"          # the network models' equilibrium is the islanded droop power flow
    return eq


def _one_parameter_stage(spec, command, par, model, equilibrium, sdp, start, margin=None) -> _Stage:
    """Bracketing of the one design parameter in ``model`` (common scale, proportional droop); ``margin``:
    the same measure as :func:`_rel_margin` of the parameter's value, where one is at hand."""
    name, lo, hi, above = par.one_parameter
    method = _resolve_equilibrium(spec, model, equilibrium)
    b = bracket_boundary(margin or (lambda v: _rel_margin(par.apply(spec, np.array([v])), model, method)),
                         float(start), lo, hi, better_down=above)
    solver = {"name": "bracketing", "method": "brentq on the smallest relative constraint margin",
              "parameter": name, "evaluations": b.evaluations, "seconds": b.seconds, "start": float(start),
              "return_status": "boundary located" if b.value is not None else "no feasible value",
              "iterations": b.evaluations, "variables": 1, "constraints": 0, "formulation": "bracketing"}
    if b.value is None:
        return _Stage(model, method, np.array([b.best]), par.apply(spec, np.array([b.best])), False, False,
                      solver, boundary=b, source="bracketing", reason=b.note)
    x = np.array([b.value])
    designed = par.apply(spec, x)
    rel = 0.0 if b.root is None else abs(b.value - b.root) / abs(b.root)
    br = BracketResult(answer=b.value, root=None if b.at_bound else b.root, at_bound=b.at_bound,
                       relative_difference=rel, tolerance=1e-6, seconds=b.seconds, evaluations=b.evaluations,
                       note=b.note or "the answer is the feasible end of the brentq bracket", agrees=True)
    for retreat in (0.0, 1e-6, 1e-5, 1e-4):       # round-off at the boundary: step to the feasible side
        xv = b.value * (1 + retreat) if above else b.value * (1 - retreat)
        x = np.array([min(max(xv, lo), hi)])
        designed = par.apply(spec, x)
        ver = verify(designed, model, method, sdp=sdp, bracket=br)
        if ver.passed:
            break
    solver["retreat"] = retreat
    return _Stage(model, method, x, designed, True, ver.passed, solver, verification=ver, boundary=b,
                  source="bracketing")


def _nlp_stage(spec, command, par, model, equilibrium, sdp, ipopt, formulation, start=None,
               polish: bool = True) -> _Stage:
    """IPOPT in ``model`` from the first feasible start (or ``start``, the previous stage's answer).

    In a network model the stage has a wall-time budget of :data:`NETWORK_NLP_WALL_SECONDS` unless the
    caller sets ``ipopt.max_wall_time``: past it the best verified design is returned (``feasible``).
    """
    if model != "simplified" and not (ipopt or {}).get("ipopt.max_wall_time"):
        ipopt = {**(ipopt or {}), "ipopt.max_wall_time": NETWORK_NLP_WALL_SECONDS}
    method = _resolve_equilibrium(spec, model, equilibrium)
    mdl = build_model(spec, model, method)
    if classes.applies(spec, mdl.name):
        mdl = classes.ClassModel(spec, method)       # one variable and 3 states per class, exact
    if not hasattr(mdl, "symbolic"):
        raise SpecError([("analysis.model", f"model {model!r} has no symbolic linearisation; "
                          "the design commands need one (use --model simplified)")])
    if (formulation or spec.design.formulation) == "modal":      # no symbolic linearisation at fleet scale
        states, form = modal.state_count(spec, mdl), "modal"
    else:
        states = max(mdl.symbolic(sc, par.params).A_r.shape[0] for sc in spec.scenarios)
        form = choose_formulation(formulation or spec.design.formulation, states, mdl.name, par.x.numel())
    starts_ = ([start] if start is not None else []) + list(par.starts)
    scored = [(label, x0, worst_margin(par.apply(spec, x0), model, method)) for label, x0 in starts_]
    feasible = [s for s in scored if s[2] >= 0]
    if form == "ssa":
        feasible = with_line_start(spec, par, feasible, model, method)
    attempts = [(lbl, x0_, None) for lbl, x0_, _m in feasible]
    if not attempts:
        lbl, x0_, _m = max(scored, key=lambda s: s[2])
        attempts = [(lbl, x0_, None)]
    attempts.append((attempts[0][0], attempts[0][1], {"ipopt.mu_strategy": "monotone"}))
    t_nlp = time.perf_counter()
    wall = (ipopt or {}).get("ipopt.max_wall_time")

    def left(opts: dict | None) -> dict:
        """``ipopt`` with ``max_wall_time`` cut to what is left of it: one budget for the whole stage."""
        if wall is None:
            return dict(opts or {})
        return {**(opts or {}), "ipopt.max_wall_time": max(1.0, float(wall) - (time.perf_counter() - t_nlp))}

    for attempt in attempts[:2] if feasible else attempts[:1]:
        label, x0, opts = attempt
        if form in ("spectral", "ssa", "modal") and opts:
            continue           # the monotone-barrier retry is for the certificate equalities
        auto_spectral = form == "spectral" and (formulation or spec.design.formulation) == "auto"
        # under auto the per-mode rows get one short try before the smoothed abscissa takes over (where they
        # stall, they stall for every start: measured 500 iterations at 50 DGs, then 500 more from the next)
        first = {"ipopt.max_iter": AUTO_SPECTRAL_MAX_ITER} if auto_spectral and par.x.numel() > 1 else {}
        out = nlp.solve(spec, mdl, par, x0, ipopt={**first, **(opts or {}), **left(ipopt)}, formulation=form)
        if out.success or first:
            break
    fallback = stopped = None
    if not out.success and form == "spectral" and (formulation or spec.design.formulation) == "auto":
        # the per-mode rows stall where modes coalesce (see choose_formulation): the smoothed abscissa
        fallback = f"spectral: {out.return_status}"
        stopped = (out, label, x0)
        form = "ssa"
        feasible = with_line_start(spec, par, feasible, model, method)
        label, x0 = (feasible[0][0], feasible[0][1]) if feasible else (label, x0)
        out = nlp.solve(spec, mdl, par, x0, ipopt=left(ipopt), formulation=form)
    restarted = None
    if not out.success and (ipopt or {}).get("ipopt.max_iter") is None and form != "modal":
        # (the modal SQP keeps its best verified-feasible point itself: a restart would repeat its budget)
        # IPOPT stopped (restoration failure, iteration limit): once more from its last iterate when that
        # meets the constraints (a fresh barrier from a feasible point; measured on a 10-DG fleet: stopped
        # with Infeasible_Problem_Detected after 345 iterations, then converged from the stopped iterate)
        x_last = np.clip(out.x, par.lbx, par.ubx)
        if worst_margin(par.apply(spec, x_last), model, method) >= 0:
            out2 = nlp.solve(spec, mdl, par, x_last, ipopt=left(ipopt), formulation=form)
            restarted = out.return_status
            if out2.success or worst_margin(par.apply(spec, np.clip(out2.x, par.lbx, par.ubx)), model, method) >= 0:
                out, x0, label = out2, x_last, f"{label}, restarted from the stopped iterate"
    kept = None
    if stopped is not None and not out.success:
        # neither converged: keep the better verified iterate (measured on the 5-DG bus, per-DG max-droop in
        # network-dynamic: the stopped spectral iterate meets the constraints with mean factor 1.06, the
        # ssa one, from a fast-state split fixed at the start, ends unstable)
        f_obj = _objective(par)
        x_sp, x_ss = np.clip(stopped[0].x, par.lbx, par.ubx), np.clip(out.x, par.lbx, par.ubx)
        if worst_margin(par.apply(spec, x_sp), model, method) >= 0 and (
                f_obj(x_sp) < f_obj(x_ss) or worst_margin(par.apply(spec, x_ss), model, method) < 0):
            kept = f"ssa: {out.return_status}"
            (out, label, x0), form = stopped, "spectral"
    solver = {"name": "ipopt", "formulation": form, "states": states,
              "return_status": out.return_status, "iterations": out.iterations,
              "seconds": out.seconds, "build_seconds": out.build_seconds, "variables": out.variables,
              "constraints": out.constraints, "start": label, "feasible_start": bool(feasible)}
    solver["damping_rule"] = _damping_rule_of(spec, mdl.name, form)
    if restarted is not None:
        solver["first_attempt"] = restarted
    if fallback:
        solver["fallback_from"] = fallback
    if kept:
        solver["kept_over"] = kept
    x = np.clip(out.x, par.lbx, par.ubx)
    ver, designed, verified = None, par.apply(spec, x), False
    # retreat towards a verified feasible start if round-off leaves the answer a hair outside
    for t in (0.0, 1e-7, 1e-6, 1e-5, 1e-4):
        xt = x + t * (x0 - x) if feasible else x
        designed = par.apply(spec, xt)
        br = None
        if par.one_parameter is not None:     # an NLP answer of one parameter: brentq confirms it
            _n, lo, hi, above = par.one_parameter
            br = bracket(lambda v: worst_margin(par.apply(spec, np.array([v])), model, method),
                         float(xt[0]), lo, hi, above)
        try:
            ver = verify(designed, model, method, sdp=sdp, bracket=br)
        except IllConditioned:
            # no verdict this near the floor (an eigenvalue straddles it within its accuracy): further in
            ver = None
            continue
        if ver.passed or not feasible:
            break
    if ver is not None and ver.passed:
        solver["retreat"] = t
        x, verified = xt, True
    elif feasible and not out.success and par.one_parameter is None:
        # a stopped iterate outside the constraints: moved back along its ray onto the boundary (_repair), a
        # candidate when it verifies (the best verified design is chosen by _design among the candidates)
        x_rep = _repair(spec, par, x, model, method)
        if x_rep is not None:
            sp_rep = par.apply(spec, x_rep)
            v_rep = verify(sp_rep, model, method, sdp=sdp)
            if v_rep.passed and _objective(par)(x_rep) < _objective(par)(x0):
                x, designed, ver, verified = x_rep, sp_rep, v_rep, True
                solver["repaired"] = "the stopped iterate moved along its ray onto the boundary"
    if verified and polish and (form == "ssa" or not out.success) and par.one_parameter is None:
        # the polish may take as long as the NLP stage did, callbacks included (IPOPT's own seconds leave out
        # the ssa callbacks: 1.5 s of 120 s measured at 40 DGs in network-dynamic, and 20 s moved 4 of 40 DGs)
        x, designed, ver = _polish_stage(spec, par, x, designed, ver, model, method, sdp, solver,
                                         max(out.seconds, time.perf_counter() - t_nlp))
    stage = _Stage(model, method, x, designed, out.success, verified, solver, verification=ver, outcome=out,
                   source="IPOPT")
    stage.solver["equilibrium"] = _eq_label(out.methods, mdl.name)
    stage.solver["wall_seconds"] = time.perf_counter() - t_nlp      # IPOPT with its callbacks, and the polish
    stage.feasible_starts = [(lbl, x0_) for lbl, x0_, _m in feasible]
    return stage


#: wall time (s) of one NLP stage in a network model (spectral try, ssa fallback and restart together) when
#: the caller sets no ``ipopt.max_wall_time``: the stage starts from a verified design (the previous model's
#: answer moved along its ray), so stopping there still returns a verified ``feasible`` design. Measured: the
#: per-DG network-dynamic stages of 20 DGs take 10-20 s; of 40 DGs (bus, two scenarios) they ran past 900 s
NETWORK_NLP_WALL_SECONDS = 120.0

#: time budget of the exact-boundary polish of an ``ssa`` answer (:mod:`.polish`): at least this many seconds,
#: else as long as IPOPT took (the polish then at most doubles the design's solver time)
POLISH_MIN_SECONDS = 20.0
#: the polish ends where the smallest relative margin is this (ζ − ζ_min ≈ 1e-7 for a floor of 0.1), as the
#: one-parameter answers: the 1 % step test needs the margin below each DG's 1 % sensitivity (measured on the
#: 10-DG bus max-droop: 1.4e-6 for the least sensitive DG, so a target of 1e-5 left three DGs unproven).
#: Where the Lyapunov certificates fail by round-off there (network-dynamic: measured on the 10-DG bus at
#: 6.9e-6, passed at 2.7e-5), :func:`_polish_stage` retreats along the design's ray
POLISH_TARGET = TARGET_MARGIN


def _damping_rule_of(spec: Spec, model: str, form: str) -> str:
    """Which modes the NLP's damping rows cover (``solver["damping_rule"]``), in words.

    ``spectral`` and ``ssa`` express ``constraints.damping_modes: droop`` (the droop modes by participation,
    :func:`lvmg_design.nlp._droop_mask`); the ``lmi`` sector certificate is one matrix inequality on the
    whole ``A_r`` and cannot select modes, so it holds every mode to the floor: conservative, and the
    verification (which applies the rule) decides. The simplified model has droop states only.
    """
    c = spec.constraints
    if c.min_damping_ratio <= 0:
        return "no damping floor"
    if c.damping_modes == "all" or model == "simplified":
        return "every mode"
    if form == "lmi":
        return ("every mode: the lmi certificate cannot select the droop modes of constraints.damping_modes: "
                "droop (conservative; the verification applies the rule)")
    return "droop modes by participation (constraints.damping_modes: droop)"


def _polish_stage(spec, par, x, designed, ver, model, method, sdp, solver: dict, ipopt_seconds: float):
    """An ``ssa`` answer moved onto the exact boundary (:func:`lvmg_design.design.polish.polish`), verified.

    The smoothed abscissa is conservative, so its answer sits inside the exact feasible set; the polish
    closes the gap on the exact margins. The polished design replaces the ``ssa`` answer only when the
    verification passes (else a retreat toward the ``ssa`` answer, as :func:`_nlp_stage` does); the
    summary goes into ``solver["polish"]``.
    """
    from .polish import polish

    budget = max(POLISH_MIN_SECONDS, float(ipopt_seconds or 0.0))
    ev = modal.evaluator_for(spec, model, par)      # a modal design: the same measure on its operating points
    x_p, info = polish(spec, par, x, model, method, POLISH_TARGET, budget, margin=ev.margin if ev else None)
    f = _objective(par)
    info["objective_before"], info["objective_after"] = f(x), f(x_p)
    info["accepted"] = False
    if np.array_equal(x_p, x) and "polish" in solver:
        return x, designed, ver                  # polished before and still where it was: keep that summary
    if not np.array_equal(x_p, x):
        # round-off at the boundary: retreat along the polished design's own ray (a uniform margin gain)
        for t in (0.0, 1e-5, 1e-4, 1e-3):
            xt = np.clip(x_p * (1 + t) if par.better_down else x_p * (1 - t), par.lbx, par.ubx)
            if f(xt) > f(x):
                break
            sp = par.apply(spec, xt)
            try:
                v = verify(sp, model, method, sdp=sdp)
            except IllConditioned:       # no verdict this near the floor (its accuracy): a retreat further in
                continue
            if v.passed:
                info.update(accepted=True, retreat=t, objective_after=f(xt))
                x, designed, ver = xt, sp, v
                break
    solver["polish"] = info
    return x, designed, ver


def _repair(spec, par, x, model, method) -> np.ndarray | None:
    """A design along the ray ``f·x`` that meets the constraints in ``model`` (``f ≥ 1`` for min-Z, ``f ≤ 1``
    for max-droop, the smallest such move, by :func:`bracket_boundary`): the continuation's verified start."""
    x = np.asarray(x, float)
    pos = x > 0
    if not np.any(pos):
        return None
    lo_f = max(float(np.max(par.lbx[pos] / x[pos])), 1e-9)
    hi_f = float(np.min(par.ubx[pos] / x[pos]))
    if lo_f > hi_f:
        return None
    b = bracket_boundary(lambda f: _rel_margin(par.apply(spec, np.clip(x * f, par.lbx, par.ubx)), model, method),
                         1.0, lo_f, hi_f, better_down=par.better_down)
    return None if b.value is None else np.clip(x * b.value, par.lbx, par.ubx)


def optimality_steps(par, x: np.ndarray):
    """The 1 % steps of the optimality evidence: ``(group, stepped x or None at its bound)`` per varied DG.

    A DG's variables move together by :data:`OPTIMALITY_STEP` toward the better objective, clipped to the
    bounds; a DG at its bound (within :data:`AT_BOUND` relative: IPOPT's interior point stops a hair
    inside, ~1e-8) has no step.
    """
    groups = list(par.groups) if par.groups is not None else [f"x{k}" for k in range(x.size)]
    down = par.better_down
    for grp in dict.fromkeys(groups):
        idx = [j for j, g in enumerate(groups) if g == grp]
        if down:
            at_bound = all(x[j] <= par.lbx[j] * (1 + AT_BOUND) + 1e-12 for j in idx)
        else:
            at_bound = all(x[j] >= par.ubx[j] * (1 - AT_BOUND) for j in idx)
        if at_bound:
            yield grp, None
            continue
        xs = x.copy()
        for j in idx:
            xs[j] = x[j] * (1 - OPTIMALITY_STEP) if down else x[j] * (1 + OPTIMALITY_STEP)
        yield grp, np.clip(xs, par.lbx, par.ubx)


def binding_multipliers(outcome) -> dict[str, float] | None:
    """IPOPT multipliers of the binding inequality rows, largest first (equilibrium equalities never bind)."""
    if outcome is None or not getattr(outcome, "multipliers", None):
        return None
    mult = {k: v for k, v in outcome.multipliers.items() if v > 1e-8 and not k.startswith("equilibrium of")}
    return dict(sorted(mult.items(), key=lambda kv: -kv[1]))


def _optimality(spec, par, stage: _Stage, vm: str, method) -> dict:
    """Evidence that a design is optimal (point 7 of issue 10), in the verification model.

    Per varied DG (its variables together) not at a bound: a step of :data:`OPTIMALITY_STEP` toward a
    better objective on that DG alone must break a constraint (exact eigenvalues, smallest relative
    margin < 0); plus the IPOPT multipliers of the binding constraints, or the bracketing evidence
    for a one-parameter answer.
    """
    x = np.asarray(stage.x, float)
    steps = []
    ev = modal.evaluator_for(spec, vm, par)      # a modal design: the same measure on its operating points
    for grp, xs in optimality_steps(par, x):
        if xs is None:
            steps.append({"dg": grp, "at_bound": True, "breaks": None, "margin": None})
            continue
        m = ev.margin(xs) if ev is not None else _rel_margin(par.apply(spec, xs), vm, method)
        steps.append({"dg": grp, "at_bound": False, "breaks": m is None or m < 0,
                      "margin": None if m is None else float(m)})
    out: dict = {"step": OPTIMALITY_STEP, "model": vm, "steps": steps,
                 "holds": all(s["breaks"] is not False for s in steps)}
    mult = binding_multipliers(stage.outcome)
    if mult is not None:
        out["multipliers"] = mult
        lam_x = stage.outcome.bound_multipliers
        if lam_x is not None:
            groups = list(par.groups) if par.groups is not None else [f"x{k}" for k in range(x.size)]
            out["bound_multipliers"] = {g: float(v) for g, v in zip(groups, lam_x, strict=False) if abs(v) > 1e-8}
    elif stage.boundary is not None:
        out["bracketing"] = {"root": stage.boundary.root, "at_bound": stage.boundary.at_bound,
                             "evaluations": stage.boundary.evaluations}
    return out


def _stage_summary(st: _Stage, par, vm: str, vm_check: dict | None, objective) -> dict:
    d = {"model": st.model, "source": st.source, "converged": st.converged, "verified": st.verified,
         "objective": objective(st.x) if st.x is not None else None,
         "x": [float(v) for v in st.x] if st.x is not None else None,
         "solver_status": st.solver.get("return_status"), "seconds": st.solver.get("seconds")}
    if st.spec is not None:
        d["dgs"] = [{"name": r["name"], "Z": r["Z"], "m": r["m"], "n": r["n"]} for r in _dg_rows(st.spec, set())]
    if st.verification is not None:
        crit = _critical(st.verification, st.spec.constraints, st.spec)
        d["critical"] = crit
    if vm_check is not None:
        d[f"meets_constraints_in_{vm}"] = vm_check["passed"]
        d[f"worst_margin_in_{vm}"] = vm_check["margin"]
    elif st.model == vm and st.verified is not None:
        d[f"meets_constraints_in_{vm}"] = bool(st.verified)   # a stage in the verification model: its own check
    if st.reason:
        d["reason"] = st.reason
    return d



def _continued_stage(spec, command, par, prev: _Stage, mname: str, equilibrium, sdp, ipopt, formulation,
                     warnings: list, polish: bool = True) -> _Stage:
    """The NLP stage in ``mname`` warm-started from the previous stage's answer (point 3 of issue 10).

    The start is the previous answer where it meets the constraints in ``mname``, else that answer moved
    along its ray until it does (:func:`_repair`, recorded as ``repaired``). A class fleet of more than
    :data:`NETWORK_NLP_MAX_UNITS` expanded units in a model without class aggregation (``detailed``) is
    not re-optimised: the previous class design moved along its ray is what ``mname`` verifies.
    """
    method_vm = _resolve_equilibrium(spec, mname, equilibrium)
    x_from = prev.x
    x_start = None
    if x_from is not None:
        if worst_margin(par.apply(spec, x_from), mname, method_vm) >= 0:
            x_start = x_from
        else:
            x_start = _repair(spec, par, x_from, mname, method_vm)
    repaired = None
    if x_start is not None and x_start is not x_from:
        repaired = _Stage(mname, method_vm, x_start, par.apply(spec, x_start), False, False,
                          {"return_status": "moved along the ray of the previous answer"},
                          source=f"{prev.model} answer moved along its ray")
    start = (f"continued from {prev.model}", x_start) if x_start is not None else None
    units = sum(d.count for d in spec.dgs)
    if (x_start is not None and mname != "simplified" and units > NETWORK_NLP_MAX_UNITS
            and any(d.count > 1 for d in spec.dgs) and not network_fleet.applies(spec, mname)):
        warnings.append(f"{units} units in classes: the {mname} model has no class aggregation, so the "
                        f"NLP is not re-run in it (over {NETWORK_NLP_MAX_UNITS} expanded units); the "
                        f"{prev.model} class design moved along its ray is what {mname} verifies")
        st2 = repaired if repaired is not None else _Stage(
            mname, method_vm, x_start, par.apply(spec, x_start), False, False,
            {"return_status": f"{prev.model} answer, confirmed in {mname} as it is"},
            source=f"{prev.model} answer")
        # the ray point sits on the boundary (relative margin ~1e-6), where the Lyapunov certificate
        # can still fail: retreat along the ray into the feasible side, at most 0.1 %
        t0 = time.perf_counter()
        tries = 0
        for step in (0.0, 1e-5, 1e-4, 1e-3):
            tries += 1
            f = 1.0 + step if par.better_down else 1.0 - step
            xt = np.clip(x_start * f, par.lbx, par.ubx)
            st2.x, st2.spec = xt, par.apply(spec, xt)
            st2.verification = verify(st2.spec, mname, method_vm, sdp=sdp)
            st2.verified = st2.verification.passed
            if st2.verified:
                break
        st2.solver = {"name": "bracketing", "return_status": st2.solver.get("return_status", ""),
                      "method": f"the {prev.model} class design along its ray, boundary in {mname} by brentq",
                      "evaluations": tries, "seconds": time.perf_counter() - t0, "formulation": "bracketing",
                      "states": None, "variables": len(x_start), "constraints": 0}
        return st2
    st2 = _nlp_stage(spec, command, par, mname, equilibrium, sdp, ipopt, formulation, start=start,
                     polish=polish)
    if repaired is not None:
        repaired.verification = verify(repaired.spec, mname, method_vm, sdp=sdp)
        repaired.verified = repaired.verification.passed
        st2.repaired = repaired
    return st2


def _design(spec: Spec, command: str, par: nlp.Parametrisation, model: str | None,
            equilibrium: str | None, sdp: bool, ipopt: dict | None = None,
            formulation: str | None = None) -> DesignResult:
    """Continuation over the models (point 3 of issue 10), statuses ``solved|feasible|optimistic|infeasible``.

    1. solve in the design model (``--model`` / ``analysis.model``): brentq bracketing for one
       parameter, IPOPT otherwise;
    2. where the verification model (:func:`verification_model`) is of higher fidelity, solve again
       in it, warm-started from the first answer (for IPOPT: from that answer moved along its ray
       until it meets the constraints there, a verified start);
    3. ``solved`` = verified in the verification model, optimal (IPOPT converged or the boundary
       bracketed) and the 1 % steps of :func:`_optimality` break a constraint; ``feasible`` =
       verified there, not proven optimal (warning); ``optimistic`` = meets the constraints only in
       the lower-fidelity design model; ``infeasible`` = no design found meets them (reason).
    """
    design_model = model or spec.analysis.model
    vm, vm_reason, notes = verification_model(spec, design_model)
    # fleet scale (issue 19): where the modal formulation applies it designs in the verification model directly
    design_model, formulation = modal.route(spec, par, design_model, vm, formulation)
    models = continuation_models(spec, design_model, vm)
    varied = _varied_names(spec, command)
    objective = _objective(par)
    c = spec.constraints
    constraints = {"min_decay_rate": c.min_decay_rate, "min_damping_ratio": c.min_damping_ratio,
                   "max_frequency_deviation": c.max_frequency_deviation,
                   "max_voltage_deviation": c.max_voltage_deviation, "damping_modes": c.damping_modes,
                   "node_voltage": c.node_voltage, "max_loading": c.max_loading,
                   "frequency_band": c.frequency_band, "min_load_served": c.min_load_served}
    warnings = list(notes)
    stages: list[_Stage] = []
    # one parameter: bracketing (seconds at any size); an explicit lmi/spectral request keeps the NLP
    if par.one_parameter is not None and (formulation or spec.design.formulation) == "auto":
        start = float(par.starts[0][1][0])
        for mname in models:
            st = _one_parameter_stage(spec, command, par, mname, equilibrium, sdp, start)
            stages.append(st)
            if st.x is not None and st.converged:
                start = float(st.x[0])
    else:
        st = _nlp_stage(spec, command, par, design_model, equilibrium, sdp, ipopt, formulation,
                        polish=vm == design_model)      # the exact polish of an ssa answer: in the final model
        stages.append(st)
        for mname in models[1:]:
            stages.append(_continued_stage(spec, command, par, stages[-1], mname, equilibrium, sdp, ipopt,
                                           formulation, warnings, polish=mname == vm))

    final = stages[-1]
    method_vm = final.method
    for st_ in stages:
        rule = st_.solver.get("damping_rule", "")
        if rule.startswith("every mode: the lmi") and f"{st_.model}: {rule}" not in warnings:
            warnings.append(f"{st_.model}: {rule}")
    # candidates verified in the verification model, best objective first
    candidates: list[_Stage] = []
    if final.verified:
        candidates.append(final)
    rep = final.repaired
    if rep is not None and rep.verified:
        candidates.append(rep)
    for lbl, x0 in final.feasible_starts:
        sp0 = par.apply(spec, x0)
        v0 = verify(sp0, vm, method_vm, sdp=sdp)
        if v0.passed:
            candidates.append(_Stage(vm, method_vm, np.asarray(x0, float), sp0, False, True,
                                     {"return_status": "start"}, verification=v0, source=f"start ({lbl})"))
    # auto: a converged ssa answer that lost to a verified candidate (its conservative bound kept it off the
    # exact boundary, into a worse local optimum) gets one try of the exact per-mode rows from the best candidate.
    # Measured on 100 units in 10 classes (bus, network-dynamic): ssa 1.12005 against the simplified answer
    # moved along its ray 1.09592; the exact rows from there 1.02167
    if (candidates and par.one_parameter is None and (formulation or spec.design.formulation) == "auto"
            and final.model == vm and final.solver.get("formulation") == "ssa" and final.converged
            and final.x is not None):
        best0 = min(candidates, key=lambda s: objective(s.x))
        if best0 is not final and best0.x is not None:
            # a second opinion, not a second stage: at most as long as the ssa stage took (10 s at least)
            wall = (ipopt or {}).get("ipopt.max_wall_time") or min(
                NETWORK_NLP_WALL_SECONDS, max(10.0, float(final.solver.get("wall_seconds") or 0.0)))
            try:
                st3 = _nlp_stage(spec, command, par, vm, equilibrium, sdp,
                                 {**(ipopt or {}), "ipopt.max_wall_time": wall}, "spectral",
                                 start=(f"the best verified design ({best0.source})", best0.x))
            except (SolverFailure, InfeasibleOperatingPoint):
                st3 = None
            if st3 is not None and st3.verified and objective(st3.x) < objective(best0.x):
                st3.source = "IPOPT, exact rows from the best verified design"
                stages.append(st3)
                final = st3
                candidates.insert(0, st3)
    vm_checks = {}
    rows = [r for st in stages for r in (st.repaired, st) if r is not None]
    for st in rows:
        if st.x is not None and st.model != vm:
            w = _worst(par.apply(spec, st.x), vm, method_vm)
            vm_checks[id(st)] = {"passed": w[0] >= 0, "margin": w[0] if math.isfinite(w[0]) else None,
                                 "binding": w[1], "scenario": w[2]}
    continuation = []
    for st in stages:                 # a stage's repaired start (its warm start moved along the ray) first
        if st.repaired is not None:
            continuation.append(_stage_summary(st.repaired, par, vm, vm_checks.get(id(st.repaired)), objective))
        continuation.append(_stage_summary(st, par, vm, vm_checks.get(id(st)), objective))

    def result(status, st: _Stage | None, reason=None, optimality=None, extra_warnings=()):
        sp = st.spec if st is not None and st.spec is not None else spec
        solver = dict(final.solver)
        solver["stages"] = [s.solver.get("return_status") for s in stages]
        if st is not None and st is not final and "polish" in st.solver:
            solver["polish"] = st.solver["polish"]          # the returned design's own polish
        crit = None
        if st is not None and st.verification is not None and status in ("solved", "feasible", "optimistic"):
            crit = _critical(st.verification, c, sp)
            if st.boundary is not None and st.boundary.at_bound:
                crit["binding"] = _bound_field(command, par)
            elif optimality and optimality.get("steps") and all(s_["at_bound"] for s_ in optimality["steps"]):
                crit["binding"] = _bound_field(command, par)     # every varied DG on its bound: the bound decides
            if crit["binding"] == _bound_field(command, par):
                crit["binding_limit"] = {"constraint": crit["binding"], "kind": "design bound",
                                         "nearest_constraint": crit["binding_limit"]}
        eq = solver.get("equilibrium") or (
            "power-flow" if (st.model if st else vm) != "simplified" else (st.method if st else "") or "")
        scale = float(st.x[0]) if (st is not None and st.x is not None and par.one_parameter) else None
        return DesignResult(
            command=command, status=status, model=st.model if st is not None else vm,
            equilibrium_method=eq, dgs=_dg_rows(sp, varied), scale=scale, critical=crit,
            verification=st.verification if st is not None else None, reason=reason, solver=solver,
            constraints=constraints, spec=sp, warnings=tuple(warnings + list(extra_warnings)),
            design_model=design_model, verify_model=vm, verify_model_reason=vm_reason,
            continuation=tuple(continuation),
            optimality=optimality,
        )

    if candidates:
        best = min(candidates, key=lambda s: objective(s.x))
        opt = _optimality(spec, par, best, vm, method_vm)
        if (not opt["holds"] and par.one_parameter is None and best.x is not None
                and best.solver.get("name") != "bracketing"):      # not the class design along its ray
            # not proven optimal (an ssa answer inside the exact set, a start, a stopped iterate): moved onto
            # the exact boundary one DG at a time (:mod:`.polish`), then the same evidence again
            x_old = best.x
            best.x, best.spec, best.verification = _polish_stage(
                spec, par, best.x, best.spec, best.verification, vm, method_vm, sdp, best.solver,
                float(best.solver.get("seconds") or 0.0))
            if best.x is not x_old:
                best.source = f"{best.source}, polished onto the exact boundary"
                opt = _optimality(spec, par, best, vm, method_vm)
                if best is final:
                    continuation[-1] = _stage_summary(final, par, vm, None, objective)
        status = decide_status(Evidence(verified=True, optimal=best is final and final.converged,
                                        optimality_holds=bool(opt["holds"])))
        if status is Status.SOLVED:
            return result(status, best, optimality=opt)
        why = []
        if best is not final and final.converged and final.verified and final.x is not None:
            # IPOPT converged, to a local optimum worse than a verified candidate (e.g. the conservative ssa
            # bound pushed it off the exact boundary): the better design is returned, without a KKT proof
            why.append(f"{final.source} in {vm} converged ({final.solver.get('return_status')}) to a worse "
                       f"design (objective {objective(final.x):.6g}) than {best.source} "
                       f"({objective(best.x):.6g}); returning the better one")
        elif best is not final:
            why.append(f"{final.source} in {vm} stopped ({final.solver.get('return_status')}) without a "
                       f"verified optimum; returning the best verified design: {best.source}")
        elif not final.converged and final.solver.get("name") == "bracketing" and len(final.x) > 1:
            why.append(f"the design is the {design_model} answer moved along its ray, not re-optimised in {vm}")
        elif not final.converged:
            why.append(f"IPOPT stopped ({final.solver.get('return_status')}); its last iterate is verified")
        if not opt["holds"]:
            loose = [s["dg"] for s in opt["steps"] if s["breaks"] is False]
            why.append(f"a {OPTIMALITY_STEP:.0%} step on {', '.join(loose)} alone still meets the constraints: "
                       "not proven optimal")
        return result(status, best, optimality=opt,
                      extra_warnings=[f"status feasible (verified in {vm}, not proven optimal): " + "; ".join(why)])
    # nothing verified in the verification model
    lower = [s for s in stages if s.model != vm and s.verified]
    if lower:
        st = lower[-1]
        chk = vm_checks.get(id(st), {})
        reason = (f"the design meets the constraints only in {st.model}; {vm} finds {chk.get('binding', '?')} "
                  f"violated in scenario {chk.get('scenario', '?')!r} (relative margin "
                  f"{chk.get('margin') if chk.get('margin') is not None else float('nan'):.3g}) and no "
                  f"{vm} design was found ({final.solver.get('return_status')})")
        return result(decide_status(Evidence(lower_only=True)), st, reason=reason)
    # infeasible: say which constraint binds at the best point tried
    tried = [(f"{s.source} in {s.model}", s.x) for s in stages if s.x is not None]
    tried += [(lbl, x0) for lbl, x0 in par.starts]
    scored = [(lbl, xv, _worst(par.apply(spec, xv), vm, method_vm)) for lbl, xv in tried]
    lbl, xb, (rel, field_, scen, reached) = max(scored, key=lambda item: item[2][0])
    reached_txt = f"; the best design found ({lbl}) reaches {reached:.4g}" if math.isfinite(reached) else ""
    status_txt = final.solver.get("return_status")
    reason = (f"{field_} cannot be met in scenario {scen!r} within design bounds ({_bound_field(command, par)})"
              f"{reached_txt} ({final.solver.get('name', 'solver')}: {status_txt})")
    if field_.startswith("operating point"):
        reason = f"no feasible operating point in scenario {scen!r}: {field_} ({status_txt})"
    else:                     # limits in conflict: another point tried is worst on another constraint
        near = []
        if par.one_parameter is not None:     # the neighbours of the best value (one bracketing step away)
            for f in (_STEP, 1 / _STEP):
                xn = np.clip(np.asarray(xb, float) * f, par.lbx, par.ubx)
                if not np.allclose(xn, xb):
                    near.append((f"{par.one_parameter[0]} = {float(xn[0]):.4g}", xn,
                                 _worst(par.apply(spec, xn), vm, method_vm)))
        other = [(lb, w) for lb, _x, w in scored + near if w[1] != field_ and math.isfinite(w[0])]
        if other:
            lb, w = max(other, key=lambda item: item[1][0])
            reason += (f"; at {lb} the worst constraint is {w[1]} instead (relative margin {w[0]:.3g} in scenario "
                       f"{w[2]!r}): the constraints conflict there")
    sp_b = par.apply(spec, xb)
    return DesignResult(
        command=command, status=decide_status(Evidence()), model=vm,
        equilibrium_method="power-flow" if vm != "simplified" else (method_vm or ""),
        dgs=_dg_rows(sp_b, varied), scale=None, critical=None, verification=None, reason=reason,
        solver={**final.solver, "stages": [s.solver.get("return_status") for s in stages]},
        constraints=constraints, spec=sp_b, warnings=tuple(warnings), design_model=design_model,
        verify_model=vm, verify_model_reason=vm_reason, continuation=tuple(continuation), binding=field_,
    )


def _bound_field(command: str, par) -> str:
    return "design.min_Z.bounds.Z" if command == "min-Z" else "design.max_droop.bounds"


def _not_worse_than_common_scale(spec: Spec, result: DesignResult, model, equilibrium, sdp) -> DesignResult:
    """Per-DG min-Z is never worse than common-scale min-Z on the same spec (point 7 of issue 10).

    The common scale (every varied coupling × s) is a special case of the per-DG problem; its
    answer (by bracketing, in the verification model) is compared with the per-DG objective
    ``Σ Z_i / Σ Z_i⁰``, which equals ``s`` for it. Where the per-DG answer is worse (a local
    minimum, or a stopped solver), the common-scale design is returned with a warning.
    """
    from dataclasses import replace as dc_replace

    try:
        common_spec = spec.edited(lambda data: data["design"]["min_Z"].update(common_scale=True))
        par = min_z_parametrisation(common_spec)
    except SpecError:
        return result                 # no common scale fits the bounds: nothing to compare
    vm = result.verify_model or result.model
    st = _one_parameter_stage(common_spec, "min-Z", par, vm, equilibrium, sdp, float(par.starts[0][1][0]),
                              margin=modal.common_scale_margin(spec, vm))
    w_n = spec.system.nominal_frequency
    names = _varied_names(spec, "min-Z")
    Z0 = sum(abs(d.coupling.impedance(w_n)) for d in spec.dgs if d.name in names)
    Z_per = sum(d["Z"] for d in result.dgs if d["name"] in names)
    obj_per = Z_per / Z0 if result.ok else None      # no verified per-DG design: the common scale is the answer
    compare = {"common_scale": float(st.x[0]) if st.verified else None, "per_dg": obj_per,
               "seconds": st.solver.get("seconds")}
    opt = dict(result.optimality or {})
    opt["common_scale_comparison"] = compare
    if st.verified and (obj_per is None or float(st.x[0]) < obj_per * (1 - COMMON_SCALE_SLACK)):
        why = (f"the per-DG answer (Σ Z/Σ Z⁰ = {obj_per:.6g}) is worse than the common scale {float(st.x[0]):.6g}"
               if obj_per is not None else f"the per-DG design found none ({result.status}: {result.reason})")
        common = DesignResult(
            command="min-Z", status=decide_status(Evidence(verified=True)), model=vm,
            equilibrium_method=result.equilibrium_method,
            dgs=_dg_rows(st.spec, names), scale=float(st.x[0]),
            critical=_critical(st.verification, spec.constraints, st.spec),
            verification=st.verification, solver={**result.solver, "replaced_by": "common-scale bracketing"},
            constraints=result.constraints, spec=st.spec,
            warnings=(*result.warnings, f"{why} (bracketing in {vm}); returning the common-scale design"),
            design_model=result.design_model, verify_model=vm, verify_model_reason=result.verify_model_reason,
            continuation=result.continuation,
            optimality=opt,
        )
        return common
    return dc_replace(result, optimality=opt)


def _critical(ver, c, spec: Spec) -> dict:
    """The critical mode over every scenario, and the binding constraint named (which limit, where):
    :func:`lvmg_design.oplimits.critical_and_binding`."""
    from ..constraints import _scale
    from ..oplimits import critical_and_binding

    return critical_and_binding(ver, spec, c, _CONSTRAINT_OF, _scale)


