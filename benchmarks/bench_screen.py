"""Throughput of ``lvmg-design screen`` on a synthetic utility (benchmarks/make_utility.py).

Measured in one run, on the same machine, each against a baseline of the same run:

1. simplified ``check`` without the factor searches (``--no-factors``) on ``N`` specs of 5-20 DGs
   (all feeders), local pool of ``WORKERS`` processes: specs/s;
2. the same with the Z and m factor searches (the full ``check``) on ``N // 5`` of them;
3. network-dynamic ``--no-factors`` on ``N // 5`` specs of the small feeders (at most 30 buses);
4. a re-run of 1 after editing 1 % of the specs (their load scaled by 1.1): time ratio to the
   first run, and how many specs were computed;
5. a Dask ``LocalCluster`` of ``WORKERS`` single-threaded worker processes on the run of 1: time
   ratio to the local pool, and whether the rows are the same bit for bit (with the rows of 1, so
   the rows of the edited specs are compared from a fresh cache).

Times are those of :func:`lvmg_design.screen_pool.run_screen` (hashing, the cache look-up, the
pool's start, the evaluation and the journal), after one tiny warm-up screen (the imports, paid
once by a long-lived process or cluster). Besides the wall clock, the CPU seconds the workers
spent give the throughput the same run would have on ``WORKERS`` cores of its own (the machine
the benchmark runs on may be shared).
``python benchmarks/bench_screen.py [N] [WORKERS]`` (default 500 specs, 2 workers).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_utility import build  # noqa: E402

from lvmg_design.report.screen import Journal  # noqa: E402
from lvmg_design.screen import Options, collect  # noqa: E402
from lvmg_design.screen_pool import run_screen  # noqa: E402


def timed(items, options, cache: Path, **kw):
    journal = Journal(cache)
    try:
        t = time.perf_counter()
        out = run_screen(items, options, cached=journal.load(), record=journal.append, **kw)
        return time.perf_counter() - t, out
    finally:
        journal.close()


def main(n: int = 500, workers: int = 2) -> dict:
    root = Path(tempfile.mkdtemp(prefix="bench-screen-"))
    try:
        t = time.perf_counter()
        build(root / "all", n, seed=1)
        build(root / "small", max(n // 5, 10), seed=2, networks="small")
        gen = time.perf_counter() - t
        items = collect([str(root / "all")])
        simple = Options(model="simplified", factors=False)
        res: dict = {"specs": len(items), "workers": workers, "generate_s": gen}

        def entry(specs: int, seconds: float, out) -> dict:
            # specs/s on the wall clock of this (shared) machine, and what the CPU time spent by the
            # workers would give on `workers` cores of their own
            return {"specs": specs, "seconds": seconds, "specs_per_s": specs / seconds,
                    "cpu_seconds": out.cpu_seconds,
                    "specs_per_s_on_dedicated_cores": specs / (out.cpu_seconds / workers)}

        timed(items[:4], Options(model="simplified"), root / "warm", workers=workers)   # imports, once
        s1, o1 = timed(items, simple, root / "c1", workers=workers)
        res["simplified_no_factors"] = entry(len(items), s1, o1)

        edited = items[:: 100][: max(1, len(items) // 100)]
        for it in edited:
            p = Path(it.path)
            d = yaml.safe_load(p.read_text())
            for ld in d["loads"]:
                ld["P"] *= 1.1
            p.write_text(yaml.safe_dump(d, sort_keys=False))
        # right after the first run: a Dask client later leaves threads behind, and the pool then
        # spawns its workers instead of forking them (fork is only safe from a one-thread process)
        s5, o5 = timed(items, simple, root / "c1", workers=workers)
        res["rerun_1_percent"] = {"edited": len(edited), "computed": o5.computed, "cached": o5.cached,
                                  "seconds": s5, "ratio_to_first": s5 / s1}

        sub = items[: max(n // 5, 10)]
        s2, o2 = timed(sub, Options(model="simplified"), root / "c2", workers=workers)
        res["simplified_factors"] = entry(len(sub), s2, o2)

        small = collect([str(root / "small")])
        s3, o3 = timed(small, Options(model="network-dynamic", factors=False), root / "c3", workers=workers)
        res["network_dynamic_no_factors"] = entry(len(small), s3, o3)

        try:
            from distributed import LocalCluster
        except ImportError:
            res["dask"] = None
        else:
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=":0") as cluster:
                # a long-lived cluster has its imports done: warm it as the local pool was
                timed(items[:4 * workers], simple, root / "warm-dask", scheduler=cluster.scheduler_address)
                s4, o4 = timed(items, simple, root / "c4", scheduler=cluster.scheduler_address)
            res["dask"] = {"seconds": s4, "ratio_to_local": s4 / s1, "same_rows": o4.rows == o5.rows}

        rows = o1.rows
        res["rows"] = len(rows)
        res["failing_rows"] = sum(1 for r in rows if r.get("pass") is False)
        return res
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    out = main(*args)
    print(json.dumps(out, indent=2))
    for key in ("simplified_no_factors", "simplified_factors", "network_dynamic_no_factors"):
        e = out[key]
        print(f"{key}: {e['specs']} specs, {e['specs_per_s']:.1f} specs/s on this machine's wall clock, "
              f"{e['specs_per_s_on_dedicated_cores']:.1f} specs/s from the workers' CPU time on "
              f"{out['workers']} dedicated cores", file=sys.stderr)
    if out.get("dask"):
        print(f"dask LocalCluster / local pool: {out['dask']['ratio_to_local']:.2f}x, same rows: "
              f"{out['dask']['same_rows']}", file=sys.stderr)
    r = out["rerun_1_percent"]
    print(f"re-run after editing {r['edited']} specs: computed {r['computed']}, "
          f"{r['ratio_to_first']:.3f} of the first run's time", file=sys.stderr)
