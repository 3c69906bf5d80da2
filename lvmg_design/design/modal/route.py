"""The modal formulation's entry points: where it applies, the design with its verification retreat
(:func:`solve`), the route of ``auto`` and the evaluator kept for the driver's evidence."""

from __future__ import annotations

import math
import time

import numpy as np

from .evaluator import ModalEvaluator
from .optimise import MAX_ITER, feasible_start, optimise_sqp

#: moves along the answer's ray tried when the verification (eigenvalues of the whole A_r and the Lyapunov
#: certificate, :func:`lvmg_design.certify.verify`) does not pass it (see solve); up to 0.1 (measured on 10
#: DGs at one common bus: the answer 0.99330, where the verification cannot decide, -12.7+126j known to
#: ±0.004 1/s, is violated by the whole matrix at moves of 1e-3 and 1e-2 and verified at 3e-2)
RETREATS = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)
#: the move is not refined below this width (its objective cost is ~t relative: 1e-4 is far below the 1 %
#: steps of the evidence; measured at 50 DGs, max-droop: four verified bisections of a 1e-4..3e-4 bracket,
#: 1.8 s each, for a move of 1.5e-4)
RETREAT_RESOLUTION = 1e-4


def applies(spec, model: str, par) -> bool:
    """Whether the modal formulation can design this problem in ``model``: a network model (class fleets in
    the class-aggregated network, GFL units with count 1) or the simplified model (single units, no GFL unit:
    :mod:`lvmg_design.design.modal.simplified`), no frequency/voltage deviation limits, several variables."""
    if model == "simplified":
        return (all(d.count == 1 for d in spec.dgs) and not spec.gfls) and _rows_cover(spec, par)
    if model not in ("network-static", "network-dynamic"):
        return False
    # class fleets (count > 1): the class-aggregated network of models/network_fleet.py (common mode and each
    # class's differential block); a GFL class's differential PLL block has no rows here yet
    classes = any(d.count > 1 for d in spec.dgs)
    if any(g.count != 1 for g in spec.gfls) or not _rows_cover(spec, par):
        return False
    from ...errors import SpecError
    from ...models.network import Network

    try:
        if classes:
            from ...models.network_fleet import class_network

            class_network(spec)
        else:
            Network.from_spec(spec)
    except SpecError:
        return False
    return True


def _rows_cover(spec, par) -> bool:
    """Whether the modal rows model every constraint of the problem (either model): several variables, no
    frequency/voltage deviation limit; operating limits (lvmg_design.oplimits), voltage-dependent loads and
    secondary loops have no rows or states in this formulation (the other formulations design those problems),
    nor the parametrisation's own constraints."""
    c = spec.constraints
    if par.x.numel() < 2 or c.max_frequency_deviation is not None or c.max_voltage_deviation is not None:
        return False
    if any(getattr(c, k, None) is not None for k in ("node_voltage", "max_loading", "frequency_band",
                                                      "min_load_served")):
        return False
    if getattr(spec, "secondary", None) is not None or any(not ld.is_impedance for ld in spec.loads):
        return False
    return not getattr(par, "constraints", None)


