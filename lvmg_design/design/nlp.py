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

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import oplimits
from .formulation import NlpOutcome, multipliers_by_label  # noqa: F401  (re-export: robust, tests)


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
          formulation: str = "lmi", cases: list | None = None, verify=None) -> NlpOutcome:
    """Build the NLP for every scenario of ``spec`` and solve it with IPOPT from ``x0``: a dispatcher.

    ``cases``: parameter scenarios sharing the decision variables ``par.x`` (the robust NLP of
    :mod:`.robust`), ``[(spec_k, mdl_k, params_k, tag_k)]``, each with every scenario of its own spec;
    default ``[(spec, mdl, par.params, "")]``.

    ``formulation``: a name of :data:`lvmg_design.design.formulation.FORMULATIONS`: ``"lmi"``
    (Lyapunov/conic-sector certificates, :mod:`.lmi`), ``"spectral"`` (per-mode constraints on the exact
    eigenvalues with exact gradients, :mod:`.spectral`), ``"ssa"`` (smoothed spectral abscissa through
    Lyapunov equations, with the fast-mode projection, :mod:`.ssa`) or ``"modal"`` (fleet scale,
    :mod:`lvmg_design.design.modal`: the whole problem, no symbolic linearisation). The shared part (design variables,
    equilibrium, operating limits) is built here (:func:`_scenario`); the formulation adds the eigenvalue
    constraints of each reduced matrix and solves. Classes of identical units (:mod:`.classes`) add their
    differential blocks as matrices of their own.

    ``verify``: ``x -> Verification``, the caller's verification, for a direct formulation that verifies its
    own answer (``modal``: then the caller's cache holds it, and the answer is not verified twice).
    """
    from . import modal  # noqa: F401  (registers "modal" in FORMULATIONS)
    from .formulation import FORMULATIONS, Builder

    form = FORMULATIONS[formulation]()
    if form.direct:                     # fleet scale (issue 19): numeric rows on the network model itself
        return form.solve_direct(spec, mdl, par, x0, ipopt, **({} if verify is None else {"verify": verify}))
    c = spec.constraints
    b = Builder(par, c.min_decay_rate, c.min_damping_ratio, spec=spec)
    b.add_variables(par.x, x0)
    b.lbx[0], b.ubx[0] = par.lbx, par.ubx
    for expr, lo, hi, label in par.constraints:
        b.add(expr, lo, hi, label)
    cases = [(spec, mdl, par.params, "")] if cases is None else cases
    for sc_spec, sc_mdl, sc_params, sc_tag in cases:
        for sc in sc_spec.scenarios:
            _scenario(b, form, par, x0, sc_spec, sc_mdl, sc_params, sc, sc.name + sc_tag)
    return form.solve(b, ipopt)


def _scenario(b, form, par: Parametrisation, x0, sc_spec, sc_mdl, sc_params, sc, sc_name: str) -> None:
    """One scenario's equilibrium, limits and eigenvalue constraints (a parameter scenario's rows carry its tag)."""
    import casadi as ca

    from . import classes

    c, system = b.spec.constraints, b.spec.system          # the constraints of the spec asked, in every case
    sl = sc_mdl.symbolic(sc, sc_params)
    b.methods[sc_name] = sl.method
    u = sl.unknowns
    nu = u.numel()
    # equilibrium unknowns at the start design, scaled by their magnitude
    if nu:
        Fr = ca.Function("Fr", [u, par.x], [sl.residual], ["u", "x"], ["residual"])
        Jr = ca.Function("Jr", [u, par.x], [ca.jacobian(sl.residual, u)], ["u", "x"], ["jacobian"])
        u0 = newton(lambda v, F=Fr: F(v, x0), lambda v, J=Jr: J(v, x0), sl.guess)
    else:
        u0 = np.zeros(0)
    u_scale = np.maximum(np.abs(u0), 1.0)
    us = ca.SX.sym(f"u_{sc_name}", nu)
    sub_u = us * ca.DM(u_scale)

    def subs(e):
        return ca.substitute(e, u, sub_u) if nu else e

    b.add_variables(us, u0 / u_scale)
    b.add(subs(sl.residual), 0.0, 0.0, f"equilibrium of scenario {sc_name!r}")
    b.add(subs(sl.inequalities), 1e-9, np.inf, f"operating-point feasibility in scenario {sc_name!r}")
    if c.max_frequency_deviation is not None:
        dw = subs(ca.SX(sl.outputs["w_e"])) - system.w_s
        b.add(dw / c.max_frequency_deviation, -1.0, 1.0, f"constraints.max_frequency_deviation in scenario {sc_name!r}")
    if c.max_voltage_deviation is not None:
        dE = subs(ca.SX(sl.outputs["E"])) - system.E_s
        b.add(dE / c.max_voltage_deviation, -1.0, 1.0, f"constraints.max_voltage_deviation in scenario {sc_name!r}")
    # the operating limits (node voltage band, DG loading, frequency band, load served): lvmg_design.oplimits
    for expr, lo, hi, label in oplimits.nlp_rows(sc_spec, sc, sl.outputs, subs):
        b.add(expr, lo, hi, f"{label} in scenario {sc_name!r}")
    # eigenvalue constraints on A_r (and, for classes, on every differential block D_c)
    for tag, A_mat in classes.blocks_of(sl):
        A_mat = subs(A_mat)
        A0 = np.asarray(ca.Function("A0", [us, par.x], [A_mat], ["u", "x"], ["A"])(u0 / u_scale, x0), float)

        def mask(n, tag=tag):
            return classes.differential_mask(sc_spec, sl, tag) if tag else _droop_mask(sc_spec, sc_mdl, sc, n)

        form.add_matrix(b, A_mat, A0, sc_name + tag, mask, bool(tag))
