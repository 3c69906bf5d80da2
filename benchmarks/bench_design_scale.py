"""Design at fleet scale: min-Z and max-droop, per-DG and one-parameter, simplified and network-dynamic.

Cases (each in its own subprocess with a hard timeout, so one slow solve cannot stall the table):

- topology ``bus``: N heterogeneous DGs on one bus (the fleet of benchmarks/bench_design.py, with
  lines of 35 m from each DG node to the load node so the network models have a network);
- topology ``feeder``: N DGs along a radial feeder of 35 m cable sections (benchmarks/bench_network.py
  feeder, with a deterministic spread of ratings and couplings);
- problems: per-DG min-Z (``keep: angle``), common-scale min-Z, per-DG max-droop, proportional
  max-droop; models ``simplified`` and ``network-dynamic``; constraints ζ ≥ 0.1, Re λ ≤ −5 1/s;
- classes: 100 units in 4 classes and 1000 units in 10 classes (per-class min-Z, simplified),
  against the 10-DG problem with the same 10 class parameters (count 1) measured in the same run.

Every design is verified in its own model (``design.verify_model`` set to it). Each row prints the
status, the formulation ``auto`` chose (and a fallback), IPOPT iterations, the
wall time of the whole design (start check, NLP build, IPOPT, verification) and the ratio against
the 5-DG row of the same problem (classes: against the 10-DG problem). The network-dynamic
cross-check of a simplified design (:mod:`lvmg_design.design.crosscheck`) is left out of the
timed design (it is an analysis of the expanded network, not part of the NLP; pass ``--cross-check``
to include it). Once a problem fails or times out at one size, the larger sizes are skipped.

    .venv/bin/python benchmarks/bench_design_scale.py            # N = 5, 10, 20, 50, 100
    .venv/bin/python benchmarks/bench_design_scale.py --quick    # N = 5, 10
    .venv/bin/python benchmarks/bench_design_scale.py --sizes 5 20 --timeout 120 --only simplified
"""

from __future__ import annotations

import os

# one BLAS thread: on the shared 2-core machine OpenBLAS threads contend (see bench_network.py)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

#: targets of the issue on the two-core development machine (seconds), per (problem, model, N)
TARGETS = {("min-Z per-DG", "simplified", 50): 30.0, ("min-Z per-DG", "simplified", 100): 120.0,
           ("min-Z per-DG", "network-dynamic", 20): 60.0}

PROBLEMS = ("min-Z per-DG", "min-Z common", "max-droop per-DG", "max-droop prop")


def bus_fleet(N: int, problem: str, counts: list[int] | None = None) -> dict:
    """N DGs (or classes with ``counts``) each 35 m from one load node."""
    K = counts or [1] * N
    units = sum(K)
    dgs, lines = [], []
    for i in range(len(K)):
        f = 1.0 + 0.37 * ((i * 7) % 5) / 4          # deterministic spread of ratings
        dgs.append({"name": f"DG{i + 1}", "node": f"n{i + 1}", "count": K[i], "m": 0.005 / f, "n": 0.01 / f,
                    "coupling": {"R": 0.11 + 0.08 * (i % 3) / 2, "L": 0.77e-3 * (1 + 0.5 * (i % 4) / 3)}})
        lines.append({"name": f"l{i + 1}", "from": f"n{i + 1}", "to": "load", "R": 0.162 * 0.035,
                      "X": 0.0832 * 0.035})
    data = {
        "name": f"bus-{N}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs,
        "loads": [{"name": "load", "node": "load", "R": 47.0 / (units / 2), "X": 56.5 / (units / 2)}],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
    }
    if counts is None:
        data["lines"] = lines
    else:                               # classes: the simplified common bus (no nodes, no lines)
        for d in dgs:
            d.pop("node")
        data["loads"][0].pop("node")
    return _with_problem(data, problem)


