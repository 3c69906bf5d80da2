"""Samples per second of ``study`` on every fidelity, with the naive per-sample path as the baseline.

The CIGRE LV residential feeder (``problems/cigre_lv_residential.yaml``: 4 DGs, 18 nodes, 17
lines, 2 scenarios) with tolerances on every coupling Z, every droop m and one load (a name with
a space, quoted); for ``detailed`` every DG gets ``inner: pogaku2007`` and a tolerance on every
voltage-loop integral gain ``Kiv``. For each fidelity the study runs locally; the baseline, measured in the same
run, is what a study did before: build the model for each sample's spec and analyse every
scenario (``analyze_scenario`` without participation factors). Run with a small ``SAMPLES`` on the
shared machine: ``python benchmarks/bench_study.py [SAMPLES]``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from lvmg_design.analysis import analyze_scenario
from lvmg_design.models import build_model
from lvmg_design.spec import load_spec, parse_spec
from lvmg_design.study import draw_factors, problem_of, run_study, sample_spec

SPEC = Path(__file__).resolve().parents[1] / "problems" / "cigre_lv_residential.yaml"
TOLERANCES = {"dgs.*.coupling.Z": 0.3, "dgs.*.m": 0.2, 'loads["Load R18"].P': 0.3}


def naive(spec, model: str, samples: int) -> float:
    """Seconds for ``samples`` samples the naive way (a model per sample spec)."""
    problem = problem_of(spec, model=model if model != "simplified" else None)
    if problem.spec is None:
        problem = problem_of(spec, model="network-static")      # only for sample_spec
    factors = draw_factors(problem, samples, seed=1)
    t = time.perf_counter()
    with np.errstate(invalid="ignore"):
        for k in range(samples):
            s = sample_spec(problem, factors[k])
            mdl = build_model(s, model)
            for sc in s.scenarios:
                analyze_scenario(mdl, sc, participation=False)
    return time.perf_counter() - t


def main() -> None:
    samples = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    base = load_spec(SPEC)
    data = base.model_dump(by_alias=True, exclude_none=True)
    data["tolerances"] = TOLERANCES
    spec = parse_spec(json.dumps(data), source="bench")
    print(f"{SPEC.name}: {len(spec.dgs)} DGs, {len(spec.lines)} lines, {len(spec.scenarios)} scenarios, "
          f"{samples} samples")
    data["tolerances"] = dict(TOLERANCES, **{"dgs.*.inner.Kiv": 0.3})
    for dg in data["dgs"]:
        dg["inner"] = "pogaku2007"
    spec_detailed = parse_spec(json.dumps(data), source="bench")
    for model in ("simplified", "network-static", "network-dynamic", "detailed"):
        sp = spec_detailed if model == "detailed" else spec
        n = samples * (20 if model == "simplified" else 1)
        t0 = time.perf_counter()
        run_study(sp, n, seed=1, model=model)
        t_study = time.perf_counter() - t0
        t_naive = naive(sp, model, samples)
        rate, rate0 = n / t_study, samples / t_naive
        print(f"  {model:<16} study {rate:9.1f} samples/s (incl. compiling once); per-sample model "
              f"{rate0:7.1f} samples/s; ratio {rate / rate0:6.1f}x")


if __name__ == "__main__":
    main()
