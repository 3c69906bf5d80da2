"""Cost of a sweep (grid + located crossings) and of its xlsx report, as ratios to a baseline.

Baseline, measured in the same run: one analysis (no participation factors) of the same spec per
grid point. The ratios say what the crossing location (brentq) and the report writing add.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from lvmg_design.analysis import analyze
from lvmg_design.report import write_report
from lvmg_design.spec import load_spec
from lvmg_design.sweep import sweep

SPEC = Path(__file__).resolve().parents[1] / "problems" / "parametric_two_dg.yaml"
PATH, STEPS = "dgs.*.coupling.Z", 40


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    spec = load_spec(SPEC)
    values = np.geomspace(0.05, 1.0, STEPS)
    with np.errstate(invalid="ignore"):
        base = best_of(lambda: [analyze(spec.replace(PATH, float(v)), participation=False) for v in values])
        t_sweep = best_of(lambda: sweep(spec, PATH, 0.05, 1.0, STEPS, log=True))
    result = sweep(spec, PATH, 0.05, 1.0, STEPS, log=True)
    with tempfile.TemporaryDirectory() as tmp:
        t_xlsx = best_of(lambda: write_report(Path(tmp) / "s.xlsx", spec, result, "bench"), repeat=2)
    print(f"baseline: {STEPS} analyses {base * 1e3:.1f} ms ({base / STEPS * 1e3:.2f} ms per point)")
    print(f"sweep with crossings / baseline: {t_sweep / base:.2f}")
    print(f"xlsx report (3 plots) / baseline: {t_xlsx / base:.2f}")


if __name__ == "__main__":
    main()