def feeder(N: int, problem: str) -> dict:
    """N DGs along a radial feeder (one DG and one load per node, 35 m sections)."""
    V_n = 400 * math.sqrt(2) / math.sqrt(3)
    w_n = 2 * math.pi * 50
    S = 10e3
    Zb = 1.5 * V_n**2 / S
    dgs = []
    for k in range(N):
        f = 1.0 + 0.37 * ((k * 7) % 5) / 4
        dgs.append({"name": f"DG{k}", "node": f"n{k}", "m": 0.01 * w_n / (S * f), "n": 0.05 * V_n / (S * f),
                    "coupling": {"R": 0.02 * Zb * (1 + 0.2 * (k % 3)), "X": 0.1 * Zb * (1 + 0.3 * (k % 4) / 3)}})
    data = {
        "name": f"feeder-{N}",
        "system": {"phases": 3, "nominal_voltage": V_n, "nominal_frequency": w_n, "voltage_setpoint": V_n * 1.025,
                   "frequency_setpoint": w_n * 1.005, "power_filter_cutoff": 31.4},
        "dgs": dgs,
        "loads": [{"name": f"L{k}", "node": f"n{k}", "P": 7e3, "Q": 2e3} for k in range(N)],
        "lines": [{"name": f"l{k}", "from": f"n{k}", "to": f"n{k + 1}", "R": 0.162 * 0.035, "X": 0.0832 * 0.035}
                  for k in range(N - 1)],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
    }
    return _with_problem(data, problem)


def _with_problem(data: dict, problem: str) -> dict:
    design = {"min_Z": {"common_scale": problem == "min-Z common"},
              "max_droop": {"proportional": problem == "max-droop prop"}}
    return {**data, "design": design}


def run_case(case: dict) -> dict:
    """One design in this process (called in the subprocess): status, formulation, times."""
    from lvmg_design.design import max_droop, min_z, problems, ssa
    from lvmg_design.spec import _validate

    ssa.MODAL = case.get("modal", True)                 # --baseline-exact: the exact Newton root search alone

    if not case.get("cross_check"):
        problems.cross_check = lambda spec, result: result        # timed: the design, not the re-check
    if case["topology"] == "classes":
        data = bus_fleet(len(case["counts"]), "min-Z per-DG", case["counts"])
    elif case["topology"] == "bus":
        data = bus_fleet(case["N"], case["problem"])
    else:
        data = feeder(case["N"], case["problem"])
    # the design in its own model, verified there (design.verify_model): the NLP at scale is what is timed;
    # the continuation of a simplified design into network-dynamic is a separate stage (README)
    data["design"]["verify_model"] = case["model"]
    spec = _validate(data, None)
    fn = min_z if case["problem"].startswith("min-Z") else max_droop
    t0 = time.perf_counter()
    try:
        r = fn(spec, model=case["model"], ipopt={"ipopt.max_wall_time": case["wall"]})
        s = r.solver or {}
        # how close the answer sits to the damping floor, and what the exact-boundary polish of an ssa answer
        # (lvmg_design.design.polish) cost; "<- prop." where per-DG max-droop returned the proportional design
        crit = r.critical or {}
        kind = {"constraints.min_damping_ratio": "damping", "constraints.min_decay_rate": "decay"}.get(
            crit.get("binding", ""), crit.get("binding", ""))
        note = (f"{kind} binds, zeta {crit['damping_ratio']:.7f}, Re {crit['re']:.4f}"
                if crit.get("damping_ratio") is not None else "")
        pol = s.get("polish")
        if pol:
            note += f", polish {pol['seconds']:.2f} s {'accepted' if pol.get('accepted') else 'rejected'}"
        if s.get("replaced_by"):
            note += f", <- {s['replaced_by']}"
        op = r.optimality or {}
        cmp_ = op.get("proportional_comparison") or {}
        if cmp_.get("per_dg") and cmp_.get("proportional"):
            note += f", mean factor {cmp_['per_dg']:.4g} vs proportional {cmp_['proportional']:.4g}"
        cmp_ = op.get("common_scale_comparison") or {}
        if cmp_.get("per_dg") and cmp_.get("common_scale"):
            note += f", sum Z/Z0 {cmp_['per_dg']:.4g} vs common {cmp_['common_scale']:.4g}"
        return {"status": r.status, "form": s.get("formulation", "") + ("*" if s.get("fallback_from") else ""),
                "iter": s.get("iterations", 0), "ipopt": s.get("seconds", 0.0), "states": s.get("states", 0),
                "vars": s.get("variables", 0), "seconds": time.perf_counter() - t0, "note": note.strip(", ")}
    except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
        return {"status": "failed", "note": f"{type(exc).__name__}: {str(exc)[:90]}",
                "seconds": time.perf_counter() - t0}


