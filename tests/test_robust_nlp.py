"""The per-DG robust NLP (issue 15 point 1): worst points of the box as parameter scenarios of one NLP.

Simplified model (``verify_model: simplified``) on the two-DG paper microgrid, so the module stays a
few seconds; the network models run the same code (the study evaluator checks every scenario).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from lvmg_design.certify import worst_margin
from lvmg_design.design import min_z
from lvmg_design.design.robust import make_box
from lvmg_design.errors import SolverFailure
from lvmg_design.spec import parse_spec
from tests.conftest import in_verify_model, json_in_verify_model

SPEC = """
name: robust-nlp-test
system: {phases: 3, nominal_voltage: 130, nominal_frequency: 377, voltage_setpoint: 132,
         frequency_setpoint: 380, power_filter_cutoff: 31.85}
dgs:
  - {name: DG1, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77 mH}}
  - {name: DG2, m: 0.0025, n: 0.005, coupling: {R: 0.19, L: 1.57 mH}}
loads:
  - {name: load1, R: 47, X: 56.5}
  - {name: load2, R: 47}
scenarios:
  - {name: light, load_scale: 0.5}
  - {name: full, load_scale: 1.0}
constraints: {min_decay_rate: 10.0, min_damping_ratio: 0.15}
design: {robust: true, verify_model: simplified, certificate_samples: 2000}
"""
W_N = 377.0


def spec_with(tolerances: str):
    return parse_spec(SPEC + f"tolerances: {tolerances}\n")


def at(spec, factors: dict):
    for p, f in factors.items():
        spec = spec.scale(p, f)
    return spec


def sum_z(res) -> float:
    return float(sum(d["Z"] for d in res.dgs if d["varied"]))


def test_nlp_matches_brute_force_over_the_two_couplings():
    # One tolerance, on a designed field: DG2's coupling ±20 % (a fixed multiplier on its decision
    # variable in each scenario). Brute force, independent of the NLP (CasADi) and of its start: for
    # each Z1 the smallest Z2 meeting the constraints at 9 points of the box (brentq on the study's
    # numpy evaluator), minimised over Z1 (bounded Brent), with Z2 on its lower bound 0.01 ohm.
    sp = spec_with("{dgs.DG2.coupling.Z: 0.2}")
    res = min_z(sp, sdp=False)
    rb = res.robust
    assert in_verify_model(res) == "solved" and rb["design"] == "nlp" and rb["robust"]
    assert rb["certificate"]["probability"] == 1.0
    lo = sp.design.min_Z.bounds.Z[0]
    u = np.linspace(-1, 1, 9)[:, None]
    z0 = [abs(d.coupling.impedance(W_N)) for d in sp.dgs]

    def margin(z1: float, z2: float) -> float:
        d = sp.scale("dgs.DG1.coupling.Z", z1 / z0[0]).scale("dgs.DG2.coupling.Z", z2 / z0[1])
        return float(np.min(make_box(d, "min-Z", "simplified", "analytic").margins(u, 1.0)))

    def z2_of(z1: float) -> float:
        if margin(z1, lo) >= 0:
            return lo
        return brentq(lambda z2: margin(z1, z2), lo, 5.0, xtol=1e-9)

    bf = minimize_scalar(lambda z1: z1 + z2_of(z1), bounds=(lo, 1.0), method="bounded",
                         options={"xatol": 1e-7})
    # 1e-5 relative: the NLP answer sits 1e-6 inside the boundary (TARGET_MARGIN), the brute force's
    # brentq/Brent tolerances are 1e-9 / 1e-7 ohm on a sum of ~0.76 ohm
    assert sum_z(res) == pytest.approx(bf.fun, rel=1e-5)
    z = {d["name"]: d["Z"] for d in res.dgs}
    assert z["DG1"] == pytest.approx(bf.x, rel=1e-4)          # the same design, not only the same cost
    # far better than the ray of the nominal per-DG design (which keeps DG1 on its bound)
    assert sum_z(res) < 0.9 * rb["nlp"]["ray_objective_value"]
    # the worst point is the known vertex (less coupling on DG2 is worse) and holds by exact eigenvalues
    assert rb["worst"]["factors"] == pytest.approx({"dgs.DG2.coupling.Z": 0.8}, abs=1e-9)
    assert worst_margin(at(res.spec, rb["worst"]["factors"]), "simplified") >= 0


def test_per_dg_robust_nlp_on_the_tolerance_example():
    # the README example (couplings and droops ±30 %, load1 ±20 %): the NLP answer meets the constraints
    # at every scenario point of its NLP and at the worst point (analyze: exact eigenvalues, not the
    # study evaluator the loop used), and is no worse than the ray answer
    sp = spec_with("{dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}")
    res = min_z(sp, sdp=False)
    rb = res.robust
    assert in_verify_model(res) == "solved" and rb["robust"] and rb["design"] == "nlp"
    nlp = rb["nlp"]
    assert nlp["accepted"] and nlp["status"] == "converged" and nlp["scenario_count"] == len(rb["scenarios"])
    assert rb["objective"] <= nlp["ray_objective_value"]
    assert rb["cost"] == pytest.approx(rb["objective"] / rb["nominal"]["objective"], rel=1e-12)
    for point in [*rb["scenarios"], rb["worst"]["factors"]]:
        assert worst_margin(at(res.spec, point), "simplified") >= 0
    assert rb["certificate"]["probability"] == 1.0 and rb["nominal"]["probability"] < 1.0
    assert not any("not a per-DG robust optimum" in w for w in res.warnings)


def test_a_worse_nlp_answer_gives_the_ray_answer(monkeypatch):
    # the NLP answer is taken only when better than the ray answer: demand an improvement of 100 %
    # (impossible) and the ray answer comes back, status feasible, with the reason
    import lvmg_design.design.robust.per_dg as rob

    monkeypatch.setattr(rob, "BETTER_THAN_RAY", 1.0)
    sp = spec_with("{dgs.DG2.coupling.Z: 0.2}")
    res = min_z(sp, sdp=False)
    rb = res.robust
    assert in_verify_model(res) == "feasible" and rb["design"] == "ray" and rb["robust"]
    assert "not better than the ray answer" in rb["nlp"]["reason"]
    assert sum_z(res) == pytest.approx(rb["nlp"]["ray_objective_value"], rel=1e-12)
    assert any("not a per-DG robust optimum" in w for w in res.warnings)


def test_a_failing_nlp_falls_back_to_the_ray(monkeypatch):
    import lvmg_design.design.robust.per_dg as rob

    def boom(*_a, **_k):
        raise SolverFailure("IPOPT crashed")

    monkeypatch.setattr(rob, "robust_nlp", boom)
    res = min_z(spec_with("{dgs.DG2.coupling.Z: 0.2}"), sdp=False)
    assert in_verify_model(res) == "feasible" and res.robust["design"] == "ray" and res.robust["robust"]
    assert "IPOPT crashed" in res.robust["nlp"]["reason"]


def test_cross_check_warnings_once_and_of_the_robust_design():
    # the simplified design is re-checked with network-dynamic: the nominal design's warning is dropped,
    # the robust design's is there once
    res = min_z(spec_with("{dgs.DG2.coupling.Z: 0.2}"), sdp=False)
    assert len(res.warnings) == len(set(res.warnings))
    net = [w for w in res.warnings if w.startswith("network-dynamic finds the design")]
    assert len(net) <= 1
    if res.cross_check and not res.cross_check.get("meets_constraints", True):
        assert len(net) == 1


def test_worst_case_budget_is_checked_before_the_work(tmp_path, run_cli, monkeypatch):
    # 5 toleranced fields: the worst-case searches may take ~75,000 evaluations (robust_evaluations);
    # a budget of 10,000 samples refuses them with one line naming the field and the variable
    from lvmg_design.design.robust import robust_evaluations

    assert robust_evaluations(5, False) > 10_000
    monkeypatch.setenv("LVMG_MAX_SAMPLES", "10000")
    path = tmp_path / "s.yaml"
    path.write_text(SPEC + "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n")
    code, out, err = run_cli("min-Z", path, "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("lvmg-design: tolerances:") and "LVMG_MAX_SAMPLES" in err


def test_robust_nlp_json(tmp_path, run_cli):
    path = tmp_path / "s.yaml"
    path.write_text(SPEC + "tolerances: {dgs.DG2.coupling.Z: 0.2}\n")
    code, out, err = run_cli("min-Z", path, "--json", "--certificate-samples", "500")
    assert json_in_verify_model(json.loads(out), code) == "solved", err
    rb = json.loads(out)["robust"]
    assert rb["design"] == "nlp"
    assert {"accepted", "status", "objective", "ray_objective", "ray_objective_value", "scenario_count",
            "iterations", "history", "reason"} <= set(rb["nlp"])
    code, out, err = run_cli("min-Z", path, "--certificate-samples", "500")
    assert code in (0, 1) and "per-DG robust NLP" in out


def test_per_dg_max_droop_where_the_ray_has_no_room(tmp_path, run_cli):
    # per-DG max-droop puts DG1's droop on its lower bound: the ray (one factor below 1 on both gains)
    # leaves the bounds at once, so only the per-DG NLP (from the nominal design) makes it robust; the
    # droop tolerance is a multiplier on the decision variables
    from lvmg_design.design import max_droop

    per_dg = SPEC.replace("certificate_samples: 2000", "certificate_samples: 2000, max_droop: {proportional: false}")
    sp = parse_spec(per_dg + "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n")
    res = max_droop(sp, sdp=False)
    rb = res.robust
    assert rb["factor"] is None and rb["nlp"]["start"] == "nominal"         # the ray found no factor
    assert in_verify_model(res) == "solved" and rb["robust"] and rb["design"] == "nlp"
    assert rb["certificate"]["probability"] == 1.0 and rb["nominal"]["probability"] < 1.0
    assert 0 < rb["cost"] < 1.0                                               # robustness costs droop
    for point in [*rb["scenarios"], rb["worst"]["factors"]]:
        assert worst_margin(at(res.spec, point), "simplified") >= 0
    lo, hi = sp.design.max_droop.bounds.m
    assert all(lo <= d["m"] <= hi for d in res.dgs)
    # the command line: text and report of a design the ray could not make
    path = tmp_path / "md.yaml"
    path.write_text(per_dg + "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n")
    code, out, err = run_cli("max-droop", path, "--certificate-samples", "300", "--report", tmp_path / "r.xlsx")
    assert code in (0, 1), err            # 1: network-dynamic rejects the simplified design (optimistic)
    assert "per-DG robust NLP from the nominal design" in out and (tmp_path / "r.xlsx").is_file()


@pytest.mark.parametrize("model", ["simplified", "network-dynamic"])
def test_a_parameter_scenario_is_the_perturbed_spec(model):
    # one definition: the NLP's parameter scenario (multipliers on the decision variables, the rest in its
    # own spec) has the same reduced state matrix as the spec with every toleranced field scaled by
    # Spec.scale (the study's way), here with R of a designed coupling (through Z, theta) and its Z, a
    # droop (not designed in min-Z) and a load
    import casadi as ca

    from lvmg_design.design import nlp
    from lvmg_design.design.problems import min_z_parametrisation
    from lvmg_design.design.robust import scenario_case
    from lvmg_design.models import build_model
    from lvmg_design.study import varied_fields

    sp = spec_with("{dgs.*.coupling.R: 0.2, dgs.DG2.coupling.Z: 0.1, dgs.DG1.m: 0.3, loads.load1.R: 0.2}")
    par = min_z_parametrisation(sp)
    x = np.array([1.3, 0.8])
    fields = varied_fields(sp)
    u = np.array([0.7, -0.4, -0.9, 0.5, 1.0])
    assert len(fields) == u.size
    case_spec, mdl, params, _ = scenario_case(sp, par, fields, u, model, "exact", " @ point 1")
    perturbed = par.apply(sp, x)
    for v, ui in zip(fields, u, strict=True):
        perturbed = perturbed.scale(v.path, 1.0 + v.tolerance * ui)
    ref = build_model(perturbed, model, "exact")
    for sc in sp.scenarios:
        sl = mdl.symbolic(sc, params)
        if sl.unknowns.numel():
            F = ca.Function("F", [sl.unknowns, par.x], [sl.residual])
            J = ca.Function("J", [sl.unknowns, par.x], [ca.jacobian(sl.residual, sl.unknowns)])
            u0 = nlp.newton(lambda w, F=F: F(w, x), lambda w, J=J: J(w, x), sl.guess)
        else:
            u0 = np.zeros(0)
        A = np.asarray(ca.Function("A", [sl.unknowns, par.x], [sl.A_r])(u0, x), float)
        A_ref = ref.linearise(ref.operating_point(sc)).A_r
        lam = np.sort_complex(np.linalg.eigvals(A))
        lam_ref = np.sort_complex(np.linalg.eigvals(A_ref))
        # 1e-7 of the spectral radius: two Newton solves of the same equilibrium to 1e-12, eigenvalues of
        # matrices with entries up to ~1e5 (the fast line modes in network-dynamic)
        assert np.max(np.abs(lam - lam_ref)) <= 1e-7 * np.max(np.abs(lam_ref))