def solve(spec, par, x0: np.ndarray, model: str, ipopt: dict | None = None, mdl=None, verify=None) -> dict:
    """The modal design from ``x0`` in ``model``: the fields of :class:`lvmg_design.design.nlp.NlpOutcome`
    (a dict, so that this module does not import :mod:`lvmg_design.design.nlp`, which dispatches here).

    The answer must also pass the verification (:func:`lvmg_design.certify.verify`: a dense
    eigen-decomposition of the whole stiff ``A_r`` and the Lyapunov certificate). Where the optimum puts
    two modes into coalescence on the floor (a defective double eigenvalue: they move like the square root
    of a perturbation; measured on the 10-DG bus, a 1e-6 relative move changes the binding ζ by 2e-4), that
    measure and the decoupled one of :func:`_slow_eig` differ by up to ~1e-3 relative; the answer is then
    moved along its ray (every coupling ``×(1 + t)``, every gain ``×(1 − t)``, :data:`RETREATS`, the
    smallest such move to a quarter decade) until the verification passes it.

    ``verify``: ``x -> Verification`` of the caller (the design stage's own, cached, so that the stage does not
    verify the answer a second time: measured 9.4 s a verification at 100 DGs); default
    :func:`lvmg_design.certify.verify` without the SDP.
    """
    if verify is None:
        from ...certify import verify as _certify

        def verify(xv):
            return _certify(par.apply(spec, xv), model, None, sdp=False)

    t_b = time.perf_counter()
    if model == "simplified":                   # the closed-form state matrix (design/modal/simplified.py)
        from ...models import build_model
        from .simplified import SimplifiedModalEvaluator

        ev = SimplifiedModalEvaluator(spec, par, mdl if mdl is not None else build_model(spec, model))
    else:                                       # built already for the proportional design (proportional_margin)
        ev = evaluator_for(spec, model, par) or ModalEvaluator(spec, par, model)
    build = time.perf_counter() - t_b
    wall = (ipopt or {}).get("ipopt.max_wall_time")
    max_iter = int((ipopt or {}).get("ipopt.max_iter") or MAX_ITER)
    max_points = (ipopt or {}).get("modal.max_points")
    t0 = time.perf_counter()

    def left():
        return None if not wall else max(1.0, float(wall) - (time.perf_counter() - t0))

    out = optimise_sqp(ev, feasible_start(ev, np.asarray(x0, float)), max_iter=max_iter, max_seconds=left(),
                       max_points=None if max_points is None else int(max_points))
    x, status = out.x, f"modal SQP: {out.status}"
    pt = ev.point(x, gradients=False)
    if pt is not None:
        ev.accept(pt)                       # the evidence's power flows start from the answer's
    remember(spec, par, model, ev)

    if not _passes(ev, x, verify, measured=False):    # also a stopped search's best point
        t = _retreat(ev, par, x, verify)
        if t is not None:
            x = _moved(par, x, t)
            status = f"{status}; moved {t:.1e} along its ray into the verification's feasible set"
    return dict(success=out.success, return_status=status, x=x,
                      objective=float(ev.f_fun(x)[0]), iterations=out.iterations, seconds=time.perf_counter() - t0,
                      build_seconds=build, variables=par.x.numel(), constraints=out.rows,
                      methods={sc.name: "power-flow" for sc in spec.scenarios}, certificates=(),
                      multipliers=out.multipliers, bound_multipliers=out.bound_multipliers)


def _passes(ev: ModalEvaluator, xv, verify, measured: bool = True) -> bool:
    """The verification of problems._nlp_stage (eigenvalues and certificate), after the exact measure on this
    evaluator (a point it finds violated is not verified either; ``measured``: known to pass it already)."""
    from ..search import verified_or_none  # no verdict possible there (IllConditioned): not verified

    if not (measured or _inside(ev, xv)):
        return False
    v = verified_or_none(verify, xv)
    return v is not None and v.passed


def _inside(ev: ModalEvaluator, xv) -> bool:
    """``xv`` meets the constraints by the exact measure (:meth:`ModalEvaluator.worst`); a violation the rows' error
    bounds support (:meth:`Point.supported_breach`) needs no exact measure. A point the rows put inside still takes
    the exact measure: the verification that follows refuses a verdict the whole matrix's arithmetic cannot support
    (``IllConditioned``), which the exact measure reports as outside."""
    pt = ev.point(xv, gradients=False)
    if pt is not None and pt.worst > 0 and pt.supported_breach():
        return False
    return ev.worst(xv)[0] >= 0


def _moved(par, x: np.ndarray, t: float) -> np.ndarray:
    """``x`` moved by ``t`` along its ray (every coupling ``×(1 + t)``, every gain ``×(1 − t)``), clipped."""
    return np.clip(x * (1 + t) if par.better_down else x * (1 - t), par.lbx, par.ubx)


