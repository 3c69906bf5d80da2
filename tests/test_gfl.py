"""Grid-following (PLL) units in the models (docs/gfl.md, lvmg_design.models.gfl)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from lvmg_design.models import build_model
from lvmg_design.spec import Spec
from tests.conftest import central_jacobian

NETWORK = ("network-static", "network-dynamic")

BASE = {
    "name": "gfl-test",
    "system": {"nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
               "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
    "dgs": [{"name": "DG1", "node": "bus1", "m": 0.005, "n": 0.01, "coupling": {"R": 0.11, "L": 0.77e-3}},
            {"name": "DG2", "node": "bus2", "m": 0.0025, "n": 0.005, "coupling": {"R": 0.19, "L": 1.57e-3}}],
    "gfls": [{"name": "PV1", "node": "bus2", "P": 300, "Q": 40},
             {"name": "PV2", "node": "bus1", "P": 150, "Q": -20, "pll": "srf-20hz",
              "support": {"m": 0.01, "n": 0.05}}],
    "loads": [{"name": "load1", "node": "bus1", "R": 47, "X": 56.5}, {"name": "load2", "node": "bus2", "R": 47}],
    "lines": [{"name": "line12", "from": "bus1", "to": "bus2", "R": 0.0815, "X": 0.068}],
}


def spec_of(data=None, **changes) -> Spec:
    data = copy.deepcopy(data or BASE)
    data.update(changes)
    return Spec.from_mapping(data)


def detailed_spec(**gfl):
    data = copy.deepcopy(BASE)
    for d in data["dgs"]:
        d["inner"] = "pogaku2007"
    for g in data["gfls"]:
        g.update(gfl)
    return Spec.from_mapping(data)


@pytest.mark.parametrize("model", [*NETWORK, "detailed"])
def test_state_matrix_equals_central_differences_of_the_nonlinear_model(model):
    spec = detailed_spec() if model == "detailed" else spec_of()
    mdl = build_model(spec, model)
    sc = spec.scenarios[0]
    sm = mdl.linearise(mdl.operating_point(sc))
    nl = mdl.nonlinear(sc)
    assert list(nl.states) == list(sm.states)
    assert {"PV1.pll_theta", "PV1.pll_eps", "PV1.V_m", "PV2.pll_theta"} <= set(sm.states)
    if model == "detailed":
        assert {"PV1.id", "PV1.iq", "PV1.gamma_d", "PV2.gamma_q"} <= set(sm.states)
    fd = central_jacobian(nl)
    # 1e-6 of each row's largest entry: the central differences' truncation (~1e-12) and round-off
    # (~eps/h ~ 1e-10) of the row scale; the rows span decades (droop filters at 30 1/s, the GFL
    # voltage filter at 500 1/s, inductor currents, shunts), so each at its own scale
    row = np.max(np.abs(sm.A), axis=1, keepdims=True)
    assert np.max(np.abs(fd - sm.A) / row) < 1e-6
    # x0 is a rest point of the nonlinear model: 1e-9 of each row's scale times the largest state
    scale = row.ravel() * np.maximum(1.0, np.abs(nl.x0)).max()
    assert np.max(np.abs(nl.rhs(nl.x0, nl.p0)) / scale) < 1e-9


@pytest.mark.parametrize("model", NETWORK)
def test_gfl_power_reduces_what_the_droop_units_share(model):
    spec = spec_of()
    op = build_model(spec, model).operating_point(spec.scenarios[0])
    rows = {g["name"]: g for g in op.extra["gfls"]}
    # PV1 has no support: it delivers its set-point exactly (the power flow's residual is ~1e-11)
    assert rows["PV1"]["P"] == pytest.approx(300, rel=1e-9) and rows["PV1"]["count"] == 1
    assert rows["PV1"]["Q"] == pytest.approx(40, rel=1e-9)
    # PV2's support droop: P_ref = P + (w_n - w_e)/m, Q_ref = Q + (V_n - V)/n at the power flow's w_e, V
    assert rows["PV2"]["P"] == pytest.approx(150 + (377 - op.w_e) / 0.01, rel=1e-9)
    assert rows["PV2"]["Q"] == pytest.approx(-20 + (130 - rows["PV2"]["V"]) / 0.05, rel=1e-9)
    # power balance: the droop units (measured at their terminals, so with their coupling losses) and
    # the GFLs (at their nodes) supply the loads, the shunts and the losses
    losses = op.extra["losses"]["P_couplings"] + op.extra["losses"]["P_lines"]
    shunt = sum(s["P"] for s in op.extra["shunts"])
    P_gfl = rows["PV1"]["P"] + rows["PV2"]["P"]
    # 1e-8 relative: Newton's residual (1e-11 of the current scale) summed over a few branches
    assert float(np.sum(op.P)) + P_gfl == pytest.approx(op.P_L + shunt + losses, rel=1e-8)
    # and the droop units share less by about what the GFLs deliver (10 %: the impedance loads
    # draw with the square of a voltage that moves by a few tenths of a percent)
    ref = build_model(spec_of(gfls=[]), model).operating_point(spec.scenarios[0])
    assert abs((np.sum(ref.P) - np.sum(op.P)) - P_gfl) < 0.1 * abs(P_gfl)


def _critical_droop_mode(spec, model):
    from lvmg_design.constraints import is_droop_state

    mdl = build_model(spec, model)
    res = mdl.modal(mdl.linearise(mdl.operating_point(spec.scenarios[0])))
    modes = [m for m in res.modes if m.participation and
             sum(v for k, v in m.participation.items() if is_droop_state(k) and not k.endswith("pll_theta")
                 and not k.endswith("pll_eps")) > 0.5 * sum(m.participation.values())]
    lam = max((complex(m.eigenvalue) for m in modes), key=lambda z: z.real)
    return lam


@pytest.mark.parametrize("model", NETWORK)
def test_fast_gfl_converges_to_a_constant_power_injection(model):
    # reference: load2 a constant-power load drawing 900 W, 200 var, with a GFL of 300 W, 60 var at the
    # same node, against load2 drawing 600 W, 140 var and no GFL; the load's voltage lag (tau = 2 ms)
    # and the GFL's voltage filter (500 rad/s) are the same, the PLL is made very fast
    tau = 0.002
    data = copy.deepcopy(BASE)
    data["loads"][1] = {"name": "load2", "node": "bus2", "P": 900, "Q": 200,
                        "model": {"z": 0, "i": 0, "p": 1, "tau": tau}}
    wn = 2 * np.pi * 400           # PLL natural frequency, rad/s: far above the droop modes (~80 rad/s)
    data["gfls"] = [{"name": "PV1", "node": "bus2", "P": 300, "Q": 60, "voltage_filter_cutoff": 1 / tau,
                     "pll": {"kp": 2 * 0.7 * wn, "ki": wn**2}}]
    ref = copy.deepcopy(data)
    ref["gfls"] = []
    ref["loads"][1] = dict(data["loads"][1], P=600, Q=140)
    lam_g = _critical_droop_mode(Spec.from_mapping(data), model)
    lam_r = _critical_droop_mode(Spec.from_mapping(ref), model)
    # the acceptance bound is 0.5 %; measured 1.3e-5 (network-static) and 1.0e-5 (network-dynamic)
    # at this PLL speed (6e-5 and 7e-5 at 20 Hz: the PLL's finite speed, the GFL current following the
    # node angle through it while the load's is in phase with v at once), so a tenth of the bound
    assert abs(lam_g - lam_r) < 5e-4 * abs(lam_r)


def test_gfl_alone_in_an_island_exits_1(tmp_path, run_cli):
    import yaml

    data = copy.deepcopy(BASE)
    data["dgs"] = []
    path = tmp_path / "alone.yaml"
    path.write_text(yaml.safe_dump(data))
    for command in ("analyze", "check"):
        for model in ("simplified", *NETWORK):
            code, out, err = run_cli(command, path, "--model", model)
            assert code == 1, (command, model, err)
            assert "no grid-forming unit" in err and "PV1" in err
    for argv in (["min-Z"], ["max-droop"], ["simulate", "--t-end", "0.1"], ["study", "--samples", "2"],
                 ["sweep", "--param", "gfls.PV1.P", "--from", "100", "--to", "200", "--steps", "2"]):
        code, out, err = run_cli(argv[0], path, *argv[1:], "--model", "network-static")
        assert code == 1 and "no grid-forming unit" in err, (argv, err)


@pytest.mark.parametrize("path,value,field", [
    (("gfls", 0, "pll", "ki"), 0, "gfls[0].pll.ki"),
    (("gfls", 0, "pll", "kp"), -1, "gfls[0].pll.kp"),
    (("gfls", 1, "pll"), "fastest", "gfls[1].pll"),
    (("gfls", 0, "pll", "typo"), 1.0, "gfls[0].pll.typo"),
    (("gfls", 0, "P"), "3 kg", "gfls[0].P"),
    (("gfls", 0, "rating"), 100, "gfls[0].P"),
    (("gfls", 1, "support", "m"), 0, "gfls[1].support.m"),
    (("gfls", 0, "name"), "DG1", "gfls[0].name"),
    (("gfls", 0, "node"), None, "gfls[0].node"),
    (("gfls", 0, "count"), 0, "gfls[0].count"),
    (("gfls", 0, "current", "kp"), 0, "gfls[0].current.kp"),
])
def test_bad_gfl_fields_exit_2_naming_the_field(path, value, field, tmp_path, run_cli):
    import yaml

    data = copy.deepcopy(BASE)
    target = data
    for p in path[:-1]:
        target = target[p] if isinstance(p, int) else target.setdefault(p, {})
    target[path[-1]] = value
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump(data))
    code, out, err = run_cli("analyze", spec, "--model", "network-static")
    assert code == 2 and field in err and len(err.strip().splitlines()) == 1 and not out


def _class_spec():
    data = copy.deepcopy(BASE)
    data["gfls"][0].update(count=4, P=60)       # a class of four PV units, one with support and a DG class
    data["gfls"][1]["count"] = 3
    data["dgs"][1]["count"] = 2
    return Spec.from_mapping(data)


@pytest.mark.parametrize("model", NETWORK)
def test_gfl_classes_have_the_expanded_fleets_eigenvalues(model):
    from lvmg_design.models.network import NetworkModel
    from lvmg_design.models.network_fleet import NetworkFleetModel

    spec = _class_spec()
    sc = spec.scenarios[0]
    fleet = build_model(spec, model)
    assert isinstance(fleet, NetworkFleetModel)
    res = fleet.modal(fleet.linearise(fleet.operating_point(sc)))
    assert any(m.multiplicity == 3 and any(k.startswith("PV1.pll") for k in m.participation)
               for m in res.eigenvalues)                 # PV1's differential PLL modes, multiplicity count - 1
    lam = np.concatenate([[complex(m.eigenvalue)] * m.multiplicity for m in res.eigenvalues if not m.structural])
    expanded = NetworkModel(spec, dynamic=model == "network-dynamic")
    le = np.linalg.eigvals(expanded.linearise(expanded.operating_point(sc)).A_r)
    assert lam.size == le.size

    def distance(a, b):
        return max(np.min(np.abs(b - z)) / max(1.0, abs(z)) for z in a)

    # as tests/test_network_fleet.py: network-static is well conditioned (measured 5e-15 relative);
    # network-dynamic's expanded matrix is stiff (shunt modes near -1e10) and LAPACK's repeated
    # eigenvalues of it are accurate to ~1e-8 relative here (measured 4.9e-8)
    tol = 1e-10 if model == "network-static" else 1e-5
    assert distance(lam, le) <= tol and distance(le, lam) <= tol
    # the operating point per unit of each class equals the expanded fleet's units
    rows = {g["name"]: g for g in fleet.operating_point(sc).extra["gfls"]}
    rows_e = {g["name"]: g for g in expanded.operating_point(sc).extra["gfls"]}
    # two Newton solutions of the same power flow to 1e-11 (scaled residual)
    assert rows["PV2"]["P"] == pytest.approx(rows_e["PV2#1"]["P"], rel=1e-9) and rows["PV2"]["count"] == 3


def test_detailed_with_stiff_inner_loops_tends_to_network_dynamic():
    # every inner loop stiffened by the same factor (the droop units' voltage and current loops by
    # lvmg_design.models.detailed.stiffened, the GFL current loops by their gains): the PLL modes of
    # detailed converge to network-dynamic's, whose GFL is the ideal current source (G6)
    from lvmg_design.models.detailed import stiffened

    def pll_modes(spec, model):
        mdl = build_model(spec, model)
        res = mdl.modal(mdl.linearise(mdl.operating_point(spec.scenarios[0])))
        out = [complex(m.eigenvalue) for m in res.modes
               if sum(v for k, v in m.participation.items() if ".pll_" in k) > 0.5 * sum(m.participation.values())]
        return np.array(sorted(out, key=lambda z: (z.real, z.imag)))

    ideal = pll_modes(spec_of(), "network-dynamic")
    errors = []
    for factor in (1.0, 10.0):
        spec = stiffened(detailed_spec(current={"kp": 10.5 * factor, "ki": 16000.0 * factor}), factor)
        lam = pll_modes(spec, "detailed")
        assert lam.size == ideal.size
        errors.append(float(np.max(np.abs(lam - ideal) / np.abs(ideal))))
    # the inner loops' own bandwidths (~1000-6000 1/s at the default gains) are 20-100 x the PLL modes':
    # the distance falls about as 1/factor (measured 1.0e-3 at x1, 1.4e-4 at x10, 1.4e-5 at x100), so
    # 10 x stiffer must be below a quarter of it and below 1e-3
    assert errors[1] < 0.25 * errors[0] and errors[1] < 1e-3, errors


@pytest.mark.parametrize("model", [*NETWORK, "detailed"])
def test_study_batch_evaluates_gfl_specs_as_the_full_model(model):
    from lvmg_design.models.network_batch import INNER_PARAMS, DetailedBatch, NetworkBatch

    spec = detailed_spec() if model == "detailed" else spec_of()
    batch = DetailedBatch(spec) if model == "detailed" else NetworkBatch(spec, model)
    net = batch.scenarios[0].net
    p = np.concatenate([net.R_c, net.L_c, net.m, net.n, [b.R for b in net.branches], [b.L for b in net.branches]])
    if model == "detailed":
        p = np.concatenate([p, *[batch.inner_nominal[k] for k in INNER_PARAMS]])
    res = batch.evaluate(0, p)
    full = batch.evaluate_spec(spec, 0)
    lam, ref = np.sort_complex(res["lam"]), np.sort_complex(full["lam"])
    # the same equations compiled twice (parameters symbolic in the batch), each eigenvalue relative to
    # max(1, |λ|): measured 2e-15 (static), 0 (dynamic), 1.5e-8 (detailed, whose stiff A (shunt modes near
    # -2e10) LAPACK resolves to ~eps·‖A‖ times the conditioning of the inner-loop modes); 1e-6 leaves room
    assert np.max(np.abs(lam - ref) / np.maximum(1.0, np.abs(ref))) < 1e-6
    assert res["droop"].sum() == full["droop"].sum()      # the PLL states count as droop (control) states


def test_simplified_takes_a_gfl_as_a_constant_power_injection():
    # reference: the same microgrid whose constant-power load at bus2 draws the GFL's set-point less
    data = copy.deepcopy(BASE)
    data["gfls"] = [{"name": "PV1", "node": "bus2", "P": 300, "Q": 50}]
    data["loads"].append({"name": "cp", "node": "bus2", "P": 800, "Q": 150, "model": {"z": 0, "i": 0, "p": 1}})
    ref = copy.deepcopy(data)
    ref["gfls"] = []
    ref["loads"][-1].update(P=500, Q=100)
    sc = Spec.from_mapping(data).scenarios[0]
    results = []
    for d in (data, ref):
        mdl = build_model(Spec.from_mapping(d), "simplified")
        op = mdl.operating_point(sc)
        results.append((op, np.sort_complex(np.linalg.eigvals(mdl.linearise(op).A_r))))
    (op_g, lam_g), (op_r, lam_r) = results
    # the same equations (a constant-power part of -300 W, -50 var at the common bus): two Newton solves
    # to 1e-12, so 1e-9 relative
    np.testing.assert_allclose(op_g.P, op_r.P, rtol=1e-9)
    np.testing.assert_allclose(lam_g, lam_r, rtol=1e-9)
    # P_L is the loads' own power (the GFL's injection is reported apart) and the output says how
    assert op_g.P_L == pytest.approx(op_r.P_L + 300, rel=1e-9)
    assert op_g.extra["gfls"][0]["P"] == 300
    assert any("constant P/Q injections" in w for w in op_g.warnings)


def test_simplified_refuses_a_gfl_support_droop(tmp_path, run_cli):
    import yaml

    path = tmp_path / "support.yaml"
    path.write_text(yaml.safe_dump(BASE))                # PV2 has a support droop
    code, out, err = run_cli("analyze", path, "--model", "simplified")
    assert code == 2 and "gfls[1].support" in err and "network-static" in err and not out
    code, out, err = run_cli("analyze", path, "--model", "network-static", "--json")
    assert code == 0
    import json

    rows = json.loads(out)["scenarios"][0]["equilibrium"]["gfls"]
    assert [r["name"] for r in rows] == ["PV1", "PV2"]


@pytest.mark.parametrize("model", [*NETWORK, "detailed"])
def test_the_state_budget_counts_the_gfl_states(model):
    from lvmg_design.limits import estimate_states

    spec = detailed_spec() if model == "detailed" else spec_of()
    mdl = build_model(spec, model)
    states = len(mdl.linearise(mdl.operating_point(spec.scenarios[0])).states)
    # the estimate counts 2 current states per line and load; here one load (47 ohm) is resistive and has
    # none, so the estimate is the model's states or 2 above them, never below
    assert states <= estimate_states(spec, model) <= states + 2


@pytest.mark.parametrize("model", [*NETWORK, "detailed"])
@pytest.mark.parametrize("preset", ["psid", "srf-20hz"])
def test_an_idle_gfl_has_the_textbook_pll_poles(model, preset):
    # a unit at P = Q = 0 injects no current whatever its PLL does, so its PLL is driven by the network but
    # does not feed back: the state matrix is block triangular and the PLL's poles are exactly the roots of
    # s² + kp·a·s + ki·a (a = |v|/V_n at its node; the SRF-PLL's linearisation, Kaura & Blasko 1997), the
    # voltage filter's -w_v: an analytic reference independent of the model's AD
    from lvmg_design.spec import PLL_PRESETS

    data = copy.deepcopy(BASE)
    if model == "detailed":
        for d in data["dgs"]:
            d["inner"] = "pogaku2007"
    data["gfls"] = [{"name": "PV1", "node": "bus2", "P": 0, "Q": 0, "pll": preset}]
    spec = Spec.from_mapping(data)
    mdl = build_model(spec, model)
    op = mdl.operating_point(spec.scenarios[0])
    lam = np.linalg.eigvals(mdl.linearise(op).A_r)
    a = op.extra["gfls"][0]["V"] / 130.0
    kp, ki = PLL_PRESETS[preset]["kp"], PLL_PRESETS[preset]["ki"]
    for root in [*np.roots([1.0, kp * a, ki * a]), -500.0]:
        # 1e-9 relative: LAPACK on matrices of norm up to ~1e10 (the shunt) resolves these well-separated
        # simple eigenvalues to ~1e-12 relative here; the reference is exact
        assert np.min(np.abs(lam - root)) < 1e-9 * abs(root)


@pytest.mark.parametrize("model", NETWORK)
def test_class_study_batch_evaluates_gfl_classes_as_the_full_model(model):
    from lvmg_design.models.network_fleet_batch import ClassNetworkBatch

    spec = _class_spec()
    batch = ClassNetworkBatch(spec, model)
    net = batch.scenarios[0].net
    p = np.concatenate([net.R_c, net.L_c, net.m, net.n, [b.R for b in net.branches], [b.L for b in net.branches]])
    res, full = batch.evaluate(0, p), batch.evaluate_spec(spec, 0)
    lam, ref = np.sort_complex(res["lam"]), np.sort_complex(full["lam"])
    # every eigenvalue of the expanded fleet, the differential ones (PV1's PLL and filter three times,
    # PV2's twice, DG2's once) counted with their multiplicity
    from lvmg_design.models.network import NetworkModel

    expanded = NetworkModel(spec, dynamic=model == "network-dynamic")
    n_expanded = expanded.linearise(expanded.operating_point(spec.scenarios[0])).A_r.shape[0]
    assert lam.size == ref.size == n_expanded
    # the same class equations compiled twice: measured ≤ 1e-15 relative (to max(1, |λ|)); 1e-9 leaves room
    assert np.max(np.abs(lam - ref) / np.maximum(1.0, np.abs(ref))) < 1e-9
