"""Monte Carlo studies: vectorised batches against the serial analysis, Dask against local."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.cli import run
from lvmg_design.constraints import evaluate
from lvmg_design.errors import InfeasibleOperatingPoint, SpecError
from lvmg_design.spec import parse_spec
from lvmg_design.study import run_study

PAPER = (Path(__file__).resolve().parents[1] / "problems" / "paper_test_microgrid.yaml").read_text()
TOL = "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n"
CON = "constraints: {min_damping_ratio: 0.17, max_frequency_deviation: 2.0, max_voltage_deviation: 2.0}\n"


def _spec(extra: str = TOL + CON):
    return parse_spec(PAPER + "\n" + extra)


def test_batches_match_the_serial_analysis():
    spec = _spec()
    res = run_study(spec, 12, seed=4)
    for k in range(12):
        sp = spec
        for j, v in enumerate(res.problem.varied):
            sp = sp.scale(v.path, res.factors[k, j])           # the documented meaning of a tolerance
        sr = analyze(sp).scenarios[0]
        chk = evaluate(sr, sp.constraints, sp.system.E_s, sp.system.w_s)
        assert chk.passed == res.passed[k]
        got = res.sample_dict(k)["scenarios"][0]["margins"]
        for key, value in chk.margins.items():
            # same equations on a stack vs one by one; eigenvalues of 5 x 5 matrices to rounding
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-9)


def test_classes_and_exact_fallback_match_serial():
    # DG1 as a class of 3 units behind resistive couplings: the analytic equilibrium (17) fails,
    # some samples have an exact one (A4), others none at all
    text = PAPER.replace("  - name: DG1\n", "  - name: DG1\n    count: 3\n")
    spec = parse_spec(text + "\ntolerances: {dgs.*.coupling.Z: 0.2, dgs.DG2.n: 0.2}\n")
    spec = spec.scale("dgs.*.coupling.R", 17.0)
    res = run_study(spec, 6, seed=2)
    assert res.values["exact"].any() and not res.values["feasible"].all()
    for k in range(6):
        sp = spec
        for j, v in enumerate(res.problem.varied):
            sp = sp.scale(v.path, res.factors[k, j])
        if not res.values["feasible"][k, 0]:
            with pytest.raises(InfeasibleOperatingPoint):
                analyze(sp)
            assert not res.passed[k]
            continue
        sr = analyze(sp).scenarios[0]
        assert sr.op.method == "exact"
        # Newton to 1e-12 relative residual on both sides: abscissa agrees far below 1e-7
        assert res.values["abscissa"][k, 0] == pytest.approx(sr.modal.critical.re, rel=1e-7, abs=1e-7)


def test_pass_probability_against_the_bisected_boundary():
    """One varied field: a sample passes exactly when its factor is on the safe side of the
    damping boundary, found here independently by bisection on the serial analysis."""
    spec = _spec("tolerances: {dgs.DG1.coupling.Z: 0.3}\nconstraints: {min_damping_ratio: 0.172}\n")

    def margin(f: float) -> float:
        sp = spec.scale("dgs.DG1.coupling.Z", f)
        sr = analyze(sp).scenarios[0]
        return evaluate(sr, sp.constraints, sp.system.E_s, sp.system.w_s).margins["damping (-)"]

    lo, hi = 0.7, 1.3
    m_lo, m_hi = margin(lo), margin(hi)
    assert m_lo * m_hi < 0                                      # the boundary lies inside the range
    for _ in range(40):                                         # 0.6 / 2**40: far below any sample gap
        mid = 0.5 * (lo + hi)
        if (margin(mid) > 0) == (m_hi > 0):
            hi = mid
        else:
            lo = mid
    res = run_study(spec, 400, seed=7)
    f = res.factors[:, 0]
    expected = (f > hi) if m_hi > 0 else (f < lo)
    assert np.array_equal(res.passed, expected)
    assert 0.05 < res.probability < 0.95


def test_dask_local_cluster_gives_identical_numbers():
    distributed = pytest.importorskip("distributed")
    spec = _spec()
    local = run_study(spec, 1200, seed=11)                      # three batches of 500, 500, 200
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_study(spec, 1200, seed=11, scheduler=cluster.scheduler_address)
    assert np.array_equal(local.factors, remote.factors)
    for key, value in local.values.items():
        assert np.array_equal(value, remote.values[key], equal_nan=value.dtype.kind == "f"), key
    assert local.to_dict() == {**remote.to_dict(), "scheduler": None}


def test_seed_fixes_the_draw():
    spec = _spec()
    a, b, c = run_study(spec, 50, seed=1), run_study(spec, 50, seed=1), run_study(spec, 50, seed=2)
    assert np.array_equal(a.factors, b.factors) and not np.array_equal(a.factors, c.factors)
    assert np.all(np.abs(a.factors - 1) <= np.array([v.tolerance for v in a.problem.varied]))


def test_cli_study(tmp_path, capsys, monkeypatch):
    path = tmp_path / "s.yaml"
    path.write_text(PAPER + "\n" + TOL + CON)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)     # as on a terminal
    assert run(["study", str(path), "--samples", "200", "--seed", "5"]) == 0
    out = capsys.readouterr()
    assert "probability of meeting the constraints" in out.out and "worst case" in out.out
    assert "200/200" in out.err                                 # the progress bar
    assert run(["study", str(path), "--samples", "200", "--seed", "5", "--json"]) == 0
    out = capsys.readouterr()
    assert out.err == ""                                        # silent under --json
    doc = json.loads(out.out)
    assert len(doc["table"]) == 200 and doc["passed"] + doc["failed"] == 200
    assert doc["probability"] == pytest.approx(doc["passed"] / 200)
    assert doc["worst"]["relative_margin"] == min(r["relative margin (-)"] for r in doc["table"])


@pytest.mark.parametrize("tol, field", [
    ("{dgs.*.cupling.Z: 0.1}", "tolerances.dgs.*.cupling.Z"),
    ("{dgs.*.m: 1.5}", "tolerances.dgs.*.m"),
    ("{system.nominal_voltage: 0.1}", "tolerances.system.nominal_voltage"),
])
def test_bad_tolerances_name_the_field(tmp_path, capsys, tol, field):
    path = tmp_path / "s.yaml"
    path.write_text(PAPER + f"\ntolerances: {tol}\n")
    assert run(["study", str(path), "--samples", "10"]) == 2
    err = capsys.readouterr().err
    assert field in err and len(err.strip().splitlines()) == 1


def test_no_tolerances_is_an_error():
    with pytest.raises(SpecError, match="tolerances"):
        run_study(parse_spec(PAPER), 10)
