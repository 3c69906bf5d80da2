"""Robust design over the tolerances box (issue 15, points 1-2).

A robust design meets ``spec.constraints`` at every point of the box
``Π_j [1 − t_j, 1 + t_j]`` of relative factors of the toleranced fields (``spec.tolerances``, the
box ``study`` samples), in every scenario. Method: the scenario approach with an adversarial
worst-case search (Calafiore & Campi's scenario programs, made exact on the box by a cutting-plane
loop in the manner of Blankenship & Falk's semi-infinite programming algorithm):

1. the nominal design (``min_z``/``max_droop`` as usual) fixes the direction of the design: its
   varied couplings (min-Z) or droop gains (max-droop) are multiplied by one factor ``k``; for the
   one-parameter problems (common scale, proportional droop) this ray *is* the problem (a robust
   optimum by bracketing), per DG it is the ray of the nominal per-DG answer (a feasible robust
   design, the start of the per-DG robust NLP below);
2. the scenario set ``S`` starts with the nominal point and the box vertices that matter (the worst
   vertices of the nominal design);
3. ``k`` is bracketed on ``g_S(k) = min_{u ∈ S} margin(k, u)`` (brentq, as the one-parameter
   problems, :func:`lvmg_design.design.problems.bracket_boundary`);
4. the box is searched for the worst relative margin of the candidate ``k_S``: every vertex (or
   the sign vertex and its neighbours when there are too many), a study draw, then L-BFGS-B over
   ``u ∈ [−1, 1]^p`` from the three worst of them with batched forward-difference gradients;
   every margin is the exact one (eigenvalues of the study's evaluator in the verification model);
5. a violated worst point joins ``S``, back to 3; no violation: robust. An iteration cap gives the
   status ``not-robust`` (exit 1), never a robust claim.

Per DG (min-Z with several varied couplings, max-droop without ``proportional``) the ray answer is
then improved by the **per-DG robust NLP** (:func:`.per_dg.robust_nlp`): the points of ``S`` become parameter
scenarios of ONE NLP of :mod:`lvmg_design.design.nlp` with the shared decision variables of the per-DG problem (every
spec scenario of every point, :func:`.per_dg.scenario_case`: a tolerance on a designed field is a fixed
multiplier on its decision variable, ``Z_eff,i = Z_i·(1 + t·u_i)``; every other toleranced field
enters that scenario's own spec and model). Loop: solve (warm-started from the ray answer, then from
the last candidate), check every scenario with exact eigenvalues, search the box for the candidate's
worst point (:func:`.box.worst_case`), add it, until no violation (robust) or
:data:`.certificate.NLP_ITERATIONS`. Its
answer is taken only when robust, certified (1.0) and better than the ray answer; otherwise the ray
answer is returned, ``feasible`` with the reason. Where the ray finds no robust factor (a gain on its
bound), the NLP starts from the nominal design. Status ``solved`` needs the last NLP converged, every
scenario met, no violation found in the box and the certificate at 1.0.

The certificate (point 2) is a Monte Carlo ``study`` of the robust design (fixed seed) in the
verification model: ``design.certificate_samples`` samples where the simplified model is the
verification model, or as many as :data:`.certificate.CERTIFICATE_SECONDS` allow at the rate a pilot study
measures (network models evaluate ~25-600 samples/s; :mod:`.certificate`); the output says which. A failing
sample joins ``S`` as well; a design is called robust only with the certificate at 1.0.

The margin is :func:`lvmg_design.study.combine_margins`'s smallest relative constraint margin (as ``check``,
including the damping rule of the network models).

The package, by job: :mod:`.box` (the box, its worst point, the ray's scenario loop),
:mod:`.per_dg` (the per-DG robust NLP), :mod:`.certificate` (the Monte Carlo certificate and the
budgets checked before any work), :mod:`.block` (the typed ``robust`` block of the JSON) and
:mod:`.make` (:func:`make_robust`, the robust ``min_z`` / ``max_droop``).
"""

from __future__ import annotations

from .block import NlpBlock, NlpRun, NominalRecord, RobustBlock, WorstPoint
from .box import (
                  DRAW,
                  FD_STEP,
                  LOCAL_EVALUATIONS,
                  LOCAL_ITERATIONS,
                  MAX_VERTICES,
                  MAX_VERTICES_NETWORK,
                  ROBUST_ITERATIONS,
                  STARTS,
                  Box,
                  RobustSearch,
                  apply_factor,
                  corner_candidates,
                  design_paths,
                  make_box,
                  ray_bounds,
                  robust_ray,
                  vertices,
                  worst_case,
)
from .certificate import (
                  CERTIFICATE_MIN_NETWORK,
                  CERTIFICATE_SECONDS,
                  CERTIFICATE_SEED,
                  NLP_ITERATIONS,
                  PILOT_SAMPLES,
                  certificate,
                  certificate_plan,
                  certify,
                  check_robust,
                  robust_evaluations,
                  search_evaluations,
                  study_rate,
)
from .make import make_robust, max_droop, min_z, objective_value
from .per_dg import (
                  BETTER_THAN_RAY,
                  NLP_WALL_SECONDS,
                                NlpSearch,
                  design_variables,
                  parametrisation,
                  robust_nlp,
                  robust_optimality,
                  run_per_dg,
                  scenario_case,
)

__all__ = [
    "BETTER_THAN_RAY", "CERTIFICATE_MIN_NETWORK", "CERTIFICATE_SECONDS", "CERTIFICATE_SEED", "DRAW", "FD_STEP",
    "LOCAL_EVALUATIONS", "LOCAL_ITERATIONS", "MAX_VERTICES", "MAX_VERTICES_NETWORK", "NLP_ITERATIONS",
    "NLP_WALL_SECONDS", "PILOT_SAMPLES", "ROBUST_ITERATIONS", "STARTS", "Box", "NlpBlock", "NlpRun",
    "NlpSearch", "NominalRecord", "RobustBlock", "RobustSearch", "WorstPoint", "apply_factor", "certificate",
    "certificate_plan", "certify", "check_robust", "corner_candidates", "design_paths", "design_variables",
    "make_box", "make_robust", "max_droop", "min_z", "objective_value", "parametrisation", "ray_bounds",
    "robust_evaluations", "robust_nlp", "robust_optimality", "robust_ray", "run_per_dg", "scenario_case",
    "search_evaluations", "study_rate", "vertices", "worst_case",
]
