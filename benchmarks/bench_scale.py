"""Fleets at scale: every figure as a ratio against a baseline measured in the same run.

1. ``lvmg-design analyze --json`` of 400 heterogeneous DGs, process start included, against
   bare ``numpy.linalg.eigvals`` (LAPACK) on the same 1200 x 1200 state matrix. Target <= 1.5x.
2. ``lvmg-design analyze --json`` of 100,000 units in 8 classes, process start included.
   Target < 3 s.
3. The rank-2 secular solver against ``numpy.linalg.eigvals`` on the reduced matrix:
   speed-up and accuracy (largest distance after one-to-one matching, relative to max |λ|).
4. ``lvmg-design study`` of 10,000 samples: locally, and through a 2-worker
   ``dask.distributed.LocalCluster`` (identical numbers required).
5. Start-up: ``lvmg-design --help``, against a bare ``python -c pass``.

Times are medians of a few repeats (the 2 cores are shared); run with ``make bench``. Figures 1
and 3 are measured twice: with numpy's default BLAS threads, and in a child process with
``OPENBLAS_NUM_THREADS=1`` (on a loaded machine, threaded LAPACK can be several times slower than
single-threaded, which would flatter the structured solver).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from lvmg_design import aggregate as ag
from lvmg_design import secular
from lvmg_design.examples import synthetic_fleet
from lvmg_design.spec import parse_spec

REPEATS = int(os.environ.get("BENCH_REPEATS", "3"))
CLI = [sys.executable, "-m", "lvmg_design"]


def wall(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def timed(fn) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def median(xs) -> float:
    return statistics.median(xs)


def matrices(units: int):
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(units, seed=1)))
    op, bus, counts = ag.class_operating_point(spec, spec.scenarios[0], "auto")
    return ag.fleet_state_matrix(op, bus, counts)


def set_distance(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    ok = True
    child = os.environ.get("BENCH_CHILD") == "1"
    if child:
        print(f"-- again with OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")

    # 1. analyze 400 heterogeneous DGs, process start included, vs bare eigvals on the same A
    spec400 = tmp / "fleet400.yaml"
    spec400.write_text(yaml.safe_dump(synthetic_fleet(400, seed=0)))
    sp = parse_spec(spec400.read_text())
    op, bus, counts = ag.class_operating_point(sp, sp.scenarios[0], "auto")
    A = ag.fleet_state_matrix(op, bus, counts).A
    from lvmg_design.analysis import analyze

    def lapack_path():
        saved, ag.SECULAR_MIN_STATES = ag.SECULAR_MIN_STATES, 10**9
        try:
            return analyze(sp)
        finally:
            ag.SECULAR_MIN_STATES = saved

    # every measurement next to its own baseline (the cores are shared: the load changes by the second)
    t_cli, r_cli, r_sec, r_lap, t_eig = [], [], [], [], []
    for _ in range(REPEATS):
        t_cli.append(wall([*CLI, "analyze", str(spec400), "--json"]))
        t_eig.append(timed(lambda: np.linalg.eigvals(A))[0])
        r_cli.append(t_cli[-1] / t_eig[-1])
        r_sec.append(timed(lambda: analyze(sp))[0] / t_eig[-1])
        e = timed(lambda: np.linalg.eigvals(A))[0]
        r_lap.append(timed(lapack_path)[0] / e)
    ratio = median(r_cli)
    ok &= ratio <= 1.5
    print(f"analyze 400 heterogeneous DGs (1200 states), process start included: {median(t_cli):.3f} s; "
          f"numpy.linalg.eigvals on the same matrix: {median(t_eig):.3f} s; ratio {ratio:.2f}x "
          f"(median of {REPEATS} paired runs; target <= 1.5x) {'OK' if ratio <= 1.5 else 'MISSED'}")
    print(f"  in-process analyze (no process start) / eigvals: secular path {median(r_sec):.2f}x, "
          f"LAPACK path {median(r_lap):.2f}x (it adds the equilibrium, the assembly and the structured "
          f"participation factors to one eigvals call)")

    if not child:
        ok &= section_100k(tmp)
    ok &= section_secular()
    if not child:
        ok &= section_study(tmp)
        section_startup()
        env = {**os.environ, "BENCH_CHILD": "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        ok &= subprocess.run([sys.executable, __file__], env=env).returncode == 0
        print("targets met" if ok else "some targets MISSED (see above)")
    return 3 if child and not ok else 0          # make bench goes on to the other scripts


def section_100k(tmp: Path) -> bool:
    # 2. 100,000 units in 8 classes
    spec100k = tmp / "fleet100k.yaml"
    spec100k.write_text(yaml.safe_dump(synthetic_fleet(100_000, classes=8, seed=0)))
    t_big = median([wall([*CLI, "analyze", str(spec100k), "--json"]) for _ in range(REPEATS)])
    print(f"analyze 100,000 units in 8 classes, process start included: {t_big:.3f} s "
          f"(target < 3 s) {'OK' if t_big < 3.0 else 'MISSED'}")
    return t_big < 3.0


def section_secular() -> bool:
    # 3. secular solver vs LAPACK on the reduced matrix
    for units in (400, 1000):
        sm = matrices(units)
        t_l, lam = min((timed(lambda m=sm: np.linalg.eigvals(m.A_r)) for _ in range(2)), key=lambda x: x[0])
        t_s, res = min((timed(lambda m=sm: secular.solve(m.structured)) for _ in range(2)), key=lambda x: x[0])
        err = set_distance(res.eigenvalues, lam) / np.abs(lam).max()
        print(f"secular solver, {units} DGs ({sm.A_r.shape[0]} states): {t_s:.3f} s in {res.sweeps} sweeps "
              f"vs numpy.linalg.eigvals {t_l:.3f} s: speed-up {t_l / t_s:.1f}x; largest eigenvalue "
              f"difference {err:.1e} x max|λ|; verified {res.converged}")
    return True


def section_study(tmp: Path) -> bool:
    ok = True
    # 4. study of 10,000 samples, locally and on a LocalCluster
    paper = (Path(__file__).resolve().parents[1] / "problems" / "paper_test_microgrid.yaml").read_text()
    study_spec = tmp / "study.yaml"
    study_spec.write_text(paper + "\ntolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n"
                          "constraints: {min_damping_ratio: 0.17, max_frequency_deviation: 2.0}\n")
    out_local = tmp / "local.json"
    t = time.perf_counter()
    with out_local.open("w") as fh:
        subprocess.run([*CLI, "study", str(study_spec), "--samples", "10000", "--seed", "1", "--json"],
                       check=True, stdout=fh)
    t_local = time.perf_counter() - t
    local = json.loads(out_local.read_text())
    print(f"study 10,000 samples (paper microgrid, 5 toleranced fields), local, process start included: "
          f"{t_local:.3f} s; P(pass) = {local['probability']:.4f}")
    try:
        from distributed import LocalCluster
    except ImportError:
        print("study on Dask: skipped (pip install 'lvmg-design[dask]')")
    else:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            out_dask = tmp / "dask.json"
            t = time.perf_counter()
            with out_dask.open("w") as fh:
                subprocess.run([*CLI, "study", str(study_spec), "--samples", "10000", "--seed", "1", "--json",
                                "--scheduler", cluster.scheduler_address], check=True, stdout=fh)
            t_dask = time.perf_counter() - t
        remote = json.loads(out_dask.read_text())
        same = {**remote, "scheduler": None} == {**local, "scheduler": None}
        ok &= same
        print(f"study 10,000 samples on a 2-worker LocalCluster: {t_dask:.3f} s ({t_dask / t_local:.2f}x local); "
              f"identical numbers: {same}")
    return ok


def section_startup() -> None:
    # 5. start-up
    t_py = median([wall([sys.executable, "-c", "pass"]) for _ in range(REPEATS)])
    t_help = median([wall([*CLI, "--help"]) for _ in range(REPEATS)])
    print(f"start-up: lvmg-design --help {t_help:.3f} s vs bare python {t_py:.3f} s ({t_help / t_py:.1f}x)")


if __name__ == "__main__":
    sys.exit(main())
