"""Synthetic fleets for benchmarks, tests and users who want a large example.

A fleet is built around the published test microgrid (METHOD.md A6): every unit draws
its droop gains and coupling from a spread around the two published DGs, and the load
grows with the number of units so that each unit delivers a few hundred watts.
"""

from __future__ import annotations

import numpy as np


def synthetic_fleet(units: int, classes: int | None = None, seed: int = 0, spread: float = 0.2) -> dict:
    """A spec (as a plain dict, ready for YAML or ``spec.parse``) of a fleet on one bus.

    Parameters
    ----------
    units
        Total number of DGs.
    classes
        ``None``: every unit its own parameters (heterogeneous fleet, ``count: 1``);
        otherwise that many classes of identical units sharing ``units`` as evenly as possible.
    seed
        Seed of the parameter draw (the fleet is reproducible).
    spread
        Relative half-width of the uniform draw around the published DG-1 and DG-2 values.
    """
    rng = np.random.default_rng(seed)
    n_types = units if classes is None else classes
    counts = [units // n_types + (1 if i < units % n_types else 0) for i in range(n_types)]

    def draw(a: float, b: float) -> float:
        base = a if rng.random() < 0.5 else b
        return float(base * (1 + spread * (2 * rng.random() - 1)))

    dgs = []
    for i, k in enumerate(counts):
        dg = {
            "name": f"DG{i + 1}",
            "m": draw(0.005, 0.0025),
            "n": draw(0.01, 0.005),
            "coupling": {"R": draw(0.11, 0.19), "L": draw(0.77e-3, 1.57e-3)},
        }
        if k != 1:
            dg["count"] = k
        dgs.append(dg)
    return {
        "name": f"synthetic-fleet-{units}" + (f"-in-{classes}-classes" if classes else ""),
        "system": {"phases": 3, "nominal_voltage": 130.0, "nominal_frequency": 377.0,
                   "voltage_setpoint": 132.0, "frequency_setpoint": 380.0, "power_filter_cutoff": 31.85},
        "dgs": dgs,
        "loads": [{"name": "feeder", "P": 300.0 * units, "Q": 120.0 * units}],
    }
