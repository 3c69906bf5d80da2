"""``lvmg-design screen``: many specs, one row per spec and scenario, the same answers as ``check`` alone.

The fleets are small two-DG specs (the published parametric example with its coupling and droop
varied, so that some pass and some fail), a bad YAML, a spec with a misspelt key, a fleet without
an operating point in one scenario, and a slow spec (120 DGs in network-dynamic with the factor
searches, minutes) stopped by ``--spec-timeout``. Every verdict is compared
with :func:`lvmg_design.check.check` run on the spec alone in this process.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from lvmg_design.cli import run
from tests.conftest import PROBLEMS

BASE = {
    "name": "two-dg",
    "system": {"phases": 3, "nominal_voltage": 180, "nominal_frequency": "60 Hz", "power_filter_cutoff": 31.85},
    "dgs": [{"name": "DG1", "m": 0.001, "n": 0.001, "coupling": {"Z": 0.5, "theta": "22.5 deg"}},
            {"name": "DG2", "m": 0.001, "n": 0.001, "coupling": {"Z": 0.5, "theta": "22.5 deg"}}],
    "loads": [{"name": "load", "P": "10 kW", "Q": "6 kvar"}],
    "scenarios": [{"name": "light", "load_scale": 0.5}, {"name": "full", "load_scale": 1.0}],
}
#: the timeout of the slow spec: the small specs take 0.3 s each (with the factor searches; up to 3 s measured
#: at a load average of 68 on 2 cores), the slow one (:func:`slow_spec`) a minute or more: 10 s separates them
TIMEOUT = 10.0


def fleet(i: int, z: float, m: float) -> dict:
    d = json.loads(json.dumps(BASE))
    d["name"] = f"two-dg-{i}"
    d["dgs"][0]["coupling"]["Z"] = z
    d["dgs"][1]["coupling"]["Z"] = z * 1.3
    d["dgs"][0]["m"] = m
    return d


def slow_spec(units: int = 120, nodes: int = 30) -> dict:
    """120 distinct DGs on a 30-node feeder in network-dynamic: about 700 states, 1-3 s per analysis
    (measured), so a minute or more with the factor searches' 36-odd analyses."""
    dgs = [{"name": f"DG{i}", "node": f"n{i % nodes}", "m": 0.001 * (1 + 0.01 * i), "n": 0.001,
            "coupling": {"R": 0.1, "X": 0.5 + 0.001 * i}} for i in range(units)]
    loads = [{"name": f"L{k}", "node": f"n{k}", "P": 3000.0, "Q": 1000.0} for k in range(nodes)]
    lines = [{"name": f"l{k}", "from": f"n{k}", "to": f"n{k + 1}", "R": 0.01, "X": 0.005} for k in range(nodes - 1)]
    return {"name": "slow", "system": {"phases": 3, "nominal_voltage": 325, "nominal_frequency": 314.16,
                                       "power_filter_cutoff": 31.4},
            "dgs": dgs, "loads": loads, "lines": lines, "analysis": {"model": "network-dynamic"}}


@contextlib.contextmanager
def factor_searches_unbounded():
    """The slow spec is slow by its factor searches (about 200 s estimated); the work budget
    ``LVMG_MAX_FACTOR_SECONDS`` (120 s by default) would skip them and let it finish in seconds, within
    the timeout on a quiet machine. Lifted here (the workers inherit the environment) so the spec is slow
    on any machine."""
    old = os.environ.get("LVMG_MAX_FACTOR_SECONDS")
    os.environ["LVMG_MAX_FACTOR_SECONDS"] = "1000000"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("LVMG_MAX_FACTOR_SECONDS")
        else:
            os.environ["LVMG_MAX_FACTOR_SECONDS"] = old


def write(folder: Path, name: str, data: dict | str) -> Path:
    p = folder / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def small_fleets(folder: Path, n: int) -> list[Path]:
    """``n`` two-DG fleets, couplings 0.05-1.5 ohm and droops 0.5-3 mrad/s/W: both verdicts occur."""
    out = []
    for i in range(n):
        z = 0.05 * (30.0 ** (i / max(n - 1, 1)))
        m = 0.001 * (0.5 + 2.5 * ((i * 7) % n) / max(n - 1, 1))
        out.append(write(folder, f"fleets/f{i:02d}.yaml", fleet(i, z, m)))
    return out


