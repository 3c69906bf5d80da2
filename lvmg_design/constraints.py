"""What "stable enough" means: the ``constraints`` of a spec evaluated at an analysis.

Every non-structural eigenvalue of the reduced model must satisfy
``Re λ ≤ −σ_min`` and ``ζ ≥ ζ_min``; optionally ``|w_e − w_s|`` and
``|E_e − E_s|`` are limited at every scenario. Margins are positive when a
constraint holds (units in the names: 1/s, -, rad/s, V).

Which modes the damping floor applies to (``constraints.damping_modes``) is decided here, in
:func:`damping_modes`, for every caller (check, sweep, study, design verification, bracketing):

- ``droop`` (default): the modes dominated by the DGs' droop states ``E, φ, ω`` (participation
  share ≥ :data:`DROOP_SHARE`). In the network models every inductor current is a state in a dq
  frame rotating at ``ω_e``; an RL decay ``−R/L`` of the stationary frame appears there at
  ``−R/L ± jω_e`` and its "damping ratio" ``(R/L)/|λ|`` is an artefact of the frame, not an
  oscillation (an X/R = 20 coupling shows ζ = 0.05 for a current that simply decays). Those modes
  must still meet the decay floor ``Re λ ≤ −σ_min``, which is frame invariant (the rotation only
  shifts ``Im λ``). With the simplified model every state is a droop state, so the rule is the
  published one (every mode).
- ``all``: every mode, as the published method states it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .spec import Constraints

#: a mode is a droop mode when at least this share of its participation lies in droop states
#: (a majority: the mode is seen mostly in the powers, voltages and frequencies of the DGs)
DROOP_SHARE = 0.5
#: the power-controller (droop) states of a DG, the last component of a state name (``DG1.phi``), and
#: the PLL states of a grid-following unit (``PV3.pll_theta``, docs/gfl.md): a PLL mode is a system
#: mode (the unit's synchronisation to the voltage the droop units form), so the damping floor holds
#: for it as for a droop mode; the GFL's voltage filter and current loop are not among them
DROOP_STATES = ("E", "phi", "w", "pll_theta", "pll_eps")


def is_droop_state(name: str) -> bool:
    """``DG1.phi`` yes, ``coupling.DG1.i_d`` / ``line12.i_q`` no."""
    return name.rsplit(".", 1)[-1] in DROOP_STATES


def droop_share(mode) -> float:
    """Share of a mode's participation in droop states (1 where no participation is known)."""
    total = sum(mode.participation.values())
    if not mode.participation or total <= 0:
        return 1.0
    return sum(v for k, v in mode.participation.items() if is_droop_state(k)) / total


def droop_shares(left: np.ndarray, right: np.ndarray, droop: np.ndarray) -> np.ndarray:
    """Droop share of each eigenvector pair (columns): ``Σ_droop |y·x| / Σ |y·x|`` (participation, (numpy)).

    The same participation measure as :func:`lvmg_design.modal.analyse`; invariant under the diagonal
    balancing of the design NLP, so the spectral rows can select the droop modes of ``A_n`` directly.
    """
    w = np.abs(np.asarray(left).conj() * np.asarray(right))
    total = w.sum(axis=0)
    share = np.where(total > 0, w[np.asarray(droop, bool)].sum(axis=0) / np.where(total > 0, total, 1.0), 1.0)
    return share


def damping_selection(share: np.ndarray) -> np.ndarray:
    """Which modes the damping floor applies to, from their droop shares (the rule of :func:`damping_modes`).

    The droop-dominated modes (share ≥ :data:`DROOP_SHARE`), or every mode where none is. This is the
    one definition for callers that have every mode's share at once (the design NLP's ``spectral`` and
    ``ssa`` rows); :func:`damping_modes` and :func:`least_damping_ratio` apply the same rule lazily (in
    the order of rising damping ratio, classifying modes only up to the first droop mode). The two
    agree on the damping margin: :func:`damping_modes` also keeps the non-droop modes that are better
    damped than the least-damped droop mode, which never bind.
    """
    sel = np.asarray(share) >= DROOP_SHARE
    return sel if bool(np.any(sel)) else np.ones_like(sel, dtype=bool)


