"""Every command with grid-following (GFL) units present (issue 23): analyze, check, sweep, study, min-Z,
max-droop, simulate, reports. The GFL units are never design variables; the outputs list them."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

from tests.conftest import ROOT

from .test_gfl import BASE

WEAK = ROOT / "problems" / "gfl_weak_grid.yaml"


def _small(tmp_path, **changes):
    """The two-DG network of tests/test_gfl.py with its two GFL units, network-dynamic, mild constraints."""
    data = copy.deepcopy(BASE)
    data["analysis"] = {"model": "network-dynamic"}
    data["constraints"] = {"min_damping_ratio": 0.05, "min_decay_rate": 1.0}
    data.update(changes)
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_analyze_lists_the_gfl_units_and_their_operating_points(tmp_path, run_cli):
    spec = _small(tmp_path)
    code, out, err = run_cli("analyze", spec, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert [g["name"] for g in doc["gfls"]] == ["PV1", "PV2"]
    assert doc["gfls"][0]["P"] == 300 and doc["gfls"][0]["pll"]["kp"] > 0
    eq = doc["scenarios"][0]["equilibrium"]["gfls"]
    assert {r["name"] for r in eq} == {"PV1", "PV2"}
    # the GFL states are in the modes' participation (named PV1.pll_theta ...)
    names = {k for m in doc["scenarios"][0]["modes"] for k in m["participation"]}
    assert {"PV1.pll_theta", "PV1.pll_eps", "PV1.V_m"} <= names
    code, out, _ = run_cli("analyze", spec)
    assert "GFL units (grid-following" in out and "w_pll (rad/s)" in out and "PV2" in out


def test_check_names_a_binding_pll_mode(run_cli):
    # the weak-grid anchor case: its PLL pair has ζ = 0.033; a floor of 0.05 makes the PLL mode bind
    code, out, err = run_cli("check", WEAK, "--json")
    assert code == 0, err
    code, out, err = run_cli("check", WEAK, "--min-damping", "0.05", "--json")
    assert code == 1
    sc = json.loads(out)["scenarios"][0]
    assert sc["binding_states"][:2] == ["PV.pll_theta", "PV.pll_eps"]
    # the PLL pair of the reference (tests/test_gfl_anchor.py): −12.043 ± j367.27, ζ = 0.0328
    assert sc["critical"]["damping_ratio"] == pytest.approx(0.0328, abs=1e-4)
    assert json.loads(out)["gfls"][0]["name"] == "PV"
    code, out, _ = run_cli("check", WEAK, "--min-damping", "0.05")
    assert code == 1 and "dominant states PV.pll_theta, PV.pll_eps" in out


def test_sweep_of_the_gfl_fleet_power(tmp_path, run_cli):
    spec = _small(tmp_path)
    code, out, err = run_cli("sweep", spec, "--scale", "gfls.*.P", "--from", "0", "--to", "2", "--steps", "3",
                             "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["gfls"][1]["name"] == "PV2" and len(doc["points"]) == 3
    # the scaled set-points reach the model: the critical mode moves with the GFL power
    crit = [complex(p["critical"]["re"], p["critical"]["im"]) for p in doc["points"]]
    assert abs(crit[0] - crit[2]) > 1e-3 * abs(crit[1])
    code, out, err = run_cli("sweep", spec, "--param", "gfls.PV9.P", "--from", "0", "--to", "1", "--steps", "2")
    assert code == 2 and "PV9" in err and len(err.strip().splitlines()) == 1


def test_study_varies_gfl_fields_per_sample(tmp_path, run_cli):
    spec = _small(tmp_path, tolerances={"gfls.PV1.P": 0.5, "gfls.PV1.pll.ki": 0.3})
    code, out, err = run_cli("study", spec, "--samples", "6", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["gfls"][0]["name"] == "PV1"
    table = doc["table"]
    assert len(table) == 6
    # every sample went through the full model with its own GFL values: the abscissas differ
    keys = [k for k in table[0] if "abscissa" in k or "critical" in k]
    assert keys, table[0]
    values = {json.dumps(row[keys[0]]) for row in table}
    assert len(values) > 1
    code, out, err = run_cli("study", _small(tmp_path, tolerances={"gfls.PV1.nope": 0.1}), "--samples", "2")
    assert code == 2 and "tolerances.gfls.PV1.nope" in err


@pytest.mark.parametrize("command", ["min-Z", "max-droop"])
def test_design_with_the_gfl_fleet_present(tmp_path, run_cli, command):
    with_gfl = _small(tmp_path)
    written = tmp_path / f"designed-{command}.yaml"
    code, out, err = run_cli(command, with_gfl, "--json", "--write-spec", written)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["status"] == "solved" and [g["name"] for g in doc["gfls"]] == ["PV1", "PV2"]
    # the GFLs are in the design and the verification model: its states include the PLLs'
    assert doc["verification"]["eigenvalues"] is True
    # the written spec keeps the GFL fleet, and check of it (an independent run) meets the constraints
    data = yaml.safe_load(written.read_text())
    assert [g["name"] for g in data["gfls"]] == ["PV1", "PV2"]
    code, out, err = run_cli("check", written, "--json")
    assert code == 0, err
    # without the GFL fleet the design differs (the GFLs move the operating point and add their modes)
    bare = tmp_path / "bare.yaml"
    d = yaml.safe_load(with_gfl.read_text())
    d.pop("gfls")
    bare.write_text(yaml.safe_dump(d))
    code, out2, err = run_cli(command, bare, "--json")
    assert code == 0, err
    key = "Z" if command == "min-Z" else "m"
    a = [g[key] for g in doc["dgs"]]
    b = [g[key] for g in json.loads(out2)["dgs"]]
    # 1e-3 relative: far above the designs' own convergence (~1e-6), far below the measured ~10 % shift
    assert not np.allclose(a, b, rtol=1e-3)


def test_simulate_lists_the_gfl_units(run_cli):
    code, out, err = run_cli("simulate", WEAK, "--t-end", "0.1", "--event", "t=0.01 loads.pcc-load.R=800", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["gfls"][0]["name"] == "PV"


def test_report_has_a_gfl_units_sheet(tmp_path, run_cli):
    spec = _small(tmp_path)
    target = tmp_path / "out.csv"
    code, out, err = run_cli("analyze", spec, "--report", target)
    assert code == 0, err
    import pandas as pd

    units = pd.read_csv(target / "gfl_units.csv")
    assert list(units["GFL"]) == ["PV1", "PV2"]
    assert {"P (kW)", "Q (kvar)", "rating (kVA)", "PLL kp (rad/s per pu)", "PLL ki (rad/s^2 per pu)"} <= set(units)
    assert units["P (kW)"].tolist() == [0.3, 0.15]
    eq = pd.read_csv(target / "gfl_equilibrium.csv")
    assert set(eq["GFL"]) == {"PV1", "PV2"} and "w_pll (rad/s)" in eq


def test_study_batches_with_gfls_agree_with_check_of_the_sample(tmp_path):
    # droop tolerances only: the batched network path (compiled per sample, GFLs at their rest point)
    # serves the study; its worst sample re-analysed through the full model (build_model, as check)
    from lvmg_design.analysis import analyze
    from lvmg_design.spec import load_spec
    from lvmg_design.study import run_study, sample_spec

    spec = load_spec(_small(tmp_path, tolerances={"dgs.*.m": 0.3}))
    st = run_study(spec, 6, seed=1)
    assert not st.problem.per_sample
    k = st.worst
    crit = analyze(sample_spec(st.problem, st.factors[k])).scenarios[0].modal.critical
    # 1e-6 relative: the same equations at the same power flow, each solved by its own Newton to its own
    # stopping tolerance (measured 1e-7 apart on the decay rate)
    assert st.values["abscissa"][k, 0] == pytest.approx(crit.re, rel=1e-6)
    assert st.values["crit_im"][k, 0] == pytest.approx(abs(crit.im), rel=1e-6)


def test_cigre_lv_pv_example_binds_on_the_pv_plls():
    # docs/gfl_anchor.md: the CIGRE LV island with one battery and ten PV units; its least-damped
    # controller mode is the PV fleet's PLL mode (ζ ≈ 0.37), the battery's own modes are real
    from lvmg_design.analysis import analyze
    from lvmg_design.constraints import is_droop_state
    from lvmg_design.spec import load_spec

    spec = load_spec(ROOT / "problems" / "cigre_lv_pv.yaml")
    spec = spec.edited(lambda d: d.update(scenarios=[{"name": "light", "load_scale": 0.25}]))
    res = analyze(spec).scenarios[0]
    assert res.stable
    mode = min((m for m in res.modal.modes if m.participation), key=lambda m: m.damping_ratio
               if sum(v for k, v in m.participation.items() if is_droop_state(k)) > 0.5 else 2.0)
    pll = sum(v for k, v in mode.participation.items() if "pll_" in k)
    assert pll > 0.5 * sum(mode.participation.values())
    # the numbers recorded in the docs page (1e-3: the page rounds to four digits)
    assert mode.damping_ratio == pytest.approx(0.3741, abs=1e-3)
