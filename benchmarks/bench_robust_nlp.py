"""Per-DG robust design: nominal vs robust along the ray vs the per-DG robust NLP (issue 15 point 1).

``problems/paper_tolerance_study.yaml`` (couplings and droops ±30 %, load1 ±20 %), per-DG min-Z and
per-DG max-droop, in the simplified and the network-dynamic verification models. Per row: the objective
(Σ Z of the varied DGs, or the mean droop gain m), wall time, status, scenario count and the Monte Carlo
certificate (10,000 samples, seed 1) of each design; the ray-only answer is the same command with the
per-DG NLP switched off (its fallback path). Ratios are against the nominal design measured in the same run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_robust_nlp.py [simplified|network-dynamic ...]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import lvmg_design.design.robust.per_dg as rob
from lvmg_design.design import max_droop, min_z
from lvmg_design.errors import SolverFailure
from lvmg_design.spec import load_spec

SPEC = Path(__file__).resolve().parents[1] / "problems" / "paper_tolerance_study.yaml"
SAMPLES = 10_000


def _no_nlp(*_a, **_k):
    raise SolverFailure("switched off by the benchmark (ray only)")


def run(command: str, vm: str) -> None:
    base = load_spec(SPEC)
    upd = {"verify_model": vm, "certificate_samples": SAMPLES}
    if command == "max-droop":
        upd["max_droop"] = base.design.max_droop.model_copy(update={"proportional": False})
    design = base.design.model_copy(update=upd)
    nominal = base.model_copy(update={"design": design})
    robust = base.model_copy(update={"design": design.model_copy(update={"robust": True})})
    fn = min_z if command == "min-Z" else max_droop
    t0 = time.perf_counter()
    r0 = fn(nominal, sdp=False)
    t_nom = time.perf_counter() - t0
    real = rob.robust_nlp
    rob.robust_nlp = _no_nlp
    try:
        t0 = time.perf_counter()
        r_ray = fn(robust, sdp=False)
        t_ray = time.perf_counter() - t0
    finally:
        rob.robust_nlp = real
    t0 = time.perf_counter()
    r_nlp = fn(robust, sdp=False)
    t_nlp = time.perf_counter() - t0

    def obj(res):
        rows = [d for d in res.dgs if d["varied"]]
        return sum(d["Z"] for d in rows) if command == "min-Z" else sum(d["m"] for d in rows) / len(rows)

    nom_p = r_nlp.robust["nominal"]["probability"]
    print(f"{command} per DG, {vm}: nominal {obj(r0):.6g} ({r0.status}, {t_nom:.2f} s, probability {nom_p:.4f})")
    for label, res, t in (("ray", r_ray, t_ray), ("NLP", r_nlp, t_nlp)):
        rb = res.robust
        cert = rb.get("certificate") or {}
        nlp = rb.get("nlp") or {}
        value = f"{obj(res):.6g}" if res.ok or res.status == "not-robust" else "-"
        print(f"  robust ({label}): {value} ({res.status}, design {rb.get('design')}, {t:.2f} s = "
              f"{t / t_nom:.1f}x nominal), cost x{rb['cost']:.4f}" if rb.get("cost") else
              f"  robust ({label}): {value} ({res.status}, {t:.2f} s): {res.reason or nlp.get('reason')}")
        if cert:
            print(f"    certificate {cert['samples']} samples, probability {cert['probability']:.4f} "
                  f"({cert['interval'][0]:.4f} .. {cert['interval'][1]:.4f}); scenarios {len(rb['scenarios'])}, "
                  f"worst point margin {rb['worst']['margin']:.3g}: "
                  + ", ".join(f"{p} x{f:.3f}" for p, f in rb["worst"]["factors"].items()))
        if label == "NLP" and nlp:
            print(f"    NLP: {nlp['status']}, {nlp['iterations']} NLP(s), {nlp['scenario_count']} parameter "
                  f"scenarios, {nlp['formulation']}, loop {nlp['loop_seconds']:.2f} s, {nlp['seconds']:.2f} s with "
                  f"its certificate; start {nlp['start']}")


def main() -> None:
    models = sys.argv[1:] or ["simplified", "network-dynamic"]
    for vm in models:
        for command in ("min-Z", "max-droop"):
            run(command, vm)


if __name__ == "__main__":
    main()