def _retreat(ev: ModalEvaluator, par, x: np.ndarray, verify) -> float | None:
    """The smallest move of :data:`RETREATS` along the ray of ``x`` (to a quarter decade, not below
    :data:`RETREAT_RESOLUTION`) that passes the
    verification, or None. The move is bracketed on the exact measure (:func:`_inside`: a violation the rows'
    bounds support without it) and only
    the move found is verified (the certificate costs as much as the measure again: measured at 50 DGs,
    4 s of 5 s a step); where the verification does not pass it, every step is verified as well."""
    for verified in (False, True):
        def inside(t, verified=verified):
            xt = _moved(par, x, t)
            return _inside(ev, xt) and (not verified or _passes(ev, xt, verify))

        bad = 0.0
        for t in RETREATS:
            if inside(t):
                for _ in range(4):          # the smallest such move, to a quarter of a decade
                    if t - bad <= RETREAT_RESOLUTION:
                        break               # the objective moves by ~t: finer than this buys nothing
                    mid = math.sqrt(t * bad) if bad > 0 else t / 3
                    if inside(mid):
                        t = mid
                    else:
                        bad = mid
                if verified or _passes(ev, _moved(par, x, t), verify):
                    return t
                break
            bad = t
    return None


# -- the hook of the design driver (lvmg_design.design.problems) ----------------------------------------

#: the evaluator of the last modal design: ``(spec, par, model, evaluator)`` (one kept, the objects themselves)
_LAST: list = []


def remember(spec, par, model: str, ev: ModalEvaluator) -> None:
    """Keep ``ev`` as the evaluator of the design of ``spec``/``par`` in ``model`` (for the evidence)."""
    _LAST[:] = [(spec, par, model, ev)]


def evaluator_for(spec, model: str, par=None) -> ModalEvaluator | None:
    """The evaluator of the last modal design of this very ``spec`` (and ``par``) in ``model``, or None.

    The driver's evidence (the 1 % single-DG steps, the common-scale comparison) then measures on its
    power flow and linearisation (:meth:`ModalEvaluator.margin`) instead of building the model again for
    every spec it tries."""
    if not _LAST:
        return None
    sp, pa, mdl, ev = _LAST[0]
    if sp is not spec or mdl != model or (par is not None and pa is not par):
        return None
    return ev


def _common_scale_evaluator(spec, model: str) -> ModalEvaluator | None:
    """The evaluator of the last per-DG min-Z design of ``spec`` in ``model`` whose variables are the coupling
    factors of the varied DGs (``keep: angle``), so that a common scale ``s`` is the point ``[s, …, s]``."""
    ev = evaluator_for(spec, model)
    if (ev is None or not ev.par.better_down or spec.design.min_Z.keep != "angle"
            or ev.nx_design != len(ev.par.groups or ())):
        return None
    return ev


def common_scale_margin(spec, model: str):
    """``margin(s)`` of the common scale ``s`` (every varied coupling ×s, angles kept) on the evaluator of
    the last per-DG min-Z design of ``spec`` in ``model`` (:func:`_common_scale_evaluator`), or None where
    there is no such evaluator."""
    ev = _common_scale_evaluator(spec, model)
    return None if ev is None else _along_ray(ev)


def _along_ray(ev: ModalEvaluator):
    """``v -> margin([v, …, v])`` on ``ev`` (a common factor on every design variable)."""
    n = ev.nx_design
    return lambda v: ev.margin(np.full(n, float(v)))


