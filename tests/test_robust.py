"""Robust design over the tolerances box and the Z-droop trade-off (issue 15).

Every case is the simplified model (``verify_model: simplified``) on the two-DG paper microgrid,
so the module stays a few seconds; the network models share the same code path (the study's
evaluator in the verification model).
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from lvmg_design.certify import worst_margin
from lvmg_design.design import min_z
from lvmg_design.design.robust import apply_factor, make_box, robust_ray, worst_case
from lvmg_design.spec import parse_spec
from lvmg_design.tradeoff import tradeoff
from tests.conftest import in_verify_model, json_in_verify_model

SPEC = """
name: robust-test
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
design: {min_Z: {common_scale: true}, verify_model: simplified, certificate_samples: 2000}
"""


def spec_with(tolerances: str = "{dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}", extra: str = ""):
    return parse_spec(SPEC + f"tolerances: {tolerances}\n" + extra)


def at(spec, factors: dict):
    for p, f in factors.items():
        spec = spec.scale(p, f)
    return spec


def test_worst_case_finds_the_known_worst_vertex():
    # More droop and less coupling both lower the damping of the droop modes monotonically on this
    # fleet (the trade-off below: the min-Z boundary rises with the droop), so the worst point of
    # the box {m ±30 %, Z ±30 %} is the vertex m × 1.3, Z × 0.7 of both DGs.
    sp = spec_with("{dgs.*.m: 0.3, dgs.*.coupling.Z: 0.3}")
    box = make_box(sp, "min-Z", "simplified", None)
    u, margin = worst_case(box, 1.0)
    by_path = dict(zip(box.paths, 1.0 + u * box.tol, strict=True))
    assert by_path == pytest.approx({"dgs.DG1.m": 1.3, "dgs.DG2.m": 1.3, "dgs.DG1.coupling.Z": 0.7,
                                     "dgs.DG2.coupling.Z": 0.7}, abs=1e-9)   # exactly on the vertex
    # independent: the margin of that vertex through analyze (not the study evaluator) ...
    assert margin == pytest.approx(worst_margin(at(sp, by_path), "simplified"), rel=1e-6, abs=1e-9)
    # ... and no point of a brute-force grid over the box (5 points per axis) is worse
    grid = np.array(list(itertools.product(np.linspace(-1, 1, 5), repeat=box.p)))
    assert margin <= box.margins(grid, 1.0).min() + 1e-12     # round-off of the same evaluator


def test_worst_case_interior_point_by_local_search():
    # a tolerance whose worst value is not at a vertex is found by L-BFGS-B: the grid over the load
    # resistance (fine, 201 points) is not worse than the search's answer by more than 1e-6 relative
    sp = spec_with("{loads.load1.R: 0.5}").scale("dgs.*.coupling.Z", 1.6)
    box = make_box(sp, "min-Z", "simplified", None)
    _, margin = worst_case(box, 1.0)
    grid = np.linspace(-1, 1, 201)[:, None]
    assert margin <= box.margins(grid, 1.0).min() + 1e-6       # the search's FD gradient, 1e-5 steps


def test_robust_min_z_is_tight_and_certified():
    sp = spec_with(extra="").model_copy()
    sp = sp.model_copy(update={"design": sp.design.model_copy(update={"robust": True})})
    res = min_z(sp, sdp=False)
    rb = res.robust
    assert in_verify_model(res) == "solved" and rb["robust"]
    assert rb["certificate"]["probability"] == 1.0 and rb["certificate"]["samples"] == 2000
    assert rb["nominal"]["probability"] < 1.0                 # the nominal design sits on the boundary
    assert rb["cost"] == pytest.approx(rb["factor"], rel=1e-12)   # common scale: ΣZ ratio = the factor
    assert rb["cost"] > 1.0
    # tight: the worst point found meets the constraints (independently, through analyze) and the
    # same point of a design 0.1 % less coupled violates them
    worst = rb["worst"]["factors"]
    assert worst_margin(at(res.spec, worst), "simplified") >= 0
    assert worst_margin(at(res.spec.scale("dgs.*.coupling.Z", 0.999), worst), "simplified") < 0


def test_robust_ray_reports_an_unreachable_box_honestly():
    # Z bounds that forbid the robust design: no factor meets the box, status infeasible, no claim
    sp = spec_with(extra="").model_copy()
    base = min_z(sp, sdp=False).spec
    box = make_box(base, "min-Z", "simplified", None)
    out = robust_ray(box, (0.5, 1.05), better_down=True)
    assert out.k is None and not out.robust
    assert worst_margin(at(apply_factor(base, "min-Z", 1.05), {"dgs.*.coupling.Z": 0.7, "dgs.*.m": 1.3}),
                        "simplified") < 0


def test_robust_cli_json_fields(tmp_path, run_cli):
    path = tmp_path / "s.yaml"
    path.write_text(SPEC + "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n")
    code, out, err = run_cli("min-Z", path, "--robust", "--json", "--certificate-samples", "1000")
    doc = json.loads(out)
    assert json_in_verify_model(doc, code) == "solved", err
    rb = doc["robust"]
    assert {"robust", "factor", "cost", "worst", "certificate", "nominal", "iterations", "scenarios",
            "model", "method", "history"} <= set(rb)
    assert rb["certificate"]["samples"] == 1000 and rb["certificate"]["probability"] == 1.0
    assert set(rb["worst"]["factors"]) == {"dgs.DG1.coupling.Z", "dgs.DG2.coupling.Z", "dgs.DG1.m", "dgs.DG2.m",
                                           "loads.load1.R"}
    assert doc["critical"]["at"] == "worst point of the tolerances box"
    code, out, err = run_cli("min-Z", path, "--robust", "--certificate-samples", "1000",
                             "--report", tmp_path / "r.xlsx")
    assert code in (0, 1) and "cost of robustness" in out and "certificate (robust design)" in out
    import openpyxl

    assert "Robust" in openpyxl.load_workbook(tmp_path / "r.xlsx", read_only=True).sheetnames
    # no tolerances: exit 2 naming the field, before any work
    bare = tmp_path / "bare.yaml"
    bare.write_text(SPEC)
    code, out, err = run_cli("max-droop", bare, "--robust")
    assert code == 2 and err.startswith("lvmg-design: design.robust:") and out == ""


def test_robust_max_droop_is_below_the_nominal():
    sp = spec_with(extra="")
    sp = sp.model_copy(update={"design": sp.design.model_copy(update={"robust": True})})
    from lvmg_design.design import max_droop

    res = max_droop(sp, sdp=False)
    rb = res.robust
    assert in_verify_model(res) in ("solved", "feasible") and rb["robust"] and rb["certificate"]["probability"] == 1.0
    assert 0 < rb["cost"] < 1.0                                 # robustness costs droop
    assert worst_margin(at(res.spec, rb["worst"]["factors"]), "simplified") >= 0


def test_tradeoff_is_monotone_and_every_point_verified():
    sp = spec_with()
    res = tradeoff(sp, 0.5, 2.0, 4, min_damping=[0.1, 0.15])
    curves = res.curves()
    assert sorted(curves) == [0.1, 0.15]
    for zeta, pts in curves.items():
        z = [p["sum_Z"] for p in pts]
        assert all(p["status_in_verify_model"] == "solved" and p["verified"] for p in pts)
        assert all(b > a for a, b in zip(z, z[1:], strict=False))      # more droop needs more coupling
        for p in pts:
            # exact eigenvalues, independently of the design: the point meets the constraints and
            # the same design with 1 % less coupling does not (the boundary)
            pt = sp.replace("constraints.min_damping_ratio", zeta).scale("dgs.*.m", p["droop_factor"])
            for d in p["dgs"]:
                pt = pt.replace(f"dgs.{d['name']}.coupling.Z", d["Z"])
            assert worst_margin(pt, "simplified") >= 0
            assert worst_margin(pt.scale("dgs.*.coupling.Z", 0.99), "simplified") < 0
    # a stricter damping floor needs more coupling at every droop
    assert all(b["sum_Z"] > a["sum_Z"] for a, b in zip(curves[0.1], curves[0.15], strict=True))


def test_tradeoff_cli_json_and_report(tmp_path, run_cli):
    path = tmp_path / "s.yaml"
    path.write_text(SPEC)
    code, out, err = run_cli("tradeoff", path, "--from", "0.5", "--to", "1.5", "--steps", "3", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["command"] == "tradeoff" and len(doc["points"]) == 3
    assert {"droop_factor", "min_damping_ratio", "status", "sum_Z", "scale", "verified", "dgs"} <= set(doc["points"][0])
    code, out, err = run_cli("tradeoff", path, "--steps", "2", "--report", tmp_path / "t.xlsx")
    assert code == 0, err
    assert (tmp_path / "t.xlsx").is_file()
    code, out, err = run_cli("tradeoff", path, "--steps", "1")
    assert code == 2 and "--steps" in err
    code, out, err = run_cli("tradeoff", path, "--min-damping", "1.5")
    assert code == 2 and "--min-damping" in err


def test_iteration_cap_gives_not_robust(tmp_path, run_cli, monkeypatch):
    # on this box the first candidate still fails at an interior load (the local search finds it),
    # so one iteration cannot prove robustness: status not-robust, exit 1, the reason says why
    import lvmg_design.design.robust.box as rob

    monkeypatch.setattr(rob, "ROBUST_ITERATIONS", 1)
    path = tmp_path / "s.yaml"
    path.write_text(SPEC + "tolerances: {dgs.*.coupling.Z: 0.3, dgs.*.m: 0.3, loads.load1.R: 0.2}\n")
    code, out, err = run_cli("min-Z", path, "--robust", "--json", "--certificate-samples", "500")
    doc = json.loads(out)
    assert code == 1 and doc["status"] == "not-robust" and not doc["robust"]["robust"]
    assert doc["robust"]["worst"]["margin"] < 0 and "after 1 iterations" in doc["reason"]
    code, out, err = run_cli("min-Z", path, "--robust", "--certificate-samples", "500")
    assert code == 1 and "min-Z: not-robust" in out and "robust over the tolerances box" in out
