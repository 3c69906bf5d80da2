"""The ``modal`` formulation: per-mode rows on the verification model itself, exact eigenvalue derivatives.

Designs in ``network-static`` / ``network-dynamic`` (and ``simplified``) at fleet scale (issue 19). Nothing is
symbolic at the size of the fleet: per scenario, CasADi builds once the power-flow residual ``r(u, x) = 0`` of
:func:`lvmg_design.models.network.network_equations` (the islanded droop power flow, unknowns ``u``,
design variables ``x``), the sparse Jacobian blocks ``f_x, f_z, g_x, g_z`` of the fidelity's DAE at the
equilibrium ``(x(u), z(u), ω_e(u))`` and the sparse Jacobian of those blocks in ``(u, x)``. At a design
point (:meth:`ModalEvaluator.point`, one per point, shared by every row):

1. the power flow by Newton, warm-started from the last accepted point; its Jacobian gives the operating
   point's sensitivity ``du/dx = −r_u⁻¹·r_x`` (one sparse LU);
2. ``A = f_x − f_z·g_z⁻¹·g_x`` (the linearisation of :meth:`NetworkModel.linearise`) and the reduced
   ``A_r = C·A·D`` of :func:`lvmg_design.linear.reduce` (A5), one dense eigen-decomposition with left and
   right eigenvectors;
3. rows, normalised as :func:`lvmg_design.constraints.relative_margins` (the verification's measure):
   decay ``(Re λ + σ_min)/max(σ_min, 1) ≤ 0`` on every mode (one member of each conjugate pair), damping
   ``(ζ_min − ζ)/max(ζ_min, 0.05) ≤ 0`` on the modes the rule of ``constraints.damping_modes`` subjects to
   the floor (droop share ≥ :data:`lvmg_design.constraints.DROOP_SHARE`, as
   :func:`lvmg_design.constraints.damping_modes`; every mode where none is droop-dominated);
4. exact gradients of the rows near their floor (within :data:`WINDOW`): ``dλ = yᴴ·dA·v / (yᴴ·v)`` with
   the eigenvectors of the full ``A`` (from those of ``A_r``: ``yᴴ = y_rᴴ·C``, ``v = D·v_r + β·v₀``, since
   ``C·A = A_r·C`` and ``A·v₀ = 0``) and ``dA`` the total derivative along ``(du/dx, 1)``:
   ``dA = df_x − df_z·G − f_z·g_z⁻¹·(dg_x − dg_z·G)``, ``G = g_z⁻¹·g_x``, contracted against the
   eigenvectors block by block (no ``n × n`` derivative matrix is formed).

Every mode is its own row (no grouping of close modes): where modes coalesce on the floor the rows are not
differentiable there, which the optimiser meets by its trust boxes and the stall test of
:func:`optimise_sqp`, and the verification's dense eigen-decomposition by the retreat of :func:`solve`.
(A grouped form, the cluster's invariant subspace as the exact first-order model ``Λ_c + Σ_j d_j·E_j`` with
cutting planes in a linear step problem, was measured with the Sℓ1LP / Sℓ1QP optimisers and dropped with
them: docs/fleet.md.)

The optimiser is SLSQP (BFGS Hessian) on the rows sorted per scenario and kind
(:class:`lvmg_design.design.modal.optimise._SortedRows`), in trust boxes (:func:`optimise_sqp`), from a
start with every row inside (:func:`feasible_start`: the best point of the start's ray where the start
violates a row). The objectives of min-Z (``Σ Z_i/Σ Z_i⁰``) and max-droop are linear;
the per-DG optimum is not a vertex of the active set (fewer binding modes than DGs), so curvature is
needed. SLSQP's multipliers of the binding rows are reported as evidence (``optimality.multipliers``);
the 1 % single-DG steps of :func:`lvmg_design.design.problems._optimality` decide ``solved``, measured on
this evaluator's operating points (:meth:`ModalEvaluator.margin`, the verification's measure:
:func:`evaluator_for` hands the evaluator of the last modal design to the driver).

On the simplified model (``verify_model: simplified``) the same rows and SQP run on the closed-form state
matrix of the published method (:mod:`lvmg_design.design.modal.simplified`): its equilibrium residual, the
feasibility of (17) and ``A_r`` of (24)-(30)/(A5) from ``SimplifiedModel.symbolic``, no power flow, no
decoupling.

Modules: :mod:`lvmg_design.design.modal.evaluator` (the evaluator), :mod:`lvmg_design.design.modal.simplified`
(its simplified-model form), :mod:`lvmg_design.design.modal.optimise`
(the SQP), :mod:`lvmg_design.design.modal.route` (where it applies, the design, ``auto``'s route) and
:mod:`lvmg_design.design.modal.formulation` (:class:`Modal`, the formulation of the design NLP's protocol).
Why this and not IPOPT, an Sℓ1LP or an Sℓ1QP on the same rows: docs/fleet.md (measured).
"""

from .evaluator import EXACT_BAND, SQP_WINDOW, TARGET, WINDOW, Cluster, ModalEvaluator, Point, Row
from .formulation import Modal
from .optimise import (
                       MAX_ITER,
                       RAY_POINTS,
                       RESTORE,
                       SQP_BOX,
                       SQP_BOX_MAX,
                       SQP_ROUND_ITER,
                       SQP_ROUNDS,
                       STALL_ROUNDS,
                       STALL_RTOL,
                       ModalOutcome,
                       feasible_start,
                       optimise_sqp,
)
from .optimise import _linear_rows as _linear_rows  # noqa: F401  (the rows' values and gradients, for tests)
from .route import (
                       AUTO_MIN_VARIABLES,
                       RETREATS,
                       applies,
                       common_scale_margin,
                       common_scale_rows,
                       evaluator_for,
                       proportional_margin,
                       remember,
                       route,
                       solve,
                       state_count,
)

__all__ = [
    "AUTO_MIN_VARIABLES", "EXACT_BAND", "MAX_ITER", "RAY_POINTS", "RESTORE", "RETREATS", "SQP_BOX", "SQP_BOX_MAX",
    "SQP_ROUNDS", "SQP_ROUND_ITER", "SQP_WINDOW", "STALL_ROUNDS", "STALL_RTOL", "TARGET", "WINDOW", "Cluster",
    "Modal", "ModalEvaluator", "ModalOutcome", "Point", "Row", "applies", "common_scale_margin", "common_scale_rows",
    "evaluator_for",
    "feasible_start", "proportional_margin", "optimise_sqp", "remember", "route", "solve", "state_count",
]