def screen(*argv) -> tuple[int, str, str]:
    """The CLI in-process (also from module-scoped fixtures, where capsys is not available)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run(["screen", *[str(a) for a in argv]])
    return code, out.getvalue(), err.getvalue()


def reference(path: Path, **kw):
    """``check`` on the spec alone, with one BLAS thread as in the screen's workers."""
    from threadpoolctl import threadpool_limits

    from lvmg_design.check import check
    from lvmg_design.spec import load_spec

    with threadpool_limits(1):
        return check(load_spec(path), **kw)


def same(a, b) -> bool:
    # the same code on the same input with one BLAS thread: equal up to the last bits (1e-12 relative
    # allows for a different summation order should a library choose one; none is expected)
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300)


def assert_rows_match_check(rows: list[dict], path: Path, **kw) -> None:
    """The rows of one spec against ``check`` alone (``factors=False``: the factor columns not compared)."""
    res = reference(path, **kw)
    by_scenario = {r["scenario"]: r for r in rows}
    assert set(by_scenario) == {s.name for s in res.scenarios}
    factors = kw.get("factors", True)
    for v in res.scenarios:
        r = by_scenario[v.name]
        assert r["status"] == "ok" and r["pass"] is v.passed, (path, v.name)
        assert r["binding"] == v.check.binding
        assert same(r["critical Re λ (1/s)"], v.check.critical["re"])
        assert same(r["critical ζ (-)"], v.check.critical["damping_ratio"])
        assert same(r["margin damping (-)"], v.check.margins["damping (-)"])
        assert same(r["margin decay (1/s)"], v.check.margins["decay (1/s)"])
        for key, f in v.factors.items():
            assert same(r[key], f.value), (path, v.name, key)
        assert factors == bool(v.factors)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """46 small fleets, a bad YAML, a misspelt key, a fleet infeasible in one scenario, a slow spec."""
    root = tmp_path_factory.mktemp("screen")
    specs = small_fleets(root, 46)
    bad = write(root, "fleets/bad.yaml", "name: [unclosed\nsystem: {\n")
    typo = fleet(99, 0.5, 0.001)
    typo["dgs"][0]["droop_m"] = 0.001
    typo = write(root, "fleets/typo.yaml", typo)
    inf = fleet(98, 0.5, 0.001)
    inf["scenarios"] = [{"name": "normal", "load_scale": 1.0}, {"name": "huge", "load_scale": 1e4}]
    inf = write(root, "fleets/infeasible.yaml", inf)
    slow = write(root, "fleets/slow.yaml", slow_spec())
    out = root / "screen.csv"
    with factor_searches_unbounded():
        code, stdout, err = screen(root / "fleets", "--workers", "2", "--spec-timeout", TIMEOUT, "--out", out,
                                   "--json")
    return {"root": root, "specs": specs, "bad": bad, "typo": typo, "inf": inf, "slow": slow, "out": out,
            "code": code, "doc": json.loads(stdout), "err": err}


def table(path: Path) -> list[dict]:
    import pandas as pd

    df = pd.read_csv(path, keep_default_na=False, na_values=[""], float_precision="round_trip")
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in df.to_dict("records")]


def test_every_spec_gets_its_rows_with_the_verdict_of_check_alone(mixed):
    doc = mixed["doc"]
    assert mixed["code"] == 1 and mixed["err"] == ""            # failures, a timeout, errors: exit 1
    rows = table(mixed["out"])
    assert doc["specs"] == 50 and doc["rows"] == len(rows) == 46 * 2 + 1 + 1 + 2 + 1
    by_spec: dict[str, list[dict]] = {}
    for r in rows:
        by_spec.setdefault(r["spec"], []).append(r)
    assert len(by_spec) == 50
    verdicts = set()
    for k, p in enumerate(mixed["specs"]):
        # every verdict and margin; the Z and m factors (about 18 analyses each) of every fourth spec
        assert_rows_match_check(by_spec[str(p)], p, factors=k % 4 == 0)
        verdicts |= {r["pass"] for r in by_spec[str(p)]}
    assert verdicts == {True, False}                            # both verdicts occur among the fleets
    (bad,) = by_spec[str(mixed["bad"])]
    assert bad["status"] == "error" and bad["pass"] is None and "YAML" in bad["error"]
    (typo,) = by_spec[str(mixed["typo"])]
    assert typo["status"] == "error" and typo["pass"] is None and "droop_m" in typo["error"]
    inf = {r["scenario"]: r for r in by_spec[str(mixed["inf"])]}
    assert inf["huge"]["status"] == "infeasible" and inf["huge"]["pass"] is False and inf["huge"]["error"]
    assert inf["normal"]["status"] == "ok" and inf["normal"]["pass"] is True
    (slow,) = by_spec[str(mixed["slow"])]
    assert slow["status"] == "timeout" and slow["pass"] is None and "--spec-timeout" in slow["error"]
    assert doc["statuses"] == {"error": 2, "timeout": 1, "infeasible": 1, "ok": 46 * 2 + 1}


