"""The design variables of min-Z and max-droop (``design.min_Z``, ``design.max_droop``) and how they write
back into a spec.

A :class:`lvmg_design.design.nlp.Parametrisation` holds the CasADi variables ``x`` (scaled to order one),
their bounds and starts, the per-unit parameters ``Z, θ, m, n`` as expressions of ``x`` (the NLP's view)
and ``apply(spec, x)`` (the numeric view: the designed spec that every verification reads). Also here:
the equilibrium method decided once per design (:func:`resolve_equilibrium`), the rows of a designed
fleet (:func:`dg_rows`) and the objective as a numeric function (:func:`objective_of`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InfeasibleOperatingPoint, SpecError
from ..spec import Spec
from . import nlp


def units(spec: Spec) -> list[int]:
    """Index of the spec DG of every unit, in :class:`CommonBus` order (a DG with count k: k units)."""
    return [i for i, d in enumerate(spec.dgs) for _ in range(d.count)]


def per_unit(spec: Spec, per_dg: list) -> object:
    import casadi as ca

    return ca.vertcat(*[ca.SX(per_dg[i]) for i in units(spec)])


def resolve_equilibrium(spec: Spec, model: str | None, equilibrium: str | None) -> str | None:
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
    cfg = spec.design.min_Z
    w_n = spec.system.nominal_frequency
    names = cfg.vary if cfg.vary is not None else spec.dg_names
    varied = [spec.dg_names.index(nm) for nm in names]
    z = [d.coupling.impedance(w_n) for d in spec.dgs]
    Z0 = np.array([abs(v) for v in z])
    th0 = np.array([math.atan2(v.imag, v.real) for v in z])
    Z_dg: list = list(Z0)
    th_dg: list = list(th0)
    if cfg.common_scale:
        v = _min_z_common(spec, varied, Z0, th0, Z_dg)
    elif cfg.keep == "angle":
        v = _min_z_angle(spec, varied, Z0, th0, Z_dg)
    else:
        v = _min_z_free(spec, varied, Z0, th0, Z_dg, th_dg)
    values = v.pop("values")

    def apply(sp: Spec, xv) -> Spec:
        items = []
        for i, (Z, th) in values(np.asarray(xv, float)).items():
            name = sp.dgs[i].name
            items += [(f"dgs.{name}.coupling.Z", float(Z)), (f"dgs.{name}.coupling.theta", float(th))]
        return replace_many(sp, items)

    params = {"Z": per_unit(spec, Z_dg), "theta": per_unit(spec, th_dg)}
    return nlp.Parametrisation(params=params, apply=apply, better_down=True, **v)


def _min_z_common(spec, varied, Z0, th0, Z_dg) -> dict:
    """``common_scale``: one factor ``s`` on every varied coupling (fills ``Z_dg``)."""
    import casadi as ca

    lo, hi = spec.design.min_Z.bounds.Z
    s_lo = max(lo / Z0[i] for i in varied)
    s_hi = min(hi / Z0[i] for i in varied)
    if s_lo > s_hi:
        raise SpecError([("design.min_Z.bounds.Z", "no common scale keeps every varied coupling "
                          f"within [{lo:g}, {hi:g}] ohm (their ratio is too large)")])
    x = ca.SX.sym("s")
    for i in varied:
        Z_dg[i] = x * Z0[i]

    def values(xv):
        return {i: (float(xv[0]) * Z0[i], th0[i]) for i in varied}

    return {"x": x, "lbx": np.array([s_lo]), "ubx": np.array([s_hi]), "objective": x, "values": values,
            "starts": [("spec", np.clip([1.0], s_lo, s_hi)), ("upper bound", np.array([s_hi]))],
            "one_parameter": ("scale", s_lo, s_hi, True), "groups": ["common scale"]}


def _min_z_angle(spec, varied, Z0, th0, Z_dg) -> dict:
    """``keep: angle``: ``x_i = Z_i/Z_i⁰`` per varied DG (fills ``Z_dg``)."""
    import casadi as ca

    lo, hi = spec.design.min_Z.bounds.Z
    x = ca.SX.sym("z", len(varied))
    for k, i in enumerate(varied):
        Z_dg[i] = x[k] * Z0[i]
    lbx = np.array([lo / Z0[i] for i in varied])
    ubx = np.array([hi / Z0[i] for i in varied])
    Zsum = float(sum(Z0[i] for i in varied))

    def values(xv):
        return {i: (float(xv[k]) * Z0[i], th0[i]) for k, i in enumerate(varied)}

    # one coupling varied: a one-parameter problem, bracketed
    one = ("z", float(lbx[0]), float(ubx[0]), True) if len(varied) == 1 else None
    return {"x": x, "lbx": lbx, "ubx": ubx, "objective": ca.sum1(x * ca.DM(Z0[varied])) / Zsum,
            "starts": [("spec", np.clip(np.ones(len(varied)), lbx, ubx)), ("upper bound", ubx.copy())],
            "values": values, "one_parameter": one, "groups": [spec.dgs[i].name for i in varied]}


def _min_z_free(spec, varied, Z0, th0, Z_dg, th_dg) -> dict:
    """``keep: none``: ``R_i/Z_i⁰`` and ``X_i/Z_i⁰`` free (fills ``Z_dg`` and ``th_dg``)."""
    import casadi as ca

    lo, hi = spec.design.min_Z.bounds.Z
    k_ = len(varied)
    x = ca.SX.sym("rx", 2 * k_)
    r, xx = x[:k_], x[k_:]
    Zs, constraints = [], []
    for k, i in enumerate(varied):
        Zk = Z0[i] * ca.sqrt(r[k] ** 2 + xx[k] ** 2)
        Z_dg[i] = Zk
        th_dg[i] = ca.atan2(xx[k], r[k])
        Zs.append(Zk)
        constraints.append((Zk, lo, hi, f"design.min_Z.bounds.Z of {spec.dgs[i].name}"))
    base = np.concatenate([np.cos(th0[varied]), np.sin(th0[varied])])
    f_spec = np.clip(1.0, max(lo / Z0[i] for i in varied), min(hi / Z0[i] for i in varied))
    f_hi = min(hi / Z0[i] for i in varied)

    def values(xv):
        out = {}
        for k, i in enumerate(varied):
            R, X = Z0[i] * xv[k], Z0[i] * xv[k_ + k]
            out[i] = (math.hypot(R, X), math.atan2(X, R))
        return out

    return {"x": x, "lbx": np.concatenate([np.full(k_, 1e-6), np.zeros(k_)]),
            "ubx": np.concatenate([[hi / Z0[i] for i in varied]] * 2), "constraints": constraints,
            "starts": [("spec", base * f_spec), ("upper bound", base * f_hi)],
            "objective": sum(Zs) / float(sum(Z0[i] for i in varied)), "values": values,
            "groups": [spec.dgs[i].name for i in varied] * 2}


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

    params = {"m": per_unit(spec, gains["m"]), "n": per_unit(spec, gains["n"])}
    return nlp.Parametrisation(x=x, lbx=lbx, ubx=ubx, starts=starts, params=params, objective=objective,
                               apply=apply, one_parameter=one, groups=groups, better_down=False)



def dg_rows(spec: Spec, varied: set[str]) -> tuple[dict, ...]:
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


def varied_names(spec: Spec, command: str) -> set[str]:
    if command == "min-Z":
        v = spec.design.min_Z.vary
        return set(v if v is not None else spec.dg_names)
    return set(spec.dg_names)



def objective_of(par: nlp.Parametrisation):
    import casadi as ca

    f = ca.Function("objective", [par.x], [par.objective], ["x"], ["f"])
    return lambda xv: float(f(np.asarray(xv, float)))



def bound_field(command: str, par) -> str:
    return "design.min_Z.bounds.Z" if command == "min-Z" else "design.max_droop.bounds"

