"""min-Z and max-droop: the two design problems and their verified answer (the public entry points).

Both go the same way (:func:`lvmg_design.design.continuation.design`): pick a start (the spec's own
values, else the most stable corner of the bounds), solve the NLP of :mod:`lvmg_design.design.nlp`
with IPOPT (or bracket the one parameter), write the answer back into a spec, and verify it
independently (:func:`lvmg_design.certify.verify`: exact eigenvalues of every scenario's ``A_r``,
Lyapunov-equation and SDP certificates, and brentq bracketing for one-parameter answers). A design is
"solved" only when the verification passes and the optimality evidence holds.

The engine behind this module (docs/engine.md), by job:

- :mod:`.parametrisation`: the design variables, their bounds and starts, ``apply(spec, x)``;
- :mod:`lvmg_design.design.evaluator` and :mod:`lvmg_design.design.search`: the exact margins of a design,
  the one boundary search and the one retreat-until-verified helper;
- :mod:`.stages`: one design in one model (bracketing or the NLP), verified;
- :mod:`.continuation`: the stages over the models and the status of the answer;
- :mod:`.evidence`: the optimality evidence, the stage summaries, the critical mode;
- :mod:`.comparison`: per-DG answers against their one-parameter special cases.

The names this module had before the split stay importable from it (users' scripts import them).
"""

from __future__ import annotations

from dataclasses import replace as dc_replace

import numpy as np

from ..certify import CONSTRAINT_FIELD
from ..oplimits import FIELDS as _LIMIT_FIELDS
from ..spec import Spec
from .comparison import (  # noqa: F401  (names of this module before the split)
    COMMON_SCALE_SLACK,
    PROPORTIONAL_START,
    not_worse_than_common_scale,
    not_worse_than_proportional,
    proportional_max_droop,
    proportional_start,
)
from .continuation import NETWORK_NLP_MAX_UNITS, design  # noqa: F401
from .crosscheck import cross_check
from .evidence import (  # noqa: F401
    AT_BOUND,
    OPTIMALITY_STEP,
    binding_multipliers,
    optimality_steps,
)
from .evidence import critical as _critical  # noqa: F401
from .fidelity import FIDELITY, continuation_models, verification_model  # noqa: F401  (FIDELITY: re-export)
from .parametrisation import bound_field as _bound_field  # noqa: F401
from .parametrisation import dg_rows as _dg_rows  # noqa: F401
from .parametrisation import (  # noqa: F401
    droop_profile,
    max_droop_parametrisation,
    min_z_parametrisation,
    replace_many,
)
from .parametrisation import objective_of as _objective  # noqa: F401
from .parametrisation import resolve_equilibrium as _resolve_equilibrium  # noqa: F401
from .parametrisation import units as _units  # noqa: F401
from .parametrisation import varied_names as _varied_names  # noqa: F401
from .result import DesignResult
from .search import Boundary as _Boundary
from .search import boundary as _boundary
from .stages import (  # noqa: F401
    AUTO_SPECTRAL_MAX_ITER,
    LMI_MAX_STATES,
    NETWORK_NLP_WALL_SECONDS,
    POLISH_MIN_SECONDS,
    POLISH_TARGET,
    SSA_MIN_STATES,
    TARGET_MARGIN,
    choose_formulation,
)
from .stages import damping_rule_of as _damping_rule_of  # noqa: F401

#: margin key of :func:`lvmg_design.constraints.evaluate` -> spec field it comes from
_CONSTRAINT_OF = {**CONSTRAINT_FIELD, **_LIMIT_FIELDS}


def bracket_boundary(margin, start: float, lower: float, upper: float, better_down: bool) -> _Boundary:
    """The best feasible value of one parameter by bracketing the exact margin (point 4 of issue 10):
    :func:`lvmg_design.design.search.boundary` with the answer :data:`TARGET_MARGIN` inside the boundary."""
    return _boundary(margin, start, lower, upper, better_down, target=TARGET_MARGIN)


def _rel_margin(spec: Spec, model: str, equilibrium: str | None) -> float | None:
    """Smallest relative constraint margin over every scenario (as ``check``); None: no operating point."""
    from ..certify import worst_margin

    rel = worst_margin(spec, model, equilibrium)
    return None if rel == -np.inf else rel


def min_z(spec: Spec, model: str | None = None, equilibrium: str | None = None, sdp: bool = True,
          ipopt: dict | None = None, formulation: str | None = None) -> DesignResult:
    """Smallest coupling impedances meeting ``spec.constraints`` in every scenario (``design.min_Z``).

    The answer is verified in ``design.verify_model`` (network-dynamic by default;
    :func:`lvmg_design.design.continuation.design`).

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
    result = design(spec, "min-Z", min_z_parametrisation(spec), model, equilibrium, sdp, ipopt, formulation)
    if not spec.design.min_Z.common_scale:         # also when per-DG found nothing: never a dead end (point 6)
        result = not_worse_than_common_scale(spec, result, model, equilibrium, sdp)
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
        # (seconds), is the first start of the per-DG NLP and a candidate answer
        # (comparison.not_worse_than_proportional)
        from .modal import proportional_margin

        measure = proportional_margin(spec, par, model or spec.analysis.model, formulation)
        prop = proportional_max_droop(spec, model, equilibrium, sdp, measure)
        x_p = proportional_start(prop, par, model or spec.analysis.model)
        if x_p is not None:
            par.starts.insert(0, ("proportional answer", x_p))
    result = design(spec, "max-droop", par, model, equilibrium, sdp, ipopt, formulation)
    if prop is not None:
        result = not_worse_than_proportional(spec, result, prop)
    return _limit_warnings(cross_check(spec, result))


def _limit_warnings(result: DesignResult) -> DesignResult:
    """The design's protective warnings (a rated DG overloaded, a node out of the EN 50160 band, where no limit
    is set: :func:`lvmg_design.oplimits.protective_warnings`) added to its warnings."""
    from ..oplimits import design_warnings

    # every design with a verification says so, an optimistic one too (a more faithful model rejecting it
    # does not make an overloaded DG less overloaded)
    if result.verification is None or result.status not in ("solved", "feasible", "optimistic"):
        return result
    extra = [w for w in design_warnings(result.verification) if w not in result.warnings]
    return dc_replace(result, warnings=(*result.warnings, *extra)) if extra else result
