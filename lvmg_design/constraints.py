"""What "stable enough" means: the ``constraints`` of a spec evaluated at an analysis.

Every non-structural eigenvalue of the reduced model must satisfy
``Re λ ≤ −σ_min`` and ``ζ ≥ ζ_min``; optionally ``|w_e − w_s|`` and
``|E_e − E_s|`` are limited at every scenario. Margins are positive when a
constraint holds (units in the names: 1/s, -, rad/s, V).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .spec import Constraints


@dataclass(frozen=True)
class ScenarioCheck:
    scenario: str
    passed: bool
    margins: dict[str, float]
    binding: str                     # the constraint with the smallest margin
    critical: dict[str, float]       # the mode that binds (decay or damping)
    violations: tuple[str, ...] = field(default_factory=tuple)


def evaluate(scenario_result, constraints: Constraints, E_s: float, w_s: float) -> ScenarioCheck:
    """Margins of one analysed scenario against ``constraints``.

    ``decay``: ``min(−Re λ) − σ_min`` (1/s); ``damping``: ``min ζ − ζ_min``;
    ``frequency``: ``limit − |w_e − w_s|`` (rad/s); ``voltage``:
    ``limit − max|E_e − E_s|`` (V, with the droop value ``E_s − n·Q``).
    """
    modal = scenario_result.modal
    op = scenario_result.op
    modes = modal.modes
    decay = min(-m.re for m in modes)
    damping_mode = min(modes, key=lambda m: m.damping_ratio)
    margins = {
        "decay (1/s)": decay - constraints.min_decay_rate,
        "damping (-)": damping_mode.damping_ratio - constraints.min_damping_ratio,
    }
    if constraints.max_frequency_deviation is not None:
        margins["frequency (rad/s)"] = constraints.max_frequency_deviation - abs(op.w_e - w_s)
    if constraints.max_voltage_deviation is not None:
        dev = float(np.max(np.abs(np.asarray(op.E_droop) - E_s)))
        margins["voltage (V)"] = constraints.max_voltage_deviation - dev
    # a stable system must also be strictly stable: with σ_min = 0 and ζ_min = 0 a mode on the
    # imaginary axis has margin 0, which fails (the check needs Re λ < 0)
    violations = tuple(k for k, v in margins.items() if v < 0)
    passed = not violations and modal.stable
    if not modal.stable and "decay (1/s)" not in violations:
        violations = ("decay (1/s)", *violations)
    binding = min(margins, key=lambda k: margins[k] / _scale(k, constraints))
    crit = modal.critical if binding != "damping (-)" else damping_mode
    return ScenarioCheck(
        scenario=scenario_result.name, passed=passed, margins=margins, binding=binding,
        critical={"re": crit.re, "im": crit.im, "damping_ratio": crit.damping_ratio},
        violations=violations,
    )


def relative_margins(margins: dict[str, float], c: Constraints) -> dict[str, float]:
    """Every margin over its natural size (:func:`_scale`): the one normalisation of the package.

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
    return {k: v / _scale(k, c) for k, v in margins.items()}


def _scale(key: str, c: Constraints) -> float:
    """Natural size of each margin, to compare them (binding = smallest relative margin)."""
    return {
        "decay (1/s)": max(c.min_decay_rate, 1.0),
        "damping (-)": max(c.min_damping_ratio, 0.05),
        "frequency (rad/s)": c.max_frequency_deviation or 1.0,
        "voltage (V)": c.max_voltage_deviation or 1.0,
    }[key]