def test_the_table_is_sorted_worst_first_with_units_and_a_plot(mixed):
    from lvmg_design.screen import sort_key

    rows = table(mixed["out"])
    keys = [sort_key(r) for r in rows]
    assert keys == sorted(keys)
    assert [r["status"] for r in rows[:3]] == ["error", "error", "timeout"]
    ok = [r for r in rows if r["status"] == "ok"]
    fails = [r for r in ok if r["pass"] is False]
    assert fails and ok.index(fails[-1]) < ok.index(next(r for r in ok if r["pass"] is True))
    rel = [r["relative margin (-)"] for r in fails]
    assert rel == sorted(rel) and all(x < 0 for x in rel)
    header = list(rows[0])
    assert header[:5] == ["spec", "scenario", "pass", "status", "error"]
    numeric = [c for c in header if any(isinstance(r[c], float) for r in rows)]
    assert numeric and all(c.endswith(")") for c in numeric), numeric      # a unit in every numeric header
    png = mixed["out"].with_name("screen_margins.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert mixed["doc"]["plot"] == str(png)


def test_the_cache_recomputes_only_the_edited_specs(tmp_path):
    specs = small_fleets(tmp_path, 8)
    cache = tmp_path / "cache"
    args = [tmp_path / "fleets", "--workers", "2", "--cache", cache, "--json"]
    code, out, _ = screen(*args)
    first = json.loads(out)
    assert first["computed"] == 8 and first["cached"] == 0
    for p in specs[:2]:                                  # edit two: a larger coupling on DG1
        d = yaml.safe_load(p.read_text())
        d["dgs"][0]["coupling"]["Z"] *= 1.7
        write(p.parent, p.name, d)
    code, out, _ = screen(*args)
    second = json.loads(out)
    assert second["computed"] == 2 and second["cached"] == 6
    rows = {(r["spec"], r["scenario"]): r for r in second["table"]}
    for p in specs[:2]:
        assert_rows_match_check([r for (s, _), r in rows.items() if s == str(p)], p)
    old = {(r["spec"], r["scenario"]): r for r in first["table"]}
    for key, r in rows.items():
        if key[0] not in {str(p) for p in specs[:2]}:
            assert r == old[key]                          # from the cache: the very same row
    code, out, _ = screen(*args, "--min-damping", "0.05")   # another constraint: another key for every spec
    assert json.loads(out)["computed"] == 8


def test_dask_local_cluster_gives_the_same_table_as_the_local_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    small_fleets(tmp_path, 6)
    write(tmp_path, "fleets/bad.yaml", "name: [\n")
    code_l, out_l, _ = screen(tmp_path / "fleets", "--workers", "2", "--cache", tmp_path / "c1", "--json")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster:
        code_d, out_d, _ = screen(tmp_path / "fleets", "--scheduler", cluster.scheduler_address,
                                  "--cache", tmp_path / "c2", "--json")
    local, dask = json.loads(out_l), json.loads(out_d)
    assert code_l == code_d == 1 and dask["scheduler"] and dask["computed"] == 7
    assert dask["table"] == local["table"]                # bit for bit: the same rows in the same order


def test_interrupt_keeps_finished_rows_and_the_next_run_resumes(tmp_path):
    small_fleets(tmp_path, 20)
    # sorted last, and a minute long: the interrupt after the first rows lands while the screen runs,
    # however slowly the machine schedules this test
    write(tmp_path, "fleets/slow.yaml", slow_spec())
    cache, out = tmp_path / "cache", tmp_path / "t.xlsx"
    journal = cache / "journal.jsonl"
    env = dict(os.environ, PYTHONUNBUFFERED="1", LVMG_MAX_FACTOR_SECONDS="1000000")   # slow on any machine
    proc = subprocess.Popen([sys.executable, "-m", "lvmg_design", "screen", str(tmp_path / "fleets"), "--workers",
                             "1", "--cache", str(cache), "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and len(journal.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    kept = [json.loads(line) for line in journal.read_text().splitlines()]
    assert 2 <= len(kept) <= 20 and all(k["spec"] != str(tmp_path / "fleets" / "slow.yaml") for k in kept)
    assert not out.exists()                               # the table only at the end (atomic)
    with factor_searches_unbounded():
        code, stdout, _ = screen(tmp_path / "fleets", "--workers", "2", "--cache", cache, "--json",
                                 "--spec-timeout", TIMEOUT)
    doc = json.loads(stdout)
    assert doc["cached"] == len(kept) and doc["computed"] == 21 - len(kept)
    assert doc["specs"] == 21 and len({r["spec"] for r in doc["table"]}) == 21
    assert doc["statuses"]["timeout"] == 1               # the slow spec, stopped this time


def test_manifest_rows_with_overrides_and_an_import_request(tmp_path):
    pytest.importorskip("pandapower")
    from threadpoolctl import threadpool_limits

    from lvmg_design.check import check
    from lvmg_design.importers.pandapower import DGPlacement, load_net, spec_from_pandapower
    from lvmg_design.spec import _validate, load_spec

    a, b = small_fleets(tmp_path, 2)
    source = {"source": "networks:create_kerber_landnetz_freileitung_2", "name": "req",
              "dgs": ["bus_1_2:10 kVA", "bus_1_4:15 kVA"], "model": "simplified"}
    manifest = write(tmp_path, "m.yaml", {"specs": [
        {"spec": "fleets/f00.yaml", "load_scale": 1.5, "constraints": {"min_damping_ratio": 0.1}},
        "fleets/f01.yaml", source]})
    code, out, _ = screen(manifest, "--workers", "1", "--cache", tmp_path / "c", "--no-factors", "--json")
    doc = json.loads(out)
    assert doc["specs"] == 3
    rows: dict[str, list] = {}
    for r in doc["table"]:
        rows.setdefault(r["spec"], []).append(r)
    with threadpool_limits(1):
        sp = load_spec(a).scale("scenarios.*.load_scale", 1.5).replace("constraints.min_damping_ratio", 0.1)
        ref_a = check(sp, factors=False)
        data, _ = spec_from_pandapower(load_net(source["source"]),
                                       [DGPlacement("bus_1_2", 1e4), DGPlacement("bus_1_4", 1.5e4)], name="req")
        ref_s = check(_validate(data, None), model="simplified", factors=False)
    for ref, key in ((ref_a, str(a)), (ref_s, next(k for k in rows if k.startswith(str(manifest) + "#2")))):
        got = {r["scenario"]: r for r in rows[key]}
        for v in ref.scenarios:
            assert got[v.name]["pass"] is v.passed and got[v.name]["binding"] == v.check.binding
            assert same(got[v.name]["critical Re λ (1/s)"], v.check.critical["re"])
            assert same(got[v.name]["margin damping (-)"], v.check.margins["damping (-)"])
    assert rows[key][0]["model"] == "simplified" and rows[key][0]["DGs (-)"] == 2
    assert_rows_match_check(rows[str(b)], b, factors=False)
    # the same rows from a CSV manifest
    csv = write(tmp_path, "m.csv", "spec,load_scale,min_damping_ratio\nfleets/f00.yaml,1.5,0.1\n")
    code, out, _ = screen(csv, "--workers", "1", "--cache", tmp_path / "c2", "--no-factors", "--json")
    assert json.loads(out)["table"] == [r for r in doc["table"] if r["spec"] == str(a)]


BAD = [
    ([], "INPUT"),
    (["{tmp}/missing"], "INPUT[0]"),
    (["{tmp}/*.nothing"], "INPUT[0]"),
    (["{spec}", "--out", "{tmp}/t.pdf"], "--out"),
    (["{spec}", "--out", "/dev/null/t.csv"], "--out"),
    (["{spec}", "--workers", "0"], "--workers"),
    (["{spec}", "--spec-timeout", "0"], "--spec-timeout"),
    (["{spec}", "--spec-timeout", "nan"], "--spec-timeout"),
    (["{spec}", "--min-damping", "2"], "--min-damping"),
    (["{spec}", "--min-decay", "inf"], "--min-decay"),
    (["{spec}", "--design", "fastest"], "--design"),
    (["{spec}", "--cache", "{spec}"], "--cache"),
    (["{tmp}/bad.csv"], "column 'bogus'"),
    (["{tmp}/bad_manifest.yaml"], "specs[0].bogus"),
    (["{tmp}/bad_scale.yaml"], "specs[0].load_scale"),
]


@pytest.mark.parametrize("argv,flag", BAD, ids=[" ".join(a) or "no input" for a, _ in BAD])
def test_bad_input_exits_2_naming_the_option(argv, flag, tmp_path, run_cli, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = write(tmp_path, "s.yaml", fleet(0, 0.5, 0.001))
    write(tmp_path, "bad.csv", "spec,bogus\ns.yaml,1\n")
    write(tmp_path, "bad_manifest.yaml", {"specs": [{"spec": "s.yaml", "bogus": 1}]})
    write(tmp_path, "bad_scale.yaml", {"specs": [{"spec": "s.yaml", "load_scale": -1}]})
    code, out, err = run_cli("screen", *[a.format(tmp=tmp_path, spec=spec) for a in argv])
    assert code == 2 and out == "", (code, out, err)
    assert flag in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_every_table_format_holds_the_same_rows(tmp_path):
    import pandas as pd

    small_fleets(tmp_path, 3)
    write(tmp_path, "fleets/bad.yaml", "name: [\n")
    cache = tmp_path / "c"
    docs = {}
    for suffix in ("csv", "parquet", "xlsx", "md"):
        code, out, _ = screen(tmp_path / "fleets", "--workers", "1", "--cache", cache, "--no-factors",
                              "--out", tmp_path / f"t.{suffix}", "--json")
        docs[suffix] = json.loads(out)
        assert code == 1 and (tmp_path / "t_margins.png").exists()
    assert docs["csv"]["computed"] == 4 and all(docs[s]["cached"] == 3 for s in ("parquet", "xlsx", "md"))
    csv = pd.read_csv(tmp_path / "t.csv", float_precision="round_trip")
    for frame in (pd.read_parquet(tmp_path / "t.parquet"), pd.read_excel(tmp_path / "t.xlsx", sheet_name="Screen")):
        assert list(frame.columns) == list(csv.columns) and len(frame) == len(csv) == 7
        assert frame["spec"].tolist() == csv["spec"].tolist()
        assert frame["pass"].tolist()[1:] == csv["pass"].tolist()[1:]       # row 0: the bad YAML, no verdict
        assert pd.isna(frame["pass"].iloc[0]) and pd.isna(csv["pass"].iloc[0])
        # the same numbers: parquet stores doubles and csv their round-trip decimal form (exact); an xlsx
        # cell as written by openpyxl may lose the 17th digit (1e-14 relative covers it)
        for a, b in zip(frame["relative margin (-)"].fillna(0), csv["relative margin (-)"].fillna(0), strict=True):
            assert math.isclose(a, b, rel_tol=1e-14)
    md = (tmp_path / "t.md").read_text()
    assert md.startswith("# screen: 4 specs") and "t_margins.png" in md and "bad.yaml" in md


def test_design_columns_equal_the_design_alone(tmp_path):
    from threadpoolctl import threadpool_limits

    from lvmg_design.design import max_droop, min_z
    from lvmg_design.spec import load_spec

    path = PROBLEMS / "paper_min_z.yaml"
    for which, fn, column in (("min-Z", min_z, "design ΣZ (ohm)"), ("max-droop", max_droop, "design droop factor (-)")):
        code, out, _ = screen(path, "--workers", "1", "--cache", tmp_path / which, "--no-factors", "--design", which,
                              "--json")
        rows = json.loads(out)["table"]
        with threadpool_limits(1):
            spec = load_spec(path)
            res = fn(spec)
        assert {r["design status"] for r in rows} == {res.status} and {r["design"] for r in rows} == {which}
        if which == "min-Z":
            expected = sum(d.count * next(x["Z"] for x in res.dgs if x["name"] == d.name) for d in spec.dgs)
        else:
            expected = res.scale if res.scale is not None else min(
                x["m"] / spec.dg(x["name"]).m for x in res.dgs)
        # the same design computed twice (IPOPT is deterministic on the same input): equal to 1e-9
        assert math.isclose(rows[0][column], expected, rel_tol=1e-9), (which, rows[0][column], expected)
        assert code == (0 if res.ok and all(r["pass"] for r in rows) else 1)
