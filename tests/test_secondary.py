"""Secondary frequency/voltage restoration (issue 22 step 3, docs/loads.md).

Checked against independent things: the primary model with the system set-points moved by the
corrections (a spec edit, not the offsets machinery), central finite differences of each model's
nonlinear right-hand side, and the time response (a load step returns to the set-point frequency,
which primary droop alone does not).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.models import build_model
from lvmg_design.spec import load_spec, parse_spec
from tests.conftest import central_jacobian, json_in_verify_model

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_test_microgrid.yaml"
DETAILED = ROOT / "problems" / "paper_detailed.yaml"
MODELS = ["simplified", "network-static", "network-dynamic", "detailed"]
CENTRAL = {"frequency": {"ki": 2.0}, "voltage": {"ki": 1.0}}


def _with(spec, secondary: dict | None, **dg_flags):
    d = spec.model_dump(by_alias=True, exclude_none=True)
    if secondary is not None:
        d["secondary"] = secondary
    for dg in d["dgs"]:
        if dg["name"] in dg_flags:
            dg["secondary"] = dg_flags[dg["name"]]
    return parse_spec(yaml.safe_dump(d))


def _base(model):
    return load_spec(DETAILED if model == "detailed" else PAPER)


@pytest.mark.parametrize("model", MODELS)
def test_centralised_equilibrium_is_the_primary_one_with_moved_set_points(model):
    spec = _base(model)
    sec = _with(spec, CENTRAL)
    sc = spec.scenarios[0]
    op = build_model(sec, model).operating_point(sc)
    info = op.extra["secondary"]
    # 1e-9: the loops' conditions are solved to 1e-12 relative
    assert op.w_e == pytest.approx(spec.system.w_s, rel=1e-9)
    assert float(np.mean(op.E)) == pytest.approx(spec.system.E_s, rel=1e-9)
    # every DG takes part, so the equilibrium is the primary one of the spec with both system
    # set-points moved by the corrections (a spec edit: independent of the per-unit offsets)
    moved = spec.replace("system.frequency_setpoint", spec.system.w_s + info["frequency_correction"]).replace(
        "system.voltage_setpoint", spec.system.E_s + info["voltage_correction"])
    ref = build_model(moved, model, "exact").operating_point(sc)
    # 1e-9: two Newton solutions (each to ~1e-12) of the same equilibrium
    np.testing.assert_allclose(op.P, ref.P, rtol=1e-9)
    np.testing.assert_allclose(op.E, ref.E, rtol=1e-9)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("secondary", [dict(CENTRAL, delay=0.05),
                                       dict(CENTRAL, scheme="averaging", delay=0.05, consensus=8.0)],
                         ids=["centralised", "averaging"])
def test_bordered_state_matrix_equals_central_differences_of_the_nonlinear_model(model, secondary):
    spec = _with(_base(model), secondary)
    mdl = build_model(spec, model)
    sc = spec.scenarios[0]
    sm = mdl.linearise(mdl.operating_point(sc))
    A = sm.A
    nl = mdl.nonlinear(sc)
    assert list(nl.states) == list(sm.states)
    fd = central_jacobian(nl)
    # 1e-6 of each row's scale, as the loads' test: truncation ~1e-12, round-off ~eps/h ~1e-10
    row = np.max(np.abs(A), axis=1, keepdims=True)
    assert np.max(np.abs(fd - A) / row) < 1e-6
    # the bordered A keeps the structural zero and nothing else at zero: the loops are stable here
    lam = np.linalg.eigvals(sm.A_r)
    assert np.max(lam.real) < 0


def test_averaging_restores_frequency_and_balances_the_voltage_errors():
    spec = load_spec(PAPER)
    sec = _with(spec, dict(CENTRAL, scheme="averaging", consensus=8.0))
    op = build_model(sec, "network-static").operating_point(spec.scenarios[0])
    U = np.array(op.extra["secondary"]["voltage_correction"])
    # 1e-9 relative (the loops' residual): the consensus terms cancel in the sum, so the voltage
    # errors sum to zero; with two units each error balances its consensus term
    assert op.w_e == pytest.approx(spec.system.w_s, rel=1e-9)
    err = spec.system.E_s - np.asarray(op.E)
    assert abs(err.sum()) < 1e-9 * spec.system.E_s
    assert 1.0 * err == pytest.approx(8.0 * (U - U[::-1]), rel=1e-6, abs=1e-9)


def test_a_dg_that_opts_out_keeps_its_set_points():
    spec = load_spec(PAPER)
    sec = _with(spec, CENTRAL, DG2=False)
    op = build_model(sec, "simplified").operating_point(spec.scenarios[0])
    assert op.extra["secondary"]["participating"] == ["DG1"]
    assert op.w_e == pytest.approx(spec.system.w_s, rel=1e-9)
    # DG1 alone holds its E at E_s; DG2's droop voltage follows its own unshifted set-point
    assert op.E[0] == pytest.approx(spec.system.E_s, rel=1e-9)
    assert op.E[1] == pytest.approx(spec.system.E_s - spec.dgs[1].n * op.Q[1], rel=1e-9)


@pytest.mark.parametrize("model", ["simplified", "network-dynamic"])
def test_a_load_step_returns_to_the_set_point_frequency(model):
    from lvmg_design.simulate import simulate

    spec = _with(load_spec(PAPER), {"frequency": {"ki": 5.0}, "voltage": {"ki": 2.0}, "delay": 0.02})
    res = simulate(spec, model=model, events=["t=0.1 load_scale=1.2"], t_end=2.5, dt=1e-2)
    doc = res.to_dict()
    assert res.status == "completed"
    drop = doc["frequency_nadir"]["drop"]
    final = [d["frequency"] for d in doc["final"]["dgs"]]
    # the step pulls the frequency down by m·ΔP (0.2 rad/s here); after 2.4 s of restoration
    # (slowest loop mode about -1.6 1/s: e^-3.8 of the excursion is left, under 3 %) every DG is
    # back within 3 % of that drop of the set-point
    assert drop > 0.1
    assert max(abs(w - spec.system.w_s) for w in final) < 0.03 * drop
    # primary droop alone stays far from the set-point (m·P below it, over 1 rad/s here)
    prim = simulate(load_spec(PAPER), model=model, events=["t=0.1 load_scale=1.2"], t_end=0.8, dt=5e-3)
    final_prim = [d["frequency"] for d in prim.to_dict()["final"]["dgs"]]
    assert spec.system.w_s - max(final_prim) > 5 * drop


def test_min_z_with_the_loops_present(tmp_path, run_cli):
    d = yaml.safe_load((ROOT / "problems" / "paper_min_z.yaml").read_text())
    d["secondary"] = {"frequency": {"ki": 20.0}, "voltage": {"ki": 10.0}, "delay": 0.01}
    d["design"]["verify_model"] = "simplified"
    path = tmp_path / "sec.yaml"
    path.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("min-Z", str(path), "--model", "simplified", "--json")
    doc = json.loads(out)
    # verify_model: simplified; a network-dynamic rejection makes it optimistic (issue 25): its own verdict
    assert json_in_verify_model(doc, code) in ("solved", "feasible"), err
    assert doc["verification"]["eigenvalues"]
    # independent check: the designed spec, analysed with the loops, meets the constraints
    spec = load_spec(path)
    for dg in doc["dgs"]:
        spec = spec.replace(f"dgs.{dg['name']}.coupling.Z", dg["Z"])
    from lvmg_design.analysis import analyze_scenario

    for sc in spec.scenarios:
        res = analyze_scenario(build_model(spec, "simplified"), sc, participation=False)
        crit = res.modal.critical.eigenvalue
        # the design retreats inside the boundary by at most 1e-3 of the damping floor
        assert res.modal.critical.damping_ratio >= 0.1 - 1e-3 and crit.real <= -5.0 * (1 - 1e-3)
        assert any(s.startswith("secondary.") for s in res.state_matrix.states)


def test_non_finite_gains_exit_2_naming_the_field(tmp_path, run_cli):
    d = yaml.safe_load(PAPER.read_text())
    for bad in (".nan", ".inf", "-1"):
        text = PAPER.read_text() + f"secondary:\n  frequency: {{ki: {bad}}}\n"
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        code, out, err = run_cli("analyze", str(path))
        assert code == 2 and "secondary.frequency.ki" in err and "Traceback" not in err
    assert d["name"]


def test_study_takes_the_loops(tmp_path, run_cli):
    d = yaml.safe_load(PAPER.read_text())
    d["secondary"] = CENTRAL
    d["tolerances"] = {"dgs.*.m": 0.1}
    path = tmp_path / "sec.yaml"
    path.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("study", str(path), "--samples", "4", "--json")
    # the per-sample path (tests/test_study_per_sample.py checks its verdicts against check)
    assert code in (0, 1) and "Traceback" not in err
    doc = json.loads(out)
    assert doc["samples"] == 4 and any("exact path" in n for n in doc["notes"])
