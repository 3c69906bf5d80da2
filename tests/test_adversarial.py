"""What an adversarial re-run found (issue 21, item 4): internal errors, contract slips, budgets and
round-off verdicts. Each test failed before its fix. Signals: ``tests/test_interrupts.py``.
"""

from __future__ import annotations

import os
import stat

import pytest
import yaml

from lvmg_design.errors import SpecError
from lvmg_design.spec import parse_spec
from tests.conftest import PROBLEMS, TWO_DG

MIN_Z = PROBLEMS / "paper_min_z.yaml"
DETAILED = PROBLEMS / "paper_detailed.yaml"


def _write(tmp_path, data: dict, name: str = "s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


# -- internal errors -----------------------------------------------------------------------------


def test_a_300_character_spec_name_gets_a_default_report(run_cli, tmp_path, monkeypatch):
    data = yaml.safe_load(TWO_DG.read_text())
    data["name"] = "x" * 300
    p = _write(tmp_path, data)
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli("check", p, "--report", "default")
    assert code == 0, err
    (folder,) = (tmp_path / "reports").iterdir()
    assert len(folder.name) <= 96 and folder.name.startswith("x" * 50)    # cut, with a hash of the whole name
    assert (folder / "check.md").exists() and (folder / "check.xlsx").exists()
    data["name"] = "x" * 299 + "y"          # another long name: another folder (the hash differs)
    code, _, err = run_cli("check", _write(tmp_path, data), "--report", "default")
    assert code == 0, err
    assert len(list((tmp_path / "reports").iterdir())) == 2


@pytest.mark.parametrize(("option", "suffix"), [("--write-spec", ".yaml"), ("--report", ".md"), ("--report", "/")])
def test_a_file_name_too_long_is_refused_before_work(run_cli, tmp_path, option, suffix):
    target = tmp_path / ("y" * 300 + suffix)
    command = "min-Z" if option == "--write-spec" else "check"
    spec = MIN_Z if option == "--write-spec" else TWO_DG
    code, out, err = run_cli(command, spec, option, str(target))
    assert code == 2, (out, err)
    assert err.startswith(f"lvmg-design: {option}:") and "255" in err and err.count("\n") == 1, err
    assert out == ""                        # refused before work: nothing computed, nothing printed


def test_min_z_of_a_single_dg_is_a_real_answer(tmp_path):
    from lvmg_design.analysis import analyze
    from lvmg_design.check import check
    from lvmg_design.design import min_z

    data = yaml.safe_load(MIN_Z.read_text())
    data["dgs"] = [{k: v for k, v in data["dgs"][0].items() if k != "node"}]
    data["loads"] = [{"name": "load1", "R": 47, "X": 56.5}]
    data["lines"] = []
    spec = parse_spec(yaml.safe_dump(data))
    res = min_z(spec)
    assert res.status == "solved", res.reason
    (dg,) = res.dgs
    lo = spec.design.min_Z.bounds.Z[0]
    # independent check: the answer meets the constraints in the verification model, and since it sits
    # on its lower bound nothing smaller is allowed -- the bound is the minimum (1e-9: the bound is
    # written back exactly, up to the R/X round trip)
    assert dg["Z"] == pytest.approx(lo, rel=1e-9)
    verdict = check(res.spec, model=res.verify_model, factors=False)
    assert verdict.passed
    assert analyze(res.spec, model=res.verify_model).scenarios[0].modal.stable


def test_sdp_certificate_of_one_and_zero_states_is_closed_form():
    import numpy as np

    from lvmg_design.certify import sdp_certificate

    assert sdp_certificate(np.array([[-3.0]])).passed is True
    assert sdp_certificate(np.array([[0.5]])).passed is False
    assert sdp_certificate(np.zeros((0, 0))).passed is True


# -- contract slips ------------------------------------------------------------------------------


def test_a_quoted_star_is_a_name_not_a_wildcard(two_dg):
    from lvmg_design.paths import join_path, split_path

    assert len(two_dg.get("loads.*.P")) == len(two_dg.loads)
    with pytest.raises(SpecError, match=r"no loads item named '\*'"):
        two_dg.get('loads["*"].P')
    with pytest.raises(SpecError, match=r"no dgs item named '\*'"):
        two_dg.replace('dgs."*".m', 0.002)
    assert join_path(split_path('loads["*"].P')) == 'loads["*"].P'
    assert join_path(split_path("loads.*.P")) == "loads.*.P"


def test_a_quoted_star_names_an_item_called_star():
    data = yaml.safe_load(TWO_DG.read_text())
    data["loads"] = [{**data["loads"][0], "name": "*"}, {**data["loads"][0], "name": "other", "P": 99.0}]
    spec = parse_spec(yaml.safe_dump(data))
    new = spec.replace('loads["*"].P', 12.0)
    assert [ld.P for ld in new.loads] == [12.0, 99.0]          # only the load called *


def test_tradeoff_to_out_of_range_names_the_option(run_cli):
    code, out, err = run_cli("tradeoff", MIN_Z, "--to", "1e300")
    assert code == 2
    assert err.startswith("lvmg-design: --to:"), err
    code, out, err = run_cli("tradeoff", MIN_Z, "--from", "1e-300")
    assert code == 2 and err.startswith("lvmg-design: --from:"), err


def test_written_spec_has_the_mode_an_ordinary_write_gives(tmp_path):
    from lvmg_design.report.spec_file import write_spec_file

    old = os.umask(0o022)
    try:
        new = write_spec_file(tmp_path / "new.yaml", "a: 1\n")
        assert stat.S_IMODE(new.stat().st_mode) == 0o644          # 0666 less the umask, as open() gives
        kept = tmp_path / "kept.yaml"
        kept.write_text("old\n")
        kept.chmod(0o640)
        write_spec_file(kept, "a: 2\n")
        assert stat.S_IMODE(kept.stat().st_mode) == 0o640          # an existing file keeps its mode
        assert kept.read_text() == "a: 2\n"
        os.umask(0o077)
        assert stat.S_IMODE(write_spec_file(tmp_path / "private.yaml", "a: 3\n").stat().st_mode) == 0o600
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.yaml", "new.yaml", "private.yaml"]


@pytest.mark.parametrize(("spec", "param", "model"), [
    (DETAILED, "dgs.*.inner.Kiv", "simplified"),
    (DETAILED, "dgs.*.inner.Kpc", "network-dynamic"),
    (MIN_Z, "lines.*.R", "simplified"),
])
def test_sweep_of_a_field_the_model_does_not_use_is_refused(run_cli, spec, param, model):
    code, out, err = run_cli("sweep", spec, "--param", param, "--from", "1", "--to", "2", "--steps", "3",
                             "--model", model)
    assert code == 2, out
    assert err.startswith(f"lvmg-design: --param {param}:") and model in err, err


def test_sweep_of_an_inner_field_in_the_detailed_model_moves_the_spectrum(detailed_spec):
    from lvmg_design.sweep import sweep

    res = sweep(detailed_spec, "dgs.*.inner.Kiv", 100.0, 500.0, 3, model="detailed")
    crit = [p.critical.real for p in res.points]
    assert max(crit) - min(crit) > 0.1          # not flat: the detailed model uses Kiv (measured ~1.5 1/s)


@pytest.fixture
def detailed_spec():
    from lvmg_design.spec import load_spec

    return load_spec(DETAILED)


# -- round-off verdicts at extreme but accepted gains ----------------------------------------------


def _detailed(tmp_path, gains: dict, one_dg: bool = False, name: str = "s.yaml"):
    data = yaml.safe_load(DETAILED.read_text())
    for d in data["dgs"]:
        d["inner"] = {"preset": "pogaku2007", **gains}
    if one_dg:                                   # one DG on one bus: 15 states, fast in 60-digit arithmetic
        data["dgs"] = [{k: v for k, v in data["dgs"][0].items() if k != "node"}]
        data["loads"] = [{"name": "load1", "R": 47, "X": 56.5}]
        data["lines"] = []
    return _write(tmp_path, data, name)


def test_huge_voltage_gain_is_resolved_and_agrees_with_60_digit_arithmetic(tmp_path):
    import mpmath
    import numpy as np

    from lvmg_design.analysis import analyze
    from lvmg_design.models import build_model
    from lvmg_design.spec import load_spec

    spec = load_spec(_detailed(tmp_path, {"Kpv": 1e12}, one_dg=True))
    res = analyze(spec).scenarios[0]
    # independent reference: the eigenvalues of the tool's own reduced matrix in 60-digit arithmetic
    mdl = build_model(spec)
    A = mdl.linearise(mdl.operating_point(spec.scenarios[0])).A_r
    mpmath.mp.dps = 60
    exact = np.array([complex(z) for z in mpmath.eig(mpmath.matrix(A.tolist()), left=False, right=False)])
    assert exact.real.max() < 0                                     # truly stable ...
    assert res.modal.stable                                         # ... and so is the verdict
    got = np.array([m.eigenvalue for m in res.modal.eigenvalues if not m.structural])
    slow_exact = exact[np.abs(exact) < 1e-6]                        # the integrator modes near -Kiv/Kpv
    assert slow_exact.size >= 1
    for z in slow_exact:
        # the decoupled slow block's accuracy bound is ~5e-11 1/s on this matrix; 1e-10 is twice that,
        # and far below the modes' distance 3.9e-10 from the axis
        assert np.min(np.abs(got - z)) < 1e-10, (z, got[np.argsort(np.abs(got - z))[:2]])
    assert any("decoupling" in n for n in res.modal.notes)


def test_huge_current_gain_gives_the_same_verdict_whatever_m(tmp_path, run_cli):
    import json

    p = _detailed(tmp_path, {"Kpc": 1e12})
    for k in (1.0, 1.02, 1.05):                  # the verdict flipped stable/unstable/stable over this range
        data = yaml.safe_load(p.read_text())
        for d in data["dgs"]:
            d["m"] = d["m"] * k
        code, out, err = run_cli("analyze", _write(tmp_path, data, f"m{k}.yaml"), "--json")
        assert code == 0, err
        sc = json.loads(out)["scenarios"][0]
        assert sc["stable"], sc["critical"]
        # the slowest modes are the current integrators, -Kic/Kpc = -1.6e-8 1/s (singular perturbation
        # of a PI with a huge proportional gain, independent of m); 1e-3 relative is far above the
        # decoupled accuracy (~4e-11 1/s, 3e-3 of the value) ... and far below a sign error
        assert sc["critical"]["re"] == pytest.approx(-16000 / 1e12, rel=5e-3)


def test_a_verdict_no_arithmetic_supports_is_refused_naming_the_field(tmp_path, run_cli):
    # Kpv = 1e12 with Kiv = 1e-12: integrator modes near -Kiv/Kpv = -1e-24 1/s, far below the 1e-16
    # relative resolution of any double-precision spectrum of this matrix
    p = _detailed(tmp_path, {"Kpv": 1e12, "Kiv": 1e-12})
    code, out, err = run_cli("check", p)
    assert code == 2, (out, err)
    assert err.startswith("lvmg-design: dgs[") and ".inner.K" in err and "known only to" in err, err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_ordinary_spectra_are_not_touched(two_dg):
    from lvmg_design.accuracy import eigen_errors
    from lvmg_design.analysis import analyze

    res = analyze(two_dg).scenarios[0]
    assert not res.modal.notes
    # the bound on a well-scaled matrix is tiny against the critical decay (6.7 1/s)
    lam, err, _w = eigen_errors(res.state_matrix.A_r)
    assert err.max() < 1e-9


# -- budgets that see the work -------------------------------------------------------------------


def _refused(spec, params: dict, command: str, env: dict | None = None, monkeypatch=None) -> SpecError | None:
    from lvmg_design.limits import check_budgets

    for k, v in (env or {}).items():
        monkeypatch.setenv(k, str(v))
    try:
        check_budgets(spec, params, command=command)
    except SpecError as exc:
        return exc
    return None


def test_simulate_of_a_million_unit_class_fleet_counts_every_unit(two_dg):
    spec = two_dg.replace("dgs.DG1.count", 1_000_000)
    # the simplified analysis serves the fleet per class (3 x 2 states), but simulate integrates every
    # unit: 3 x 1000001 states x (1 s / 1 ms + 1) output points = 3e9 values, above 5e7
    exc = _refused(spec, {"--t-end": 1.0, "--dt": 1e-3}, "simulate")
    assert exc is not None and "LVMG_MAX_" in str(exc)
    assert _refused(two_dg, {"--t-end": 1.0, "--dt": 1e-3}, "simulate") is None


def test_many_scenarios_are_refused_with_the_estimate(two_dg, monkeypatch):
    from lvmg_design.spec import _validate

    data = two_dg.model_dump(by_alias=True, exclude_none=True)
    data["scenarios"] = [{"name": f"s{i}", "load_scale": 0.5 + i / 2000} for i in range(1000)]
    spec = _validate(data, None)
    assert _refused(spec, {}, "check") is None              # 1000 x 6 states: ~10 s, inside 900 s
    exc = _refused(spec, {}, "check", {"LVMG_MAX_SECONDS": 5}, monkeypatch)
    assert exc is not None and exc.problems[0][0] == "scenarios" and "1000 scenarios" in str(exc), exc


def test_a_feeder_in_network_dynamic_is_estimated_by_its_states(monkeypatch):
    from tests.conftest import bus_fleet_spec

    spec = bus_fleet_spec(200)
    # 200 DGs x 5 states + the load branch: ~1000 states, ~17 s per scenario at 3e9 flop/s
    exc = _refused(spec, {"--model": "network-dynamic"}, "check", {"LVMG_MAX_SECONDS": 10}, monkeypatch)
    assert exc is not None and "states" in str(exc) and "LVMG_MAX_SECONDS" in str(exc)


def test_per_dg_design_of_2000_dgs_is_refused_before_work():
    from tests.conftest import bus_fleet_spec

    spec = bus_fleet_spec(2000)                             # per-DG min-Z (common_scale false), verified simplified
    exc = _refused(spec, {}, "min-Z")
    assert exc is not None and "LVMG_MAX_DESIGN_MB" in str(exc) and "MB" in str(exc), exc
    # the common-scale design is one parameter: no per-DG memory (the states, 6000, are within budget)
    assert _refused(bus_fleet_spec(2000, design={"min_Z": {"common_scale": True}}), {}, "min-Z") is None


def test_a_design_verified_in_a_model_beyond_the_states_budget_is_refused():
    from tests.conftest import bus_fleet_spec

    spec = bus_fleet_spec(1500, design={"verify_model": "network-dynamic", "min_Z": {"common_scale": True}})
    exc = _refused(spec, {}, "min-Z")                       # 1500 x 5 states in the verification model
    assert exc is not None and exc.problems[0][0] == "design.verify_model", exc


def test_check_factors_fit_their_budget(detailed_spec, monkeypatch):
    import sys
    import time

    from lvmg_design.check import check

    monkeypatch.setenv("LVMG_MAX_FACTOR_SECONDS", "1")      # the factors of this spec take ~5 s
    # the estimate is the measured analysis time times FACTOR_COST: on a quiet fast machine it can fall under
    # 1 s, so the estimate is made to exceed the budget whatever the machine (the rule under test)
    monkeypatch.setattr(sys.modules["lvmg_design.check"], "FACTOR_COST", 1e6)
    t0 = time.perf_counter()
    quick = check(detailed_spec)
    # one analysis (~0.1-1 s) instead of ~35 margin evaluations (~5 s measured); 4 s allows a loaded machine
    assert time.perf_counter() - t0 < 4.0
    assert quick.passed == check(detailed_spec, factors=False).passed    # the verdict does not depend on them
    for f in quick.scenarios[0].factors.values():
        assert f.value is None and "LVMG_MAX_FACTOR_SECONDS" in f.note


def test_study_json_is_streamed_and_equals_the_whole_document(monkeypatch, capsys):
    import json

    import lvmg_design.cli.study as cli_study
    from lvmg_design.cli.common import emit_json
    from lvmg_design.spec import load_spec
    from lvmg_design.study import run_study

    spec = load_spec(PROBLEMS / "paper_tolerance_study.yaml")
    res = run_study(spec, 1200, seed=3)
    monkeypatch.setattr(cli_study, "ROWS_PER_CHUNK", 500)     # three chunks, the last one short
    from lvmg_design.cli.common import emit_json_stream

    emit_json_stream(res.to_dict(per_sample=False), "table",
                     (res.rows(i, i + 500) for i in range(0, res.samples, 500)))
    streamed = json.loads(capsys.readouterr().out)
    emit_json(res.to_dict())
    whole = json.loads(capsys.readouterr().out)
    assert streamed == whole and len(streamed["table"]) == 1200


def test_study_report_of_more_rows_than_the_budget_is_refused(run_cli, tmp_path, monkeypatch):
    monkeypatch.setenv("LVMG_MAX_REPORT_ROWS", "100")
    code, out, err = run_cli("study", PROBLEMS / "paper_tolerance_study.yaml", "--samples", "101",
                             "--report", tmp_path / "r.xlsx")
    assert code == 2 and err.startswith("lvmg-design: --report:") and "LVMG_MAX_REPORT_ROWS" in err, err


def test_an_eigenvalue_known_to_many_digits_on_a_boundary_is_a_zero_margin_not_a_refusal():
    import numpy as np

    from lvmg_design.accuracy import _doubtful

    lam = np.array([complex(-13.3, 132.0), complex(5.5e-7, 0.0)])
    zeta = 13.3 / abs(lam[0])                              # the first sits exactly on the damping floor
    err = np.array([1.3e-13, 1.4e-5])                      # measured bounds: a design's boundary, Kpv = 1e12
    assert list(_doubtful(lam, err, 0.0, zeta)) == [False, True]


def test_a_cluster_of_near_identical_dgs_on_a_feeder_is_not_refused():
    """Wilkinson's per-eigenvalue bound blows up inside a cluster of nearly equal modes (120 near-identical
    DGs on a 30-node feeder: a mode at -51.5+290j bounded by +-640 1/s, refused before the a posteriori
    check); the eigenvalues themselves are accurate, and the verdict stands. Independent reference: the
    eigenvalues of the same reduced matrix in the opposite orientation (its transpose), computed apart."""
    import numpy as np

    from lvmg_design import analyze
    from lvmg_design.spec import parse_spec
    from tests.test_screen import slow_spec

    spec = parse_spec(yaml.safe_dump(slow_spec()))
    res = analyze(spec, participation=False)
    sc = res.scenarios[0]
    assert sc.modal.critical.re < 0                     # a verdict, and stable
    lam_t = np.linalg.eigvals(np.asarray(sc.state_matrix.A_r, float).T)
    # the critical eigenvalue is found again in the transpose to 1e-6 relative: far inside its distance to
    # the stability boundary (Re = -3.5 of |lambda| = 83), so the arithmetic supports the verdict
    crit = complex(sc.modal.critical.re, sc.modal.critical.im)
    assert np.min(np.abs(lam_t - crit)) < 1e-6 * abs(crit)
