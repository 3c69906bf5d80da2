"""A 1000-unit grid-following class fleet analysed class-aggregated (issue 23: under 2 s).

Ten classes of 100 PV units each (GFL, PLL preset psid) on the published two-node microgrid with its two
droop units, in network-static and network-dynamic: one ``analyze`` (operating point, state matrix, modal
analysis with participation factors) through the class-aggregated model (the coupled network with one unit
per class plus each class's differential PLL modes, multiplicity 99). Baseline, measured in the same run:
the same network with one GFL unit per class (count 1), so the ratio shows what the 990 other units cost.

Usage: ``python benchmarks/bench_gfl_fleet.py``
"""

from __future__ import annotations

import time

from lvmg_design import analyze
from lvmg_design.spec import Spec


def fleet(count: int, model: str) -> Spec:
    return Spec.from_mapping({
        "name": f"gfl-fleet-{10 * count}",
        "system": {"nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": [{"name": "DG1", "node": "bus1", "m": 0.005, "n": 0.01, "coupling": {"R": 0.11, "L": 0.77e-3}},
                {"name": "DG2", "node": "bus2", "m": 0.0025, "n": 0.005, "coupling": {"R": 0.19, "L": 1.57e-3}}],
        # 1000 units of 0.3 W each deliver 300 W in all: the same injection at every count
        "gfls": [{"name": f"PV{c}", "node": "bus2" if c % 2 else "bus1", "count": count, "P": 30.0 / count}
                 for c in range(10)],
        "loads": [{"name": "load1", "node": "bus1", "R": 47, "X": 56.5}, {"name": "load2", "node": "bus2", "R": 47}],
        "lines": [{"name": "line12", "from": "bus1", "to": "bus2", "R": 0.0815, "X": 0.068}],
        "analysis": {"model": model},
    })


def timed(spec: Spec) -> tuple[float, object]:
    t = time.perf_counter()
    res = analyze(spec)
    return time.perf_counter() - t, res


def main() -> None:
    for model in ("network-static", "network-dynamic"):
        timed(fleet(1, model))                                # warm-up: imports and CasADi code generation
        base, _ = timed(fleet(1, model))
        big, res = timed(fleet(100, model))
        sc = res.scenarios[0]
        units = sum(m.multiplicity for m in sc.modal.eigenvalues)
        print(f"{model}: 1000 GFL units in 10 classes: {big:.3f} s ({big / base:.2f} x the 10-unit network, "
              f"{base:.3f} s); {units} eigenvalues counted with multiplicity, stable = {sc.stable}")


if __name__ == "__main__":
    main()