def damping_rule_text(rule: str) -> str:
    """The rule in plain words, for output."""
    if rule == "all":
        return "damping floor on every mode (constraints.damping_modes: all)"
    return (f"damping floor on the droop modes (participation in the DGs' E, phi, w and the GFLs' PLL states "
            f">= {DROOP_SHARE:.0%}); "
            "network current modes meet the decay floor only (constraints.damping_modes: droop)")


def mode_droop_share(A: np.ndarray, lam: complex, droop: np.ndarray) -> float:
    """Droop share of the mode ``lam`` of ``A`` (:func:`droop_shares` of its left/right eigenvectors).

    The eigenvectors come from two steps of inverse iteration with one LU factorisation of
    ``A − (λ + δ)I`` (``δ`` ~1e-10·|λ| keeps it regular): one mode at the cost of one solve, where a
    full eigen-decomposition with vectors of a stiff 1000-state network model takes seconds.
    """
    import scipy.linalg as sla

    n = A.shape[0]
    shift = complex(lam) + (1e-10 * max(abs(lam), 1.0)) * (1 + 1j)
    lu = sla.lu_factor(np.asarray(A, complex) - shift * np.eye(n), check_finite=False)
    rng = np.random.default_rng(0)                # deterministic start vectors
    x = rng.standard_normal(n) + 0j
    y = rng.standard_normal(n) + 0j
    for _ in range(2):
        x = sla.lu_solve(lu, x, check_finite=False)
        x /= np.linalg.norm(x)
        y = sla.lu_solve(lu, y, trans=2, check_finite=False)   # (A − sI)ᴴ y = b: the left eigenvector
        y /= np.linalg.norm(y)
    return float(droop_shares(y[:, None], x[:, None], droop)[0])


def damping_modes(modal, state_matrix=None, rule: str = "droop") -> tuple[tuple, tuple]:
    """``(modes the damping floor applies to, modes exempt from it)`` of one modal analysis.

    The one definition of the rule (module docstring). Where every state is a droop state (the
    simplified model, classes) or ``rule == "all"``, every mode is subject to the floor. Otherwise
    the modes are taken in the order of rising damping ratio and classified by their droop share
    (:func:`mode_droop_share`, the measure the design NLP's spectral rows use) until the first
    droop mode: the non-droop modes less damped than it are exempt, every other mode is kept
    under the floor. The smallest damping ratio over the subject modes (the damping margin) is
    exactly that of the least-damped droop mode, and the modes kept without classification all
    have at least its damping ratio. Without a state matrix, the modes' participation factors
    decide (every mode subject where there are none).
    """
    modes = tuple(modal.modes)
    if rule == "all" or all(is_droop_state(s) for s in modal.states):
        return modes, ()
    if getattr(state_matrix, "mode_droop_share", None) is not None:
        share = state_matrix.mode_droop_share     # class networks: the block the mode belongs to (network_fleet)
    elif state_matrix is not None:
        A = np.asarray(state_matrix.A_r, float)
        mask = np.array([is_droop_state(s) for s in state_matrix.reduced_states])

        def share(m) -> float:
            return mode_droop_share(A, m.eigenvalue, mask)
    elif any(not m.participation for m in modes):
        return modes, ()                  # no way to tell: the conservative choice
    else:
        share = droop_share
    exempt = []
    for m in sorted(modes, key=lambda m: m.damping_ratio):
        if share(m) >= DROOP_SHARE:
            break
        exempt.append(m)
    else:                                 # nothing droop-dominated: keep the floor on every mode
        return modes, ()
    ids = {id(m) for m in exempt}
    return tuple(m for m in modes if id(m) not in ids), tuple(exempt)


