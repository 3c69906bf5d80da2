"""The design NLP: decision variables, equilibrium as constraints, eigenvalue certificates, IPOPT.

One NLP covers every scenario of the spec:

- design variables ``x`` (scaled to order one) give the per-unit parameters
  ``Z, θ, m, n`` as CasADi expressions (:class:`Parametrisation`);
- per scenario, the model's :meth:`symbolic` linearisation adds its
  equilibrium unknowns ``u`` (scaled by their start values) with the
  equations ``residual(u, x) = 0`` (analytic (15)-(20) in closed form, or the
  exact A4) and ``h(u, x) ≥ 0`` (the feasibility of (17));
- the reduced ``A_r(u, x)`` gets the Lyapunov certificates of
  :mod:`lvmg_design.design.lmi` for ``Re λ ≤ −σ_min`` and ``ζ ≥ ζ_min``;
- the optional limits ``|w_e − w_s| ≤ Δw`` and ``|E_i − E_s| ≤ ΔE``.

Computation only: nothing is printed (IPOPT runs with ``print_level 0``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import oplimits
from . import lmi
from .callback import QUIET


@dataclass
class Parametrisation:
    """Design variables and how they set the per-unit parameters of the model.

    Attributes
    ----------
    x
        CasADi SX column of decision variables (scaled to order one).
    lbx, ubx
        Their bounds.
    starts
        Candidate start values ``[(label, x0)]``, tried in order.
    params
        ``{"Z", "theta", "m", "n"}``: per-unit CasADi expressions of ``x`` (or numbers).
    objective
        CasADi scalar to minimise (order one).
    apply
        ``apply(spec, x_value) -> Spec``: the designed spec (numeric values written back).
    constraints
        Extra scenario-independent constraints ``[(expr, lb, ub, label)]``.
    one_parameter
        ``(name, lower, upper, feasible_above)`` when ``x`` is one scalar factor that can
        be bracketed; None otherwise.
    groups
        Per variable, the name of the DG (or factor) it belongs to: the optimality check steps
        each group alone. None: every variable its own group.
    better_down
        True when decreasing ``x`` improves the objective (min-Z), False when increasing does.
    """

    x: Any
    lbx: np.ndarray
    ubx: np.ndarray
    starts: list[tuple[str, np.ndarray]]
    params: dict[str, Any]
    objective: Any
    apply: Callable[[Any, np.ndarray], Any]
    constraints: list[tuple[Any, float, float, str]] = field(default_factory=list)
    one_parameter: tuple[str, float, float, bool] | None = None
    groups: list[str] | None = None     # per variable, the DG (or factor) it belongs to (optimality steps)
    better_down: bool = True            # a smaller x is a better objective (min-Z); False for max-droop


@dataclass(frozen=True)
class NlpOutcome:
    """What IPOPT returned (no interpretation: :mod:`.problems` verifies it)."""

    success: bool
    return_status: str
    x: np.ndarray                    # design variables at the last iterate
    objective: float
    iterations: int
    seconds: float                   # IPOPT wall time
    build_seconds: float             # building the NLP (symbolic linearisation, certificates)
    variables: int
    constraints: int
    methods: dict[str, str]          # equilibrium used per scenario
    certificates: tuple[str, ...]    # labels of the certificate blocks
    multipliers: dict[str, float] = field(default_factory=dict)   # largest |λ_g| per constraint label
    bound_multipliers: np.ndarray | None = None                    # λ_x of the design variables


def multipliers_by_label(lam_g: np.ndarray, row_labels: list[str]) -> dict[str, float]:
    """Largest ``|λ|`` of the rows of each constraint label (0 where none is active)."""
    out: dict[str, float] = {}
    for lab, v in zip(row_labels, np.abs(np.asarray(lam_g, float).ravel()), strict=False):
        out[lab] = max(out.get(lab, 0.0), float(v))
    return out


def newton(F: Callable, J: Callable, u0: np.ndarray, tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """Damped Newton on ``F(u) = 0`` (used to put the equilibrium unknowns on the start design)."""
    from ..newton import damped_newton

    return damped_newton(F, J, u0, tol, max_iter)[0]


def _droop_mask(spec, mdl, sc, n: int) -> tuple[bool, ...] | None:
    """Per reduced state of ``mdl`` in scenario ``sc``, whether it is a droop state; None where the rule of
    ``constraints.damping_modes`` puts the damping floor on every mode (simplified model, or ``all``)."""
    from ..constraints import floor_on_every_mode, is_droop_state

    rule = spec.constraints.damping_modes
    if rule == "all" or mdl.name == "simplified":
        return None
    states = mdl.linearise(mdl.operating_point(sc)).reduced_states
    if len(states) != n or floor_on_every_mode(states, rule):
        return None
    return tuple(is_droop_state(x) for x in states)


def solve(spec, mdl, par: Parametrisation, x0: np.ndarray, ipopt: dict | None = None,
          formulation: str = "lmi", cases: list | None = None) -> NlpOutcome:
    """Build the NLP for every scenario of ``spec`` and solve it with IPOPT from ``x0``.

    ``cases``: parameter scenarios sharing the decision variables ``par.x`` (the robust NLP of
    :mod:`.robust`), ``[(spec_k, mdl_k, params_k, tag_k)]``, each with every scenario of its own spec;
    default ``[(spec, mdl, par.params, "")]``.

    ``formulation``: ``"lmi"`` (Lyapunov/conic-sector certificates, :mod:`.lmi`), ``"spectral"``
    (per-mode constraints on the exact eigenvalues with exact gradients, :mod:`.spectral`) or ``"ssa"``
    (smoothed spectral abscissa through Lyapunov equations, with the fast-mode projection, :mod:`.ssa`).
    Classes of identical units (:mod:`.classes`) add their differential blocks as matrices of their own.
    """
    import casadi as ca

    from . import classes, spectral, ssa

    if formulation == "modal":            # fleet scale (issue 19): numeric rows on the network model itself
        from . import modal

        return NlpOutcome(**modal.solve(spec, par, x0, mdl.name, ipopt))
    t_build = time.perf_counter()
    c = spec.constraints
    sigma, zeta = c.min_decay_rate, c.min_damping_ratio
    w_s, E_s = spec.system.w_s, spec.system.E_s
    xs = [par.x]
    x_start = [np.asarray(x0, float)]
    lbx, ubx = [par.lbx], [par.ubx]
    g, lbg, ubg = [], [], []
    labels: list[str] = []
    row_labels: list[str] = []       # one label per row of G (for the multipliers)
    methods: dict[str, str] = {}
    spectral_blocks: list = []
    ssa_blocks: list = []

    def add(expr, lo, hi, label):
        expr = ca.vec(ca.SX(expr))
        k = expr.numel()
        if k == 0:
            return
        g.append(expr)
        lbg.append(np.broadcast_to(np.asarray(lo, float), (k,)))
        ubg.append(np.broadcast_to(np.asarray(hi, float), (k,)))
        labels.append(label)
        row_labels.extend([label] * k)

    for expr, lo, hi, label in par.constraints:
        add(expr, lo, hi, label)

    cases = [(spec, mdl, par.params, "")] if cases is None else cases
    for sc_spec, sc_mdl, sc_params, sc_tag, sc in [(*c, sc) for c in cases for sc in c[0].scenarios]:
        sc_name = sc.name + sc_tag        # a parameter scenario's rows carry its tag
        sl = sc_mdl.symbolic(sc, sc_params)
        methods[sc_name] = sl.method
        u = sl.unknowns
        nu = u.numel()
        # equilibrium unknowns at the start design, scaled by their magnitude
        if nu:
            Fr = ca.Function("Fr", [u, par.x], [sl.residual])
            Jr = ca.Function("Jr", [u, par.x], [ca.jacobian(sl.residual, u)])
            u0 = newton(lambda v, F=Fr: F(v, x0), lambda v, J=Jr: J(v, x0), sl.guess)
        else:
            u0 = np.zeros(0)
        u_scale = np.maximum(np.abs(u0), 1.0)
        us = ca.SX.sym(f"u_{sc_name}", nu)
        sub_u = us * ca.DM(u_scale)

        def subs(e, u=u, sub_u=sub_u, nu=nu):
            return ca.substitute(e, u, sub_u) if nu else e

        residual = subs(sl.residual)
        ineq = subs(sl.inequalities)
        xs.append(us)
        x_start.append(u0 / u_scale)
        lbx.append(-np.inf * np.ones(nu))
        ubx.append(np.inf * np.ones(nu))
        add(residual, 0.0, 0.0, f"equilibrium of scenario {sc_name!r}")
        add(ineq, 1e-9, np.inf, f"operating-point feasibility in scenario {sc_name!r}")
        if c.max_frequency_deviation is not None:
            dw = subs(ca.SX(sl.outputs["w_e"])) - w_s
            add(dw / c.max_frequency_deviation, -1.0, 1.0,
                f"constraints.max_frequency_deviation in scenario {sc_name!r}")
        if c.max_voltage_deviation is not None:
            dE = subs(ca.SX(sl.outputs["E"])) - E_s
            add(dE / c.max_voltage_deviation, -1.0, 1.0,
                f"constraints.max_voltage_deviation in scenario {sc_name!r}")
        # the operating limits (node voltage band, DG loading, frequency band, load served): lvmg_design.oplimits
        for expr, lo, hi, label in oplimits.nlp_rows(sc_spec, sc, sl.outputs, subs):
            add(expr, lo, hi, f"{label} in scenario {sc_name!r}")
        # certificates on the balanced, normalised A_r (and, for classes, on every differential block D_c)
        for tag, A_mat in classes.blocks_of(sl):
            A_mat = subs(A_mat)
            where = sc_name + tag
            A0 = np.asarray(ca.Function("A0", [us, par.x], [A_mat])(u0 / u_scale, x0), float)
            if formulation == "ssa":
                A_n, _A0_n, s, cut, fast = ssa.normalise(A_mat, A0)
                rows = ssa.scenario_rows(where, sigma / s, zeta, zeta == 0 or sigma > 0)
                mask = _droop_mask(sc_spec, sc_mdl, sc, A0.shape[0]) if zeta > 0 and not tag else None
                if mask is not None:          # the damping floor on the droop modes only (constraints.damping_modes)
                    from dataclasses import replace as _replace

                    rows = [_replace(r, droop_mask=mask) if r.w.imag > 0 else r for r in rows]
                ssa_blocks.append((A_n, rows, cut, fast))
                labels += [r.label for r in rows]
                continue
            A_n, A0_n, s = lmi.normalise(A_mat, A0)
            n = A0.shape[0]
            if formulation == "spectral":
                rows = spectral.scenario_rows(where, sigma / s, zeta, zeta == 0 or sigma > 0)
                mask = None if zeta == 0 else (classes.differential_mask(sc_spec, sl, tag) if tag
                                               else _droop_mask(sc_spec, sc_mdl, sc, n))
                if mask is not None:          # the damping floor on the droop modes only (constraints.damping_modes)
                    from dataclasses import replace as _replace

                    rows = [_replace(r, droop_mask=mask) if r.w.imag > 0 else r for r in rows]
                spectral_blocks.append((A_n, rows))
                labels += [r.label for r in rows]
                continue
            blocks = []
            if zeta == 0 or sigma > 0:
                M = A_n + (sigma / s) * ca.DM.eye(n)
                blocks.append(lmi.decay_block(M, A0_n + (sigma / s) * np.eye(n),
                                              f"constraints.min_decay_rate in scenario {where!r}"))
            if zeta > 0:
                blocks.append(lmi.sector_block(A_n, A0_n, zeta,
                                               f"constraints.min_damping_ratio in scenario {where!r}"))
            for b in blocks:
                xs.append(b.variables)
                x_start.append(b.start)
                lbx.append(-np.inf * np.ones(b.start.size))
                ubx.append(np.inf * np.ones(b.start.size))
                add(b.equalities, 0.0, 0.0, b.label)
                add(b.trace, 0.0, 1.0, f"{b.label} (certificate size)")

    X = ca.vertcat(*xs)
    G = ca.vertcat(*g)
    nx = par.x.numel()
    if formulation == "ssa":
        blocks_ = [ssa.make_block(X, A_n, rows, cut, k, fast) for k, (A_n, rows, cut, fast) in enumerate(ssa_blocks)]
        build_seconds = time.perf_counter() - t_build
        info = {}
        Xv, ok, status, seconds, iterations = ssa.solve_stages(
            X, par.objective, G, np.concatenate(lbg), np.concatenate(ubg), np.concatenate(lbx),
            np.concatenate(ubx), np.concatenate(x_start), blocks_, ipopt, n_log=nx, info=info)
        f_val = float(ca.Function("f", [X], [par.objective])(Xv))
        mult, lam_x = {}, None
        if "lam_g" in info:
            rl = list(row_labels) + [r.label for b in ssa_blocks for r in b[1]]
            mult = multipliers_by_label(info["lam_g"], rl)
            lam_x = info["lam_x"][:nx]
        return NlpOutcome(success=ok, return_status=status, x=Xv[:nx], objective=f_val, iterations=iterations,
                          seconds=seconds, build_seconds=build_seconds, variables=int(X.numel()),
                          constraints=int(G.numel()) + sum(len(b[1]) for b in ssa_blocks),
                          methods=methods, certificates=tuple(labels), multipliers=mult,
                          bound_multipliers=lam_x)
    if formulation == "spectral":
        build_seconds = time.perf_counter() - t_build
        info: dict = {}
        Xv, ok, status, seconds, iterations = spectral.solve_stages(
            X, par.objective, G, np.concatenate(lbg), np.concatenate(ubg), np.concatenate(lbx),
            np.concatenate(ubx), np.concatenate(x_start), spectral_blocks, ipopt, info=info)
        f_val = float(ca.Function("f", [X], [par.objective])(Xv))
        mult, lam_x = {}, None
        if "lam_g" in info:
            rl = list(row_labels)
            for (_a, rows), k in zip(spectral_blocks, info["rows_per_block"], strict=True):
                per = k // max(len(rows), 1)
                rl += [r.label for r in rows for _ in range(per)]
            mult = multipliers_by_label(info["lam_g"], rl)
            lam_x = info["lam_x"][:nx]
        return NlpOutcome(success=ok, return_status=status, x=Xv[:nx], objective=f_val, iterations=iterations,
                          seconds=seconds, build_seconds=build_seconds, variables=int(X.numel()),
                          constraints=int(G.numel()) + sum(len(r) for _a, r in spectral_blocks),
                          methods=methods, certificates=tuple(labels), multipliers=mult,
                          bound_multipliers=lam_x)
    nlp = {"x": X, "f": par.objective, "g": G}
    opts = {
        **QUIET,
        # the certificate residual is normalised to ⪰ I: a violation δ < 1 of its equalities still leaves
        # −(MᵀP + PM) ⪰ (1 − δ)I, so 1e-6 is far inside; the independent verification judges the answer
        "ipopt.tol": 1e-8,
        "ipopt.constr_viol_tol": 1e-6,
        "ipopt.acceptable_tol": 1e-6,
        "ipopt.acceptable_constr_viol_tol": 1e-5,
        "ipopt.acceptable_iter": 10,
        "ipopt.max_iter": 3000,          # the certificate equalities converge slowly near the optimum
        "ipopt.mu_strategy": "adaptive",
    }
    opts.update(ipopt or {})
    solver = ca.nlpsol("design", "ipopt", nlp, opts)
    build_seconds = time.perf_counter() - t_build
    t0 = time.perf_counter()
    sol = solver(x0=np.concatenate(x_start), lbx=np.concatenate(lbx), ubx=np.concatenate(ubx),
                 lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    seconds = time.perf_counter() - t0
    from .. import _signals

    _signals.checkpoint()         # an interrupt IPOPT swallowed ("user requested stop") ends the run here
    stats = solver.stats()
    return NlpOutcome(
        success=bool(stats.get("success", False)),
        return_status=str(stats.get("return_status", "unknown")),
        x=np.asarray(sol["x"], float).ravel()[:nx],
        objective=float(sol["f"]),
        iterations=int(stats.get("iter_count", -1)),
        seconds=seconds,
        build_seconds=build_seconds,
        variables=int(X.numel()),
        constraints=int(G.numel()),
        methods=methods,
        certificates=tuple(labels),
        multipliers=multipliers_by_label(np.asarray(sol["lam_g"], float), row_labels),
        bound_multipliers=np.asarray(sol["lam_x"], float).ravel()[:nx],
    )
