"""Samples per second of ``study`` on the per-sample path (secondary loops, 50 % constant power) against
the batched path of the same microgrid with impedance loads and primary droop (docs/loads2.md).

    .venv/bin/python benchmarks/study_per_sample_rate.py

Short (40 samples per row, after a 5-sample warm-up that compiles the network functions once).
"""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from lvmg_design.spec import parse_spec
from lvmg_design.study import run_study

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper_test_microgrid.yaml"


def main(samples: int = 40) -> None:
    base = yaml.safe_load(PAPER.read_text())
    base["tolerances"] = {"dgs.*.m": 0.1}
    loops = dict(base, secondary={"frequency": {"ki": 2.0}, "voltage": {"ki": 1.0}},
                 loads=[dict(ld, model={"z": 0.5, "p": 0.5}) for ld in base["loads"]])
    for model in ("simplified", "network-dynamic"):
        rates = {}
        for name, d in (("impedance, primary", base), ("50 % P + secondary", loops)):
            sp = parse_spec(yaml.safe_dump(d))
            run_study(sp, 5, model=model)
            t = time.perf_counter()
            run_study(sp, samples, seed=2, model=model)
            rates[name] = samples / (time.perf_counter() - t)
            print(f"{model:16s} {name:20s} {rates[name]:9.1f} samples/s")
        print(f"{model:16s} batched / per-sample: {rates['impedance, primary'] / rates['50 % P + secondary']:.0f}x")


if __name__ == "__main__":
    main()
