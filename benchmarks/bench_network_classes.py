"""Class fleets in the network models: analyze, check and min-Z at class cost (issue 10, netclass).

A spec DG with ``count: k`` is a class of k identical units. Rows:

- ``analyze`` and ``check`` in network-dynamic of units in 10 classes, on one bus (the classes fleet of
  benchmarks/bench_design_scale.py) and on a radial feeder (10 nodes, a class and a load at each):
  the class-aggregated model (:class:`lvmg_design.models.network_fleet.NetworkFleetModel`, what
  ``build_model`` returns) against the expanded fleet (:class:`NetworkModel`, every unit a unit of
  its own: the baseline, measured in the same run, in a subprocess with a hard timeout);
- ``min-Z`` per class under the default config (design model simplified, verification
  network-dynamic, so the NLP is re-run in network-dynamic per class): status and time, with the ratio
  against the 10-DG problem of the same class parameters (every count 1) measured in the same run
  (the issue's target: 1000 units in 10 classes within 2x the 10-DG problem).

    .venv/bin/python benchmarks/bench_network_classes.py                 # 100/4 and 1000/10
    .venv/bin/python benchmarks/bench_network_classes.py --quick         # 20/4 and 100/10, baseline included
    .venv/bin/python benchmarks/bench_network_classes.py --counts 25,25,25,25 --timeout 300
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")      # one BLAS thread on the shared machine

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_design_scale import bus_fleet  # noqa: E402


def class_feeder(counts: list[int]) -> dict:
    """A radial feeder of len(counts) nodes (35 m sections), class c and a load of 7 kW per unit at node c."""
    V_n = 400 * math.sqrt(2) / math.sqrt(3)
    w_n = 2 * math.pi * 50
    S = 10e3
    Zb = 1.5 * V_n**2 / S
    dgs = []
    for k, cnt in enumerate(counts):
        f = 1.0 + 0.37 * ((k * 7) % 5) / 4
        dgs.append({"name": f"DG{k}", "node": f"n{k}", "count": cnt, "m": 0.01 * w_n / (S * f),
                    "n": 0.05 * V_n / (S * f),
                    "coupling": {"R": 0.02 * Zb * (1 + 0.2 * (k % 3)), "X": 0.1 * Zb * (1 + 0.3 * (k % 4) / 3)}})
    return {
        "name": f"feeder-classes-{sum(counts)}",
        "system": {"phases": 3, "nominal_voltage": V_n, "nominal_frequency": w_n, "voltage_setpoint": V_n * 1.025,
                   "frequency_setpoint": w_n * 1.005, "power_filter_cutoff": 31.4},
        "dgs": dgs,
        "loads": [{"name": f"L{k}", "node": f"n{k}", "P": 7e3 * cnt, "Q": 2e3 * cnt} for k, cnt in enumerate(counts)],
        "lines": [{"name": f"l{k}", "from": f"n{k}", "to": f"n{k + 1}", "R": 0.162 * 0.035 / 4,
                   "X": 0.0832 * 0.035 / 4} for k in range(len(counts) - 1)],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
        "design": {"min_Z": {"common_scale": False}},
    }


def _spec(case: dict):
    from lvmg_design.spec import _validate

    counts = case["counts"]
    data = bus_fleet(len(counts), "min-Z per-DG", counts) if case["topology"] == "bus" else class_feeder(counts)
    data.get("design", {}).pop("verify_model", None)     # the default: network-dynamic verification
    return _validate(data, None)


def run_case(case: dict) -> dict:
    """One measurement in this process (called in the subprocess)."""
    from lvmg_design import check
    from lvmg_design.analysis import analyze_scenario
    from lvmg_design.design import min_z, problems
    from lvmg_design.models import build_model
    from lvmg_design.models.network import NetworkModel

    spec = _spec(case)
    t0 = time.perf_counter()
    try:
        if case["what"] in ("analyze", "analyze expanded"):
            mdl = (NetworkModel(spec, dynamic=True) if case["what"] == "analyze expanded"
                   else build_model(spec, "network-dynamic"))
            res = [analyze_scenario(mdl, sc) for sc in spec.scenarios]
            crit = max(r.modal.critical.re for r in res)
            return {"status": "stable" if crit < 0 else "unstable", "seconds": time.perf_counter() - t0,
                    "note": f"{type(mdl).__name__}, critical Re λ = {crit:.4g} 1/s"}
        if case["what"] == "check":
            r = check(spec, model="network-dynamic")
            return {"status": "pass" if r.passed else "fail", "seconds": time.perf_counter() - t0,
                    "note": f"binding {r.to_dict()['scenarios'][0].get('binding')}"}
        problems.cross_check = lambda spec, result: result        # the design itself, not the extra re-check
        r = min_z(spec)
        s = r.solver or {}
        return {"status": r.status, "seconds": time.perf_counter() - t0,
                "note": f"verified in {r.verify_model}, stages {s.get('stages')}, formulation {s.get('formulation')}"}
    except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
        return {"status": "failed", "note": f"{type(exc).__name__}: {str(exc)[:100]}",
                "seconds": time.perf_counter() - t0}


def in_subprocess(case: dict, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, __file__, "--case", json.dumps(case)], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "seconds": time.perf_counter() - t0, "note": f"> {timeout:g} s"}
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"status": "crashed", "note": (p.stderr.strip().splitlines() or ["?"])[-1][:100],
                "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 units / 4 classes and 100 / 10")
    ap.add_argument("--counts", nargs="*", help="class sizes per fleet, e.g. 25,25,25,25 100,100,...")
    ap.add_argument("--timeout", type=float, default=300.0, help="hard limit per row (s)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the expanded-fleet analyze rows")
    ap.add_argument("--topology", nargs="*", choices=("bus", "feeder"), default=["bus", "feeder"])
    ap.add_argument("--what", nargs="*", choices=("analyze", "check", "min-Z"), default=["analyze", "check", "min-Z"])
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(json.loads(args.case))))
        return
    if args.counts:
        fleets = [[int(c) for c in s.split(",")] for s in args.counts]
    else:
        fleets = [[5] * 4, [10] * 10] if args.quick else [[25] * 4, [100] * 10]
    print(f"{'topology':>9} {'units':>6} {'classes':>7} {'what':>17} {'status':>10} {'seconds':>9} {'ratio':>7}  note")
    for topo in args.topology:
        design_base: dict[int, float | None] = {}
        for counts in fleets:
            base = None
            whats = ["analyze expanded"] * (not args.no_baseline and "analyze" in args.what) + list(args.what)
            for what in whats:
                if what == "min-Z" and len(counts) not in design_base:
                    # the reference: the same class parameters, every count 1 (the C-DG problem)
                    r0 = in_subprocess({"topology": topo, "counts": [1] * len(counts), "what": what}, args.timeout)
                    design_base[len(counts)] = r0["seconds"] if r0["status"] in ("solved", "feasible") else None
                    print(f"{topo:>9} {len(counts):>6} {len(counts):>7} {what:>17} {r0['status']:>10} "
                          f"{r0['seconds']:>9.2f} {'1.00':>7}  {r0.get('note', '')} [the {len(counts)}-DG reference]")
                r = in_subprocess({"topology": topo, "counts": counts, "what": what}, args.timeout)
                if what == "analyze expanded":
                    base = r["seconds"] if r["status"] in ("stable", "unstable") else None
                    base_to = r["status"] == "timeout"
                ratio = ""
                if what == "analyze" and not args.no_baseline:
                    ratio = (f"{base / r['seconds']:.1f}x" if base else
                             (f">{args.timeout / r['seconds']:.0f}x" if base_to else "-"))
                if what == "min-Z" and design_base.get(len(counts)) and r["status"] in ("solved", "feasible"):
                    ratio = f"{r['seconds'] / design_base[len(counts)]:.2f}"
                print(f"{topo:>9} {sum(counts):>6} {len(counts):>7} {what:>17} {r['status']:>10} "
                      f"{r['seconds']:>9.2f} {ratio:>7}  {r.get('note', '')}")
                sys.stdout.flush()


if __name__ == "__main__":
    main()