def proportional_margin(spec, par, design_model: str, formulation: str | None):
    """``(model, margin(x))`` of the proportional max-droop factor ``x = [k]`` (every per-DG factor ``k``: the
    per-DG factors share the base gains of :func:`lvmg_design.design.parametrisation.droop_profile`) on the modal
    evaluator the per-DG design of ``spec``/``par`` will use, built now and remembered for it; None where that
    design does not take the modal route in a network model. The proportional design is bracketed before the
    per-DG one (its answer is the per-DG start); on fresh ``analyze`` calls it cost 7.2 s of a 79 s 50-DG design."""
    from ..fidelity import verification_model

    vm = verification_model(spec, design_model)[0]
    dm, form = route(spec, par, design_model, vm, formulation)
    if form != "modal" or dm != vm or vm == "simplified" or par.better_down:
        return None
    ev = evaluator_for(spec, vm, par)
    if ev is None:
        ev = ModalEvaluator(spec, par, vm)
        remember(spec, par, vm, ev)
    along = _along_ray(ev)
    return vm, lambda x: along(np.asarray(x, float).ravel()[0])


def common_scale_rows(spec, model: str):
    """The rows' own margin of the common scale (``−worst`` of :meth:`ModalEvaluator.point`, no exact measure;
    None where there is no operating point) on the same evaluator, or None: a cheap first location of the
    common scale's boundary (the rows differ from the exact measure by ≤ ~1e-3 relative,
    :data:`lvmg_design.design.modal.evaluator.EXACT_BAND`)."""
    ev = _common_scale_evaluator(spec, model)
    if ev is None:
        return None
    n = ev.nx_design

    def rows(v):
        pt = ev.point(np.full(n, float(v)), gradients=False)
        return None if pt is None else -pt.worst
    return rows


#: ``auto`` takes the modal formulation from this many design variables on: measured (docs/fleet.md) it wins
#: from 5 DGs on (5-DG bus, per-DG min-Z: 7 s solved against 43 s feasible); below, the simplified design
#: continued by the per-mode spectral rows takes seconds and is kept
AUTO_MIN_VARIABLES = 5
#: ... and per-DG max-droop verified in the simplified model from this many on (measured on the common bus of
#: the bench fleet, docs/fleet.md: mean m/m⁰ 1.4690 `solved` in 60 s against `ssa`'s `feasible` 1.1115 in 210 s
#: at 50 DGs; below, `ssa` ended 1-3 % better: 10 DGs 1.6258 against 1.6062, 20 DGs 1.6522 against 1.6145,
#: 30 DGs 1.6040 `feasible` against 1.5538 `solved`)
AUTO_MIN_VARIABLES_SIMPLIFIED_MAX_DROOP = 50

def route(spec, par, design_model: str, vm: str, formulation: str | None) -> tuple[str, str | None]:
    """``(design model, formulation)`` of a design: the modal formulation in the verification model ``vm``
    where it applies (:func:`applies`) and is requested (``modal``) or chosen (``auto``, several design
    variables, at least :data:`AUTO_MIN_VARIABLES`, and for max-droop verified in the simplified model
    :data:`AUTO_MIN_VARIABLES_SIMPLIFIED_MAX_DROOP`: measured in docs/fleet.md); otherwise both unchanged."""
    requested = formulation or spec.design.formulation
    if requested not in ("auto", "modal") or par.one_parameter is not None:
        return design_model, formulation
    if requested == "auto" and par.x.numel() < AUTO_MIN_VARIABLES:
        return design_model, formulation
    if (requested == "auto" and vm == "simplified" and not par.better_down
            and par.x.numel() < AUTO_MIN_VARIABLES_SIMPLIFIED_MAX_DROOP):
        return design_model, formulation
    if not applies(spec, vm, par):
        return design_model, formulation
    return vm, "modal"


def state_count(spec, mdl) -> int:
    """Reduced states of ``mdl`` (largest over the scenarios), numerically."""
    n = 0
    for sc in spec.scenarios:
        try:
            n = max(n, mdl.linearise(mdl.operating_point(sc)).A_r.shape[0])
        except Exception:  # noqa: BLE001 - a scenario without operating point at the spec: counted by the others
            continue
    return n