def floor_on_every_mode(states, rule: str = "droop") -> bool:
    """True when the rule puts the damping floor on every mode of a model with these states
    (then a batch evaluation may take ``min ζ`` over all eigenvalues, as ``study`` does)."""
    return rule == "all" or all(is_droop_state(s) for s in states)


@dataclass(frozen=True)
class ScenarioCheck:
    scenario: str
    passed: bool
    margins: dict[str, float]
    binding: str                     # the constraint with the smallest margin
    critical: dict[str, float]       # the mode that binds (decay or damping)
    violations: tuple[str, ...] = field(default_factory=tuple)
    damping_rule: str = "droop"
    exempt: tuple[dict, ...] = ()    # modes the damping floor does not apply to (constraints.damping_modes)
    limits: dict = field(default_factory=dict)     # operating limits: key -> oplimits.LimitMargin (where, value)
    observed: dict = field(default_factory=dict)   # oplimits.observed: loading, node voltage range (no verdict)
    warnings: tuple[str, ...] = ()                 # oplimits.protective_warnings (no limit set, DG/node named)


def evaluate(scenario_result, constraints: Constraints, E_s: float, w_s: float, spec=None) -> ScenarioCheck:
    """Margins of one analysed scenario against ``constraints``.

    ``decay``: ``min(−Re λ) − σ_min`` (1/s); ``damping``: ``min ζ − ζ_min``;
    ``frequency``: ``limit − |w_e − w_s|`` (rad/s, the deviation from the set-point); ``voltage``:
    ``limit − max|E_e − E_s|`` (V, with the droop value ``E_s − n·Q``). The damping margin is
    taken over the modes :func:`damping_modes` selects (``constraints.damping_modes``). With
    ``spec`` (its ratings, loads and nominal voltage), also the operating limits of
    :mod:`lvmg_design.oplimits` (node voltage band, DG loading, frequency band, load served); a
    constraint set with an operating limit needs ``spec``.

    ``critical`` is the critical mode (the decay or damping margin that is smaller relative to its
    size), whatever limit binds; ``binding`` is the constraint with the smallest relative margin.
    """
    modal = scenario_result.modal
    op = scenario_result.op
    modes = modal.modes
    decay = min(-m.re for m in modes)
    rule = getattr(constraints, "damping_modes", "droop")
    subject, exempt = damping_modes(modal, getattr(scenario_result, "state_matrix", None), rule)
    damping_mode = min(subject, key=lambda m: m.damping_ratio)
    margins = {
        "decay (1/s)": decay - constraints.min_decay_rate,
        "damping (-)": damping_mode.damping_ratio - constraints.min_damping_ratio,
    }
    if constraints.max_frequency_deviation is not None:
        margins["frequency (rad/s)"] = constraints.max_frequency_deviation - abs(op.w_e - w_s)
    if constraints.max_voltage_deviation is not None:
        dev = float(np.max(np.abs(np.asarray(op.E_droop) - E_s)))
        margins["voltage (V)"] = constraints.max_voltage_deviation - dev
    limits, observed, warns = {}, {}, ()
    if spec is not None:
        from . import oplimits

        limits = oplimits.limit_margins(op, spec, constraints)
        observed = oplimits.observed(op, spec)
        warns = tuple(oplimits.protective_warnings(op, spec))
    elif _any_limit(constraints):
        raise ValueError("constraints with operating limits (node_voltage, max_loading, frequency_band, "
                         "min_load_served) need the spec: evaluate(..., spec=spec)")
    for k, lm in limits.items():
        margins[k] = lm.margin
    # a stable system must also be strictly stable: with σ_min = 0 and ζ_min = 0 a mode on the
    # imaginary axis has margin 0, which fails (the check needs Re λ < 0)
    violations = tuple(k for k, v in margins.items() if v < 0)
    passed = not violations and modal.stable
    if not modal.stable and "decay (1/s)" not in violations:
        violations = ("decay (1/s)", *violations)
    binding = min(margins, key=lambda k: margins[k] / margin_scale(k, constraints))
    mode_key = min(("decay (1/s)", "damping (-)"), key=lambda k: margins[k] / margin_scale(k, constraints))
    crit = modal.critical if mode_key != "damping (-)" else damping_mode
    return ScenarioCheck(
        scenario=scenario_result.name, passed=passed, margins=margins, binding=binding,
        critical={"re": crit.re, "im": crit.im, "damping_ratio": crit.damping_ratio},
        violations=violations, damping_rule=rule,
        exempt=tuple({"re": m.re, "im": m.im, "damping_ratio": m.damping_ratio} for m in exempt),
        limits=limits, observed=observed, warnings=warns,
    )