def in_subprocess(case: dict, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, __file__, "--case", json.dumps(case)], capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "seconds": time.perf_counter() - t0}
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"status": "crashed", "note": (p.stderr.strip().splitlines() or ["?"])[-1][:90],
                "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 5, 10 only")
    ap.add_argument("--sizes", type=int, nargs="*", help="fleet sizes (default 5 10 20 50 100)")
    ap.add_argument("--timeout", type=float, default=180.0, help="hard limit per design (s)")
    ap.add_argument("--only", choices=("simplified", "network-dynamic", "classes"), help="one group of rows")
    ap.add_argument("--topology", choices=("bus", "feeder"), nargs="*", default=["bus", "feeder"])
    ap.add_argument("--problems", nargs="*", choices=PROBLEMS, default=list(PROBLEMS))
    ap.add_argument("--cross-check", action="store_true", help="include the network-dynamic re-check")
    ap.add_argument("--baseline-exact", action="store_true",
                    help="before each row, the same design with the exact root search alone (ssa.MODAL off): "
                         "the baseline of the modal root search, measured in the same run")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(json.loads(args.case))))
        return
    sizes = args.sizes or ([5, 10] if args.quick else [5, 10, 20, 50, 100])
    wall = 0.9 * args.timeout
    head = (f"{'topology':>9} {'model':>16} {'problem':>17} {'N':>5} {'states':>7} {'vars':>5} {'status':>10} "
            f"{'form':>9} {'iter':>5} {'IPOPT (s)':>10} {'total (s)':>10} {'ratio':>7}  note")
    print(head)
    models = [m for m in ("simplified", "network-dynamic") if args.only in (None, m)]
    for topo in args.topology:
        for model in models:
            for problem in args.problems:
                base, dead = None, False
                for N in sizes:
                    if dead:
                        print(f"{topo:>9} {model:>16} {problem:>17} {N:>5}  skipped (a smaller fleet failed)")
                        continue
                    case = {"topology": topo, "model": model, "problem": problem, "N": N, "wall": wall,
                            "cross_check": args.cross_check}
                    if args.baseline_exact:
                        r0 = in_subprocess({**case, "modal": False}, args.timeout)
                        print(_row(topo, model, problem, N, r0, None) + " [baseline: exact root search]")
                    r = in_subprocess(case, args.timeout)
                    if args.baseline_exact and r["status"] in ("solved", "feasible") and r0["seconds"] > 0:
                        print(f"{'':>9} modal root search: {r['seconds']:.2f} s against {r0['seconds']:.2f} s, "
                              f"x{r0['seconds'] / r['seconds']:.2f} faster")
                    base = base or (r["seconds"] if r["status"] in ("solved", "feasible") else None)
                    dead = r["status"] not in ("solved", "feasible")
                    print(_row(topo, model, problem, N, r, base))
                    sys.stdout.flush()
    if args.only in (None, "classes"):
        base = None
        for counts in ([1] * 10, [25] * 4, [100] * 10):
            case = {"topology": "classes", "model": "simplified", "problem": "min-Z per-class", "N": sum(counts),
                    "counts": counts, "wall": wall, "cross_check": args.cross_check}
            r = in_subprocess(case, args.timeout)
            base = base or r["seconds"]
            print(_row(f"{len(counts)} cl", "simplified", "min-Z per-class", sum(counts), r, base))
            sys.stdout.flush()


def _row(topo, model, problem, N, r, base) -> str:
    ratio = f"{r['seconds'] / base:7.2f}" if base and r["status"] in ("solved", "feasible") else f"{'-':>7}"
    target = TARGETS.get((problem, model, N))
    note = r.get("note", "")
    if target is not None:
        note = (note + f" target {target:g} s: " + ("met" if r["status"] == "solved" and r["seconds"] <= target
                                                    else "NOT met")).strip()
    return (f"{topo:>9} {model:>16} {problem:>17} {N:>5} {r.get('states', 0):>7} {r.get('vars', 0):>5} "
            f"{r['status']:>10} {r.get('form', ''):>9} {r.get('iter', 0):>5} {r.get('ipopt', 0.0):>10.2f} "
            f"{r['seconds']:>10.2f} {ratio}  {note}")


if __name__ == "__main__":
    main()
