"""Per-DG design at fleet scale in the default configuration (issue 19): verification in network-dynamic.

Cases (each in its own subprocess with a hard timeout, the spec exactly as a user writes it: no
``analysis.model``, no ``design.verify_model``, so the design must meet the constraints in network-dynamic):

- ``bus N``: N heterogeneous DGs each 35 m from one load node (benchmarks/bench_design_scale.py), per-DG
  min-Z (``keep: angle``) and per-DG max-droop (``vary: m``);
- ``feeder N``: one DG and one load per node along a radial feeder of 35 m sections;
- ``classes``: 1000 units in 10 classes (per-class min-Z) against the 10-DG problem with the same 10 class
  parameters (count 1), both default configuration;
- ``simplified 50``: per-DG min-Z of 50 DGs with ``design.verify_model: simplified``;
- ``written N`` / ``identical N``: ``min-Z --write-spec`` through the CLI on the bus fleet (``identical``: every
  DG the same, their droop modes coalesce), then ``check --model network-dynamic`` on the written spec and on
  the written spec with a 1 % smaller coupling on each DG alone (each of those must fail).

Each row prints the status, the formulation, the iterations, the wall time of the whole design (start
check, optimisation, verification, optimality evidence, common-scale or proportional comparison; the
cross-check in other fidelities is left out, as in bench_design_scale.py) and its ratio to one
network-dynamic ``analyze`` of the same fleet measured in the same subprocess (the machine is shared: the
ratio is the number to compare between runs). Targets (s) from the issue are in the last column.

    .venv/bin/python benchmarks/bench_fleet_design.py                 # the target set
    .venv/bin/python benchmarks/bench_fleet_design.py --quick         # bus 20 min-Z only
    .venv/bin/python benchmarks/bench_fleet_design.py --cases "bus min-Z 50" "feeder min-Z 20"
    .venv/bin/python benchmarks/bench_fleet_design.py --cases "bus min-Z 50" --profile /tmp/prof   # cProfile
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one BLAS thread on the shared machine

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

#: (topology, problem, N) -> target seconds (issue 19)
TARGETS = {
    ("bus", "min-Z", 20): 20.0, ("bus", "min-Z", 50): 60.0, ("bus", "min-Z", 100): 180.0,
    ("feeder", "min-Z", 20): 30.0,
    ("bus", "max-droop", 20): 20.0, ("bus", "max-droop", 50): 60.0,
    ("classes", "min-Z", 1000): None,            # within 2x the 10-DG problem of the same classes
    ("simplified", "min-Z", 50): 30.0,
}
#: priority order of the issue (the run stops adding rows past --budget seconds)
ORDER = [("bus", "min-Z", 20), ("bus", "min-Z", 50), ("feeder", "min-Z", 20), ("bus", "max-droop", 20),
         ("classes", "min-Z", 10), ("classes", "min-Z", 1000), ("bus", "min-Z", 100), ("simplified", "min-Z", 50),
         ("bus", "max-droop", 50), ("written", "min-Z", 10), ("written", "min-Z", 20), ("identical", "min-Z", 20)]


def spec_data(topology: str, problem: str, N: int) -> dict:
    from bench_design_scale import bus_fleet, feeder

    prob = "min-Z per-DG" if problem == "min-Z" else "max-droop per-DG"
    if topology == "feeder":
        data = feeder(N, prob)
    elif topology == "classes":
        counts = [100] * 10 if N == 1000 else [1] * 10
        data = bus_fleet(10, prob, counts)
    else:
        data = bus_fleet(N, prob)
    if topology == "simplified":
        data["design"]["verify_model"] = "simplified"
    return data


def run_written(case: dict) -> dict:
    """``min-Z --write-spec`` (CLI, in process), ``check --model network-dynamic`` on the written spec, and
    ``check`` again with a 1 % smaller coupling on each DG alone (each must fail)."""
    import contextlib
    import io
    import tempfile

    import yaml

    from lvmg_design.cli import run

    topo = "bus" if case["topology"] == "written" else case["topology"]
    data = spec_data("bus" if topo == "identical" else topo, "min-Z", case["N"])
    if topo == "identical":                  # every DG the same: coalescing droop modes
        for d in data["dgs"]:
            d.update(m=0.005, n=0.01, coupling={"R": 0.11, "L": 0.77e-3})
    with tempfile.TemporaryDirectory() as tmp:
        src, out = os.path.join(tmp, "fleet.yaml"), os.path.join(tmp, "designed.yaml")
        with open(src, "w", encoding="utf-8") as fh:
            yaml.safe_dump(data, fh)

        def cli(*argv):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
                code = run([str(a) for a in argv])
            return code, buf.getvalue()

        t0 = time.perf_counter()
        code, text = cli("min-Z", src, "--json", "--write-spec", out)
        seconds = time.perf_counter() - t0
        r = json.loads(text)
        ok, _ = cli("check", out, "--model", "network-dynamic", "--json")
        designed = yaml.safe_load(open(out, encoding="utf-8"))
        broken = 0
        for i in range(len(designed["dgs"])):
            d2 = json.loads(json.dumps(designed))
            cpl = d2["dgs"][i]["coupling"]
            for key in ("Z", "R", "L", "X"):     # the written spec keeps the input's form: 1 % smaller |Z|
                if key in cpl:
                    cpl[key] = float(cpl[key]) * 0.99
            one = os.path.join(tmp, f"one_{i}.yaml")
            with open(one, "w", encoding="utf-8") as fh:
                yaml.safe_dump(d2, fh)
            broken += cli("check", one, "--model", "network-dynamic", "--json")[0] == 1
    s = r.get("solver") or {}
    return {"status": r["status"], "form": s.get("formulation", ""), "iter": s.get("iterations", 0),
            "seconds": seconds, "objective": float("nan"),
            "note": f"check of the written spec: exit {ok}; 1 % smaller coupling breaks it on {broken} of "
                    f"{len(designed['dgs'])} DGs"}


def run_case(case: dict) -> dict:
    if case["topology"] in ("written", "identical"):
        return run_written(case)
    from lvmg_design.analysis import analyze
    from lvmg_design.design import max_droop, min_z, problems
    from lvmg_design.spec import _validate

    problems.cross_check = lambda spec, result: result        # the design, not the re-check in other fidelities
    spec = _validate(spec_data(case["topology"], case["problem"], case["N"]), None)
    analyze(spec, model="network-dynamic", participation=False)          # CasADi built once (not timed)
    t = time.perf_counter()
    analyze(spec, model="network-dynamic", participation=False)
    t_analyze = time.perf_counter() - t
    fn = min_z if case["problem"] == "min-Z" else max_droop
    prof = None
    if case.get("profile"):                      # --profile DIR: cProfile of the whole design, DIR/<case>.prof
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    t0 = time.perf_counter()
    r = fn(spec)
    seconds = time.perf_counter() - t0
    if prof is not None:
        prof.disable()
        name = f"{case['topology']}_{case['problem']}_{case['N']}.prof"
        prof.dump_stats(os.path.join(case["profile"], name))
    s = r.solver or {}
    w_n = spec.system.nominal_frequency
    if case["problem"] == "min-Z":
        Z0 = sum(abs(d.coupling.impedance(w_n)) * d.count for d in spec.dgs)
        obj = sum(row["Z"] * d.count for row, d in zip(r.dgs, spec.dgs, strict=True)) / Z0
    else:
        obj = sum(row["m"] / d.m for row, d in zip(r.dgs, spec.dgs, strict=True)) / len(spec.dgs)
    return {"status": r.status, "form": s.get("formulation", ""), "iter": s.get("iterations", 0),
            "seconds": seconds, "analyze": t_analyze, "objective": obj, "states": s.get("states"),
            "note": (s.get("return_status") or "")[:70]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="bus 20 per-DG min-Z only")
    ap.add_argument("--cases", nargs="*", help='cases as "topology problem N", e.g. "bus min-Z 50"')
    ap.add_argument("--timeout", type=float, default=400.0, help="hard limit per case (s)")
    ap.add_argument("--budget", type=float, default=1500.0, help="start no case past this many seconds")
    ap.add_argument("--profile", metavar="DIR", help="write a cProfile of each design to DIR/<case>.prof "
                    "(read it with: python -m pstats DIR/<case>.prof, then sort cumtime / stats 40)")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        print(json.dumps(run_case(json.loads(args.case))))
        return
    if args.cases:
        cases = [(t, p, int(n)) for t, p, n in (c.split() for c in args.cases)]
    else:
        cases = ORDER[:1] if args.quick else ORDER
    print(f"{'case':>24} {'status':>10} {'form':>9} {'iter':>6} {'time (s)':>9} {'analyze (s)':>11} "
          f"{'ratio':>8} {'objective':>10} {'target (s)':>10}  note")
    t_run = time.perf_counter()
    results = {}
    for topo, prob, N in cases:
        name = f"{topo} {prob} {N}"
        if time.perf_counter() - t_run > args.budget:
            print(f"{name:>24}  skipped (run budget)")
            continue
        case = {"topology": topo, "problem": prob, "N": N}
        if args.profile:
            os.makedirs(args.profile, exist_ok=True)
            case["profile"] = os.path.abspath(args.profile)
        t0 = time.perf_counter()
        try:
            p = subprocess.run([sys.executable, __file__, "--case", json.dumps(case)], capture_output=True,
                               text=True, timeout=args.timeout)
            row = json.loads(p.stdout.strip().splitlines()[-1])
        except subprocess.TimeoutExpired:
            row = {"status": "timeout", "seconds": time.perf_counter() - t0}
        except (IndexError, json.JSONDecodeError):
            row = {"status": "crashed", "seconds": time.perf_counter() - t0,
                   "note": (p.stderr.strip().splitlines() or ["?"])[-1][:70]}
        results[(topo, prob, N)] = row
        target = TARGETS.get((topo, prob, N))
        if topo == "classes" and N == 1000 and ("classes", prob, 10) in results:
            target = 2.0 * results[("classes", prob, 10)].get("seconds", float("nan"))
        ratio = row["seconds"] / row["analyze"] if row.get("analyze") else float("nan")
        print(f"{name:>24} {row['status']:>10} {row.get('form', ''):>9} {row.get('iter', ''):>6} "
              f"{row['seconds']:>9.1f} {row.get('analyze', float('nan')):>11.3f} {ratio:>8.0f} "
              f"{row.get('objective', float('nan')):>10.6g} "
              f"{'' if target is None else f'{target:.0f}':>10}  {row.get('note', '')}", flush=True)


if __name__ == "__main__":
    main()