def _any_limit(c) -> bool:
    from .oplimits import any_limit

    return any_limit(c)



def relative_margins(margins: dict[str, float], c: Constraints) -> dict[str, float]:
    """Every margin over its natural size (:func:`margin_scale`): the one normalisation of the package.

    The binding constraint of :func:`evaluate`, the margin of ``check``'s factor searches, the
    worst margin of the design problems and of ``study`` all compare margins this way; the sign of
    each is the sign of the margin, so the smallest one is negative exactly when a constraint fails.

    Parameters
    ----------
    margins
        ``ScenarioCheck.margins`` (each in its own unit).
    c
        The constraints they were measured against.
    """
    return {k: v / margin_scale(k, c) for k, v in margins.items()}


def margin_scale(key: str, c: Constraints) -> float:
    """Natural size of each margin, to compare them (binding = smallest relative margin)."""
    from .oplimits import FIELDS, scale

    if key in FIELDS:
        return scale(key, c)
    return {
        "decay (1/s)": max(c.min_decay_rate, 1.0),
        "damping (-)": max(c.min_damping_ratio, 0.05),
        "frequency (rad/s)": c.max_frequency_deviation or 1.0,
        "voltage (V)": c.max_voltage_deviation or 1.0,
    }[key]


def least_damping_ratio(A_r: np.ndarray, lam: np.ndarray, droop: np.ndarray, rule: str = "droop") -> float:
    """Smallest damping ratio over the modes the damping floor applies to, from numeric arrays.

    The rule of :func:`damping_modes` for batch evaluations (``study`` on the network models):
    ``lam`` the eigenvalues of ``A_r``, ``droop`` per reduced state whether it is a droop state.
    """
    lam = np.asarray(lam)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = -lam.real / np.abs(lam)
    if rule == "all" or bool(np.all(droop)):
        return float(np.min(zeta))
    keep = lam.imag >= 0
    for k in np.flatnonzero(keep)[np.argsort(zeta[keep], kind="stable")]:
        if mode_droop_share(A_r, complex(lam[k]), droop) >= DROOP_SHARE:
            return float(zeta[k])
    return float(np.min(zeta))            # nothing droop-dominated: every mode (as damping_modes)


def least_damping_ratio_blocks(blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], rule: str = "droop") -> float:
    """:func:`lvmg_design.constraints.least_damping_ratio` over several invariant blocks ``(A, λ, droop)``.

    The smallest damping ratio of a droop-dominated mode over every block (every mode where the rule is
    ``all``, where every state is a droop state, or where no mode is droop-dominated): the same number as the
    rule applied to the union of the blocks' spectra, each mode classified in the block it belongs to.
    """
    lam_all = np.concatenate([b[1] for b in blocks])
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta_all = -lam_all.real / np.abs(lam_all)
    if rule == "all" or all(bool(np.all(b[2])) for b in blocks):
        return float(np.min(zeta_all))
    found = []
    for A, lam, droop in blocks:
        with np.errstate(invalid="ignore", divide="ignore"):
            zeta = -lam.real / np.abs(lam)
        keep = lam.imag >= 0
        for k in np.flatnonzero(keep)[np.argsort(zeta[keep], kind="stable")]:
            if bool(np.all(droop)) or mode_droop_share(A, complex(lam[k]), droop) >= DROOP_SHARE:
                found.append(float(zeta[k]))
                break
    return min(found) if found else float(np.min(zeta_all))

