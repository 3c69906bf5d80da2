"""check and sweep of a class fleet through the Model protocol, as ratios to one analyze.

Issue 11, "done when": ``check`` and a 2-point ``sweep`` of 600 units in 2 classes each cost
within 3x of one ``analyze`` of the same spec and report multiplicities; ``check`` of a
10^6-unit fleet finishes. Baselines, measured in the same run: one ``analyze`` of the same spec, in process
(``lvmg_design.analyze``, with participation factors as the CLI runs it) and as a command
(``lvmg-design analyze SPEC --json``, wall time with interpreter start-up, as a user sees it).
In process one class-level analysis costs about a millisecond, so ``check``'s factor searches
(about a hundred such evaluations, bracketing and Brent to 1e-6 relative) are many times one
analyze there, while as commands the three cost about the same. ``--expanded`` also times the old
path (every unit its own 3 states, ``SimplifiedModel``) on the 600-unit fleet for comparison.

Usage: ``python benchmarks/bench_fleet_commands.py [--expanded]``
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from lvmg_design import analyze, check, parse_spec, sweep


def fleet_text(units_per_class: int) -> str:
    """Two classes of identical units on one load bus (the published 2-DG data, loads scaled)."""
    k = units_per_class
    return json.dumps({
        "name": f"fleet-{2 * k}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377,
                   "voltage_setpoint": 132, "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": [
            {"name": "A", "count": k, "m": 0.005, "n": 0.01, "coupling": {"R": 0.11, "L": 0.77e-3}},
            {"name": "B", "count": k, "m": 0.0025, "n": 0.005, "coupling": {"R": 0.19, "L": 1.57e-3}},
        ],
        # the paper's 47 + j56.5 ohm load per pair of DGs: k pairs draw k times the power
        "loads": [{"name": "load", "R": 47.0 / k, "X": 56.5 / k}],
    })                                       # YAML is a superset of JSON


def fleet(units_per_class: int):
    return parse_spec(fleet_text(units_per_class))


def timed(fn, repeat: int = 1) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def multiplicities(eigs: list[dict]) -> tuple[int, int]:
    """(entries, sum of multiplicities) of an eigenvalue list of the JSON."""
    return len(eigs), sum(e.get("multiplicity", 1) for e in eigs)


def cli_seconds(args: list[str], spec_text: str) -> float:
    """Wall time of ``lvmg-design ARGS`` (``python -m lvmg_design``) on a spec file."""
    import subprocess
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.yaml"
        path.write_text(spec_text, encoding="utf-8")
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "lvmg_design", args[0], str(path), *args[1:], "--json"],
                       check=True, capture_output=True)
        return time.perf_counter() - t


def main() -> None:
    text = fleet_text(300)
    t_an = min(cli_seconds(["analyze"], text) for _ in range(2))
    t_chk = cli_seconds(["check"], text)
    t_sw = cli_seconds(["sweep", "--param", "dgs.*.coupling.Z", "--from", "0.5", "--to", "1", "--steps", "2"], text)
    print("600 units in 2 classes, as commands (wall time)")
    print(f"  baseline lvmg-design analyze: {t_an:.2f} s")
    print(f"  check / analyze: {t_chk / t_an:.2f}")
    print(f"  2-point sweep / analyze: {t_sw / t_an:.2f}")

    spec = fleet(300)
    with np.errstate(invalid="ignore"):
        t_an, _ = timed(lambda: analyze(spec), repeat=3)
        t_chk, chk = timed(lambda: check(spec))
        t_sw, sw = timed(lambda: sweep(spec, "dgs.*.coupling.Z", 0.5, 1.0, 2))
    n_c, s_c = multiplicities(chk.to_dict()["scenarios"][0]["eigenvalues"])
    n_s, s_s = multiplicities(sw.to_dict()["points"][0]["eigenvalues"])
    print("600 units in 2 classes, in process")
    print(f"  baseline analyze: {t_an * 1e3:.1f} ms")
    print(f"  check (both factors) / analyze: {t_chk / t_an:.2f}   "
          f"({n_c} eigenvalue entries, multiplicities sum to {s_c} = 3 x 600)")
    print(f"  2-point sweep / analyze:        {t_sw / t_an:.2f}   "
          f"({n_s} eigenvalue entries per point, multiplicities sum to {s_s})")
    if "--expanded" in sys.argv:
        from lvmg_design.analysis import analyze_scenario
        from lvmg_design.models.simplified import SimplifiedModel

        with np.errstate(invalid="ignore"):
            t_dense, _ = timed(lambda: analyze_scenario(SimplifiedModel(spec), spec.scenarios[0], False))
        print(f"  one expanded (dense, 1800 states) scenario analysis / analyze: {t_dense / t_an:.2f}")

    big = fleet(500_000)
    with np.errstate(invalid="ignore"):
        t_an, _ = timed(lambda: analyze(big))
        t_chk, chk = timed(lambda: check(big))
    n_c, s_c = multiplicities(chk.to_dict()["scenarios"][0]["eigenvalues"])
    print("10^6 units in 2 classes")
    print(f"  analyze {t_an:.2f} s; check {t_chk:.2f} s (ratio {t_chk / t_an:.2f}), pass={chk.passed}, "
          f"multiplicities sum to {s_c}")


if __name__ == "__main__":
    main()
