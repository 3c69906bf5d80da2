"""Loads with a voltage characteristic (issue 22, docs/loads.md): ZIP and exponential.

Checked against independent things: today's constant-impedance model (z = 1 is it, bit for bit),
the exponential type with np = nq = 2 (an impedance written another way), central finite
differences of each model's nonlinear right-hand side, the exact simplified network (network-static
with zero lines and load-bus powers is (A4)), the time-domain fit of a 2 % load step, and the loss of
the operating point bracketed by solving the scaled spec directly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.errors import InfeasibleOperatingPoint
from lvmg_design.models import build_model
from lvmg_design.models.network import NetworkModel
from lvmg_design.models.simplified import SimplifiedModel
from lvmg_design.spec import load_spec, parse_spec
from tests.conftest import central_jacobian

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_test_microgrid.yaml"
DETAILED = ROOT / "problems" / "paper_detailed.yaml"
MODELS = ["simplified", "network-static", "network-dynamic", "detailed"]


def _base(model: str):
    return load_spec(DETAILED if model == "detailed" else PAPER)


def _with_models(spec, models: list[dict | None]):
    d = spec.model_dump(by_alias=True, exclude_none=True)
    for ld, m in zip(d["loads"], models, strict=True):
        if m is None:
            ld.pop("model", None)
        else:
            ld["model"] = m
    return parse_spec(yaml.safe_dump(d))


ZIP = [{"z": 0.3, "i": 0.2, "p": 0.5}, {"z": 0.5, "p": 0.5}]


@pytest.mark.parametrize("model", MODELS)
def test_z_equal_one_is_todays_model(model):
    spec = _base(model)
    ref = build_model(spec, model)
    new_spec = _with_models(spec, [{"z": 1}, {"type": "zip", "z": 1.0, "i": 0, "p": 0}])
    new = build_model(new_spec, model)
    sc = spec.scenarios[0]
    op_r, op_n = ref.operating_point(sc), new.operating_point(sc)
    A_r, A_n = ref.linearise(op_r).A, new.linearise(op_n).A
    # 1e-12 relative (the brief's figure); the two build the same equations, so they agree exactly
    np.testing.assert_allclose(A_n, A_r, rtol=0, atol=1e-12 * np.max(np.abs(A_r)))
    np.testing.assert_allclose(op_n.P, op_r.P, rtol=1e-12)
    assert op_n.method == op_r.method and op_n.V_L == pytest.approx(op_r.V_L, rel=1e-12)


def test_exponential_two_is_an_impedance_in_the_simplified_model():
    spec = load_spec(PAPER)
    exp = _with_models(spec, [{"type": "exponential", "np": 2, "nq": 2}] * 2)
    sc = spec.scenarios[0]
    ref, new = SimplifiedModel(spec, "exact"), SimplifiedModel(exp, "exact")
    op_r, op_n = ref.operating_point(sc), new.operating_point(sc)
    # 1e-10: the same equilibrium written as P_n·u² instead of p·V²·G (two Newton solves to 1e-12)
    assert op_n.V_L == pytest.approx(op_r.V_L, rel=1e-10)
    A_r, A_n = ref.linearise(op_r).A, new.linearise(op_n).A
    np.testing.assert_allclose(A_n, A_r, rtol=0, atol=1e-9 * np.max(np.abs(A_r)))


@pytest.mark.parametrize("model", MODELS)
def test_state_matrix_equals_central_differences_of_the_nonlinear_model(model):
    spec = _with_models(_base(model), ZIP)
    mdl = build_model(spec, model)
    sc = spec.scenarios[0]
    A = mdl.linearise(mdl.operating_point(sc)).A
    nl = mdl.nonlinear(sc)
    x0 = nl.x0
    fd = central_jacobian(nl)
    # 1e-6 of each row's largest entry: central differences with a 1e-6 relative step carry a
    # truncation error ~1e-12 and a round-off ~eps/h ~ 1e-10 of the row scale; the rows span
    # decades (filters at 30 1/s, the load lag at 1000 1/s, shunts), so each at its own scale.
    # The simplified A is the hand-derived (24)-(30) with the load sensitivity in (27), the
    # nonlinear model solves the load bus by Newton: two independent routes.
    row = np.max(np.abs(A), axis=1, keepdims=True)
    assert np.max(np.abs(fd - A) / row) < 1e-6
    # and x0 is a rest point of the nonlinear model (1e-9 of each row's scale times the state size)
    scale = row.ravel() * np.maximum(1.0, np.abs(x0)).max()
    assert np.max(np.abs(nl.rhs(x0, nl.p0)) / scale) < 1e-9


def test_network_static_with_zero_lines_is_the_exact_simplified_network_with_zip_loads():
    spec = _with_models(load_spec(PAPER), ZIP).replace("lines.line12.R", 0.0).replace("lines.line12.X", 0.0)
    sc = spec.scenarios[0]
    ref = SimplifiedModel(spec, "exact")
    net = NetworkModel(spec, dynamic=False, power_at="node", reactance_at="w_n")
    op_s, op_n = ref.operating_point(sc), net.operating_point(sc)
    # 1e-9: two Newton solutions of the same physics written twice (common-bus power balance with
    # the load's P(V), Q(V) against KCL with current injections), each to ~1e-12 residual
    np.testing.assert_allclose(op_n.P, op_s.P, rtol=1e-9)
    np.testing.assert_allclose(op_n.Q, op_s.Q, rtol=1e-9)
    assert op_n.V_L == pytest.approx(op_s.V_L, rel=1e-9)
    assert op_n.P_L == pytest.approx(op_s.P_L, rel=1e-9)
    lam_s = np.linalg.eigvals(ref.linearise(op_s).A_r)
    lam_n = np.linalg.eigvals(net.linearise(op_n).A_r)
    # 1e-8: the AD Jacobian with Kron reduction against the hand-derived (24)-(30) with (27)'s sensitivity
    for a, b in ((lam_n, lam_s), (lam_s, lam_n)):
        assert max(float(np.min(np.abs(b - x)) / abs(x)) for x in a) < 1e-8


def test_constant_power_share_moves_the_equilibrium_the_way_physics_says():
    # the paper microgrid sits above nominal voltage (130.4 V > 130 V): a constant-power load then
    # draws less than the impedance it replaces, so the generated power falls with the p share
    spec = load_spec(PAPER)
    P = []
    for p in (0.0, 0.5, 1.0):
        sp = spec.replace("loads.*.model.p", p)
        op = build_model(sp, "network-static").operating_point(sp.scenarios[0])
        P.append(float(np.sum(op.P)))
        assert op.V_L > spec.system.nominal_voltage
    assert P[0] > P[1] > P[2]


@pytest.mark.parametrize("model", MODELS)
def test_a_two_percent_load_step_fits_the_critical_mode(model):
    from lvmg_design.simulate import FIT_TOLERANCE, simulate

    spec = _with_models(_base(model), ZIP)
    res = simulate(spec, model=model, events=["t=0.1 load_scale=1.02"], t_end=0.8, dt=2e-3)
    agreement = res.agreement()
    assert res.status == "completed" and agreement is not None
    # the brief's 2 % (simulate's own FIT_TOLERANCE): the matrix pencil of the response against the
    # critical eigenvalue after the step
    assert agreement["relative_error"] < FIT_TOLERANCE == 0.02


def _collapse_spec(tmp_path) -> Path:
    d = yaml.safe_load(PAPER.read_text())
    for ld in d["loads"]:
        ld["model"] = {"p": 1.0}
    d["loads"][0].update(R=47 * 0.03, X=56.5 * 0.03)        # about 30 times the paper's load
    d["loads"][1].update(R=47 * 0.03)
    path = tmp_path / "collapse.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


@pytest.mark.parametrize("model", ["simplified", "network-static"])
def test_a_constant_power_share_that_destroys_the_operating_point_exits_1_naming_the_node(tmp_path, run_cli, model):
    path = _collapse_spec(tmp_path)
    code, out, err = run_cli("analyze", str(path), "--model", model)
    assert code == 1 and "Traceback" not in err
    node = "load bus" if model == "simplified" else "bus2"
    assert f"node {node!r}" in err and " V " in err
    # the reported load factor brackets the loss of the operating point (1 % either side): solved
    # directly on the scaled spec, without the search that found it
    spec = load_spec(path)
    try:
        build_model(spec, model).operating_point(spec.scenarios[0])
    except InfeasibleOperatingPoint as exc:
        f = exc.load_factor
    from lvmg_design.spec import Scenario

    mdl = build_model(spec, model, "exact")
    mdl.operating_point(Scenario(name="below", load_scale=0.99 * f))
    with pytest.raises(InfeasibleOperatingPoint):
        build_model(spec, model, "exact").operating_point(Scenario(name="above", load_scale=1.01 * f))
    # check: the lost operating point is a failed check (exit 1), not a pass
    code, out, err = run_cli("check", str(path), "--model", model)
    assert code == 1 and "PASS" not in out


def test_simplified_auto_says_it_used_the_exact_equilibrium(tmp_path, run_cli):
    spec = _with_models(load_spec(PAPER), ZIP)
    path = tmp_path / "zip.yaml"
    path.write_text(yaml.safe_dump(spec.model_dump(by_alias=True, exclude_none=True)))
    code, out, _ = run_cli("analyze", str(path), "--json")
    doc = json.loads(out)
    assert code == 0 and doc["equilibrium_method"] == "exact"
    assert any("(15)/(19)" in w for s in doc["scenarios"] for w in s.get("warnings", [])) or any(
        "(15)/(19)" in w for w in doc.get("warnings", []))


def test_model_paths_keep_the_shares_summing_to_one():
    spec = load_spec(PAPER)
    sp = spec.replace("loads.load1.model.p", 0.4)
    assert (sp.loads[0].model.z, sp.loads[0].model.p) == (pytest.approx(0.6), 0.4) and sp.loads[1].model is None
    sp = sp.replace("loads.load1.model.i", 0.1)
    assert sp.loads[0].model.z == pytest.approx(0.5) and sp.loads[0].model.p == 0.4
    assert spec.get("loads.*.model.p") == [0.0, 0.0]


def test_sweep_over_the_constant_power_share(run_cli):
    code, out, err = run_cli("sweep", str(PAPER), "--param", "loads.*.model.p", "--from", "0", "--to", "1",
                             "--steps", "3", "--model", "network-static", "--json")
    assert code == 0, err
    pts = json.loads(out)["points"]
    assert [p["value"] for p in pts] == pytest.approx([0.0, 0.5, 1.0])
    assert all(p["stable"] for p in pts)


def test_min_z_with_constant_power_loads_is_verified(tmp_path, run_cli):
    spec = _with_models(load_spec(PAPER), [{"p": 0.5, "z": 0.5}] * 2)
    d = spec.model_dump(by_alias=True, exclude_none=True)
    d["constraints"] = {"min_damping_ratio": 0.1}
    path = tmp_path / "zip.yaml"
    path.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("min-Z", str(path), "--json")
    doc = json.loads(out)
    assert code == 0, err
    assert doc["status"] in ("solved", "feasible") and doc["verification"]["eigenvalues"]
    # independent check: analyze the designed spec; its least damped mode meets 0.1 (the verifier's
    # model, network-dynamic, the default verify_model), within the 1e-3 the design retreats by
    designed = spec
    for dg in doc["dgs"]:
        designed = designed.replace(f"dgs.{dg['name']}.coupling.Z", dg["Z"])
    mdl = build_model(designed, doc["verification"]["model"])
    from lvmg_design.analysis import analyze_scenario

    res = analyze_scenario(mdl, designed.scenarios[0], participation=False)
    assert res.modal.critical.damping_ratio >= 0.1 - 1e-3


def test_study_takes_voltage_dependent_loads(tmp_path, run_cli):
    spec = _with_models(load_spec(PAPER), ZIP)
    d = spec.model_dump(by_alias=True, exclude_none=True)
    d["tolerances"] = {"dgs.*.m": 0.1}
    path = tmp_path / "zip.yaml"
    path.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("study", str(path), "--samples", "4", "--json")
    # the per-sample path (tests/test_study_per_sample.py checks its verdicts against check)
    assert code in (0, 1) and "Traceback" not in err
    doc = json.loads(out)
    assert doc["samples"] == 4 and any("per-sample" in n or "exact path" in n for n in doc["notes"])


def test_pandapower_shares_are_mapped():
    pd = pytest.importorskip("pandas")
    from lvmg_design.importers.pandapower import DGPlacement, spec_from_pandapower

    class Net:
        f_hz = 50.0
        bus = pd.DataFrame({"name": ["A", "B"], "vn_kv": [0.4, 0.4], "in_service": [True, True]})
        line = pd.DataFrame({"from_bus": [0], "to_bus": [1], "length_km": [0.1], "r_ohm_per_km": [0.2],
                             "x_ohm_per_km": [0.08], "c_nf_per_km": [0.0], "parallel": [1], "in_service": [True],
                             "name": ["A-B"]})
        load = pd.DataFrame({"name": ["l1", "l2"], "bus": [1, 1], "p_mw": [0.01, 0.005], "q_mvar": [0.002, 0.0],
                             "scaling": [1.0, 1.0], "in_service": [True, True],
                             "const_z_percent": [30.0, 0.0], "const_i_percent": [20.0, 0.0]})

    data, notes = spec_from_pandapower(Net(), [DGPlacement("A", 30e3)], loads="net")
    spec = parse_spec(yaml.safe_dump(data))
    m1, m2 = (ld.model for ld in spec.loads)
    assert (m1.z, m1.i, m1.p) == (pytest.approx(0.3), pytest.approx(0.2), pytest.approx(0.5))
    assert (m2.z, m2.i, m2.p) == (0.0, 0.0, 1.0)           # pandapower's default load: constant power
    assert any("constant power" in n for n in notes)
    data, _ = spec_from_pandapower(Net(), [DGPlacement("A", 30e3)])
    assert all("model" not in ld for ld in data["loads"])  # the default keeps constant impedance
    assert math.isfinite(parse_spec(yaml.safe_dump(data)).loads[0].P)


@pytest.mark.parametrize("model", ["simplified", "network-static"])
@pytest.mark.parametrize("theta_deg,pf_deg", [(80.0, 0.0), (60.0, 25.0)])
def test_loadability_limit_of_a_constant_power_load_is_the_textbook_one(model, theta_deg, pf_deg):
    """Kundur (1994), Power System Stability and Control, §14.2, Fig. 14.3: a constant-power load fed
    from a stiff source E through Z∠θ at power-factor angle φ can draw at most
    ``P_max = p·E²·cos φ/(4·Z·cos²((θ − φ)/2))``, where its voltage is ``E/(2·cos((θ − φ)/2))``."""
    E, Z = 130.0, 1.0
    th, phi = math.radians(theta_deg), math.radians(pf_deg)
    p = 1.5
    P_max = p * E**2 * math.cos(phi) / (4 * Z * math.cos((th - phi) / 2) ** 2)
    V_nose = E / (2 * math.cos((th - phi) / 2))
    P = 1.2 * P_max
    data = {"name": "kundur", "system": {"phases": 3, "nominal_voltage": E, "nominal_frequency": 377,
                                         "voltage_setpoint": E, "frequency_setpoint": 377,
                                         "power_filter_cutoff": 31.4},
            # droops 1e-9: a stiff source (E and w within 1e-5 of their set-points at P_max)
            "dgs": [{"name": "G", "m": 1e-9, "n": 1e-9, "coupling": {"Z": Z, "theta": th}}],
            "loads": [{"name": "L", "P": P, "Q": P * math.tan(phi), "model": {"p": 1}}],
            "analysis": {"equilibrium": "exact"}}
    spec = parse_spec(yaml.safe_dump(data))
    with pytest.raises(InfeasibleOperatingPoint) as info:
        build_model(spec, model).operating_point(spec.scenarios[0])
    # 2e-4: the search bisects the load factor to 1e-4 relative
    assert info.value.load_factor * P == pytest.approx(P_max, rel=2e-4)
    # 2 %: at the nose V(P) has a square-root branch point, so a 1e-4 miss in P is ~1 % in V
    assert info.value.voltage == pytest.approx(V_nose, rel=0.02)
