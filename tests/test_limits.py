"""Operating limits (issue 26): node voltage band, DG loading, frequency band, load served.

Each limit's margin in ``check`` is recomputed here by hand from ``analyze --json`` (node voltages, DG
powers, frequency, load power) and the spec's own numbers; designs with a limit are checked from the
analysis of the designed spec; the design NLP's rows are evaluated against the numeric margins; bad
input exits 2 naming the field.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
import yaml

from tests.conftest import PAPER, PROBLEMS, in_verify_model

CIGRE = PROBLEMS / "cigre_lv_residential.yaml"


def _paper(**changes) -> dict:
    d = yaml.safe_load(PAPER.read_text())
    d["dgs"][0]["rating"] = "400 VA"
    d["dgs"][1]["rating"] = 600.0
    d.update(changes)
    return d


def _write(tmp_path, data, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _validate(data):
    from lvmg_design.spec import _validate

    return _validate(copy.deepcopy(data), None)


# -- margins in check against a hand computation ---------------------------------------------------------

LIMITS = {"node_voltage": [0.99, 1.02], "max_loading": 0.8, "frequency_band": ["59.9 Hz", "60.6 Hz"],
          "min_load_served": 0.99}


@pytest.mark.parametrize("model", ["network-static", "simplified"])
def test_check_margins_equal_a_hand_computation_from_analyze(model, tmp_path, run_cli):
    data = _paper(constraints=dict(LIMITS), analysis={"model": model, "equilibrium": "exact"})
    path = _write(tmp_path, data)
    code, out, err = run_cli("analyze", path, "--json")
    assert code == 0, err
    eq = json.loads(out)["scenarios"][0]["equilibrium"]
    code, out, err = run_cli("check", path, "--json")
    assert code in (0, 1), err
    sc = json.loads(out)["scenarios"][0]
    m = sc["margins"]

    V_n, p = 130.0, 1.5
    # node voltages: the network nodes (or the load bus) and the DG terminals E (droop value)
    volts = {n["name"]: n["V"] / V_n for n in eq.get("nodes", [])} or {"load bus": eq["V_L"] / V_n}
    volts.update({f"{g['name']} terminal": g["E_droop"] / V_n for g in eq["dgs"]})
    lo, hi = LIMITS["node_voltage"]
    node_margin = min(min(v - lo, hi - v) for v in volts.values())
    worst_node = min(volts, key=lambda k: min(volts[k] - lo, hi - volts[k]))
    # loading: |S| = hypot(P, Q) over the rating (400 VA, 600 VA)
    ratings = {"DG1": 400.0, "DG2": 600.0}
    load = {g["name"]: math.hypot(g["P"], g["Q"]) / ratings[g["name"]] for g in eq["dgs"]}
    # frequency band in rad/s (the spec gave it in Hz)
    f_lo, f_hi = 2 * math.pi * 59.9, 2 * math.pi * 60.6
    freq_margin = min(eq["frequency"] - f_lo, f_hi - eq["frequency"])
    # load served: P drawn over P at nominal voltage, loads 47 + j56.5 ohm and 47 ohm (reactance at w_n)
    P_nom = p * V_n**2 * (47.0 / (47.0**2 + 56.5**2) + 1.0 / 47.0)
    served = eq["P_L"] / P_nom

    # 1e-9: the same floating-point numbers through a different order of operations (JSON round trip)
    assert m["node voltage (pu)"] == pytest.approx(node_margin, abs=1e-9)
    assert sc["limits"]["node voltage (pu)"]["node"] == worst_node
    assert m["loading (-)"] == pytest.approx(0.8 - max(load.values()), abs=1e-9)
    assert sc["limits"]["loading (-)"]["dg"] == max(load, key=load.get)
    assert m["frequency band (rad/s)"] == pytest.approx(freq_margin, abs=1e-9)
    assert m["load served (-)"] == pytest.approx(served - 0.99, abs=1e-9)
    # the verdict follows the signs
    assert sc["pass"] == all(v >= 0 for k, v in m.items() if "factor" not in k)
    # loading is reported whether or not it binds, per rated DG
    assert {r["dg"]: r["loading"] for r in sc["observed"]["loading"]} == pytest.approx(load, rel=1e-12)


def test_check_reports_loading_by_default_and_warns_on_an_overload(tmp_path, run_cli):
    # no limit set; ratings small enough that DG2 carries more than its rating
    data = _paper()
    data["dgs"][1]["rating"] = 300.0
    code, out, err = run_cli("check", _write(tmp_path, data), "--json")
    assert code == 0, err                        # no limit set: loading is no verdict
    d = json.loads(out)
    rows = {r["dg"]: r["loading"] for r in d["scenarios"][0]["observed"]["loading"]}
    assert rows["DG2"] > 1.0 > rows["DG1"]
    assert any("DG2 at" in w and "rating" in w and "DG1 at" not in w for w in d["warnings"]), d["warnings"]
    assert "loading (-)" not in d["scenarios"][0]["margins"]


# -- bad input ----------------------------------------------------------------------------------------------

BAD = [
    ({"node_voltage": [1.1, 0.9]}, "constraints.node_voltage"),
    ({"node_voltage": [1.0, 1.0]}, "constraints.node_voltage"),
    ({"node_voltage": [207, 253]}, "constraints.node_voltage"),          # volts, not pu
    ({"frequency_band": [380, 375]}, "constraints.frequency_band"),
    ({"frequency_band": [59.5, 60.5]}, "constraints.frequency_band"),     # hertz written as rad/s
    ({"max_loading": 0}, "constraints.max_loading"),
    ({"max_loading": -1}, "constraints.max_loading"),
    ({"min_load_served": 1.5}, "constraints.min_load_served"),
    ({"node_voltage": [0.9]}, "constraints.node_voltage"),
]


@pytest.mark.parametrize(("limits", "field"), BAD, ids=lambda v: str(v))
def test_bad_limits_exit_2_naming_the_field(limits, field, tmp_path, run_cli):
    code, out, err = run_cli("check", _write(tmp_path, _paper(constraints=limits)))
    assert code == 2, err
    assert field in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert out == ""


def test_a_loading_limit_without_any_rating_exits_2(tmp_path, run_cli):
    data = yaml.safe_load(PAPER.read_text())
    data["constraints"] = {"max_loading": 1.0}
    code, out, err = run_cli("max-droop", _write(tmp_path, data))
    assert code == 2 and "constraints.max_loading" in err and "rating" in err, err


# -- the design NLP rows are the same limits --------------------------------------------------------------

@pytest.mark.parametrize("model", ["network-static", "simplified"])
def test_nlp_rows_equal_the_numeric_margins(model):
    import casadi as ca

    from lvmg_design import oplimits
    from lvmg_design.models import build_model

    sp = _validate(_paper(constraints=dict(LIMITS, frequency_band=[376.0, 381.0]),
                          analysis={"model": model, "equilibrium": "exact"}))
    c = sp.constraints
    mdl = build_model(sp, model, "exact")
    sc = sp.scenarios[0]
    sl = mdl.symbolic(sc, {})
    rows = {label: (expr, lo, hi) for expr, lo, hi, label in oplimits.nlp_rows(sp, sc, sl.outputs, lambda e: e)}
    # the rows at the spec's own equilibrium (the symbolic model's guess is the solved power flow / A4)
    F = ca.Function("rows", [sl.unknowns], [ca.vertcat(*[r[0] for r in rows.values()])])
    val = np.asarray(F(sl.guess), float).ravel()
    split, k = {}, 0
    for label, (expr, _lo, _hi) in rows.items():
        n = ca.SX(expr).numel()
        split[label] = val[k:k + n]
        k += n
    num = oplimits.limit_margins(mdl.operating_point(sc), sp)
    half_v = (c.node_voltage[1] - c.node_voltage[0]) / 2
    half_w = (c.frequency_band[1] - c.frequency_band[0]) / 2
    # rows scaled to [-1, 1] by the band: margin = half-width x (1 - max |row|); 1e-8 covers the
    # equilibrium residual of the guess (solved to ~1e-11 relative) through the scaling
    assert half_v * (1 - np.max(np.abs(split["constraints.node_voltage"]))) == pytest.approx(
        num["node voltage (pu)"].margin, abs=1e-8)
    assert half_w * (1 - np.max(np.abs(split["constraints.frequency_band"]))) == pytest.approx(
        num["frequency band (rad/s)"].margin, abs=1e-8)
    # loading rows are (|S|/rating / max_loading)²
    assert c.max_loading * (1 - math.sqrt(np.max(split["constraints.max_loading"]))) == pytest.approx(
        num["loading (-)"].margin, abs=1e-8)
    assert split["constraints.min_load_served"][0] - c.min_load_served == pytest.approx(
        num["load served (-)"].margin, abs=1e-8)


# -- per-DG max-droop with a loading limit --------------------------------------------------------------------

def _droop_spec(max_loading=None, proportional=False):
    d = _paper(design={"max_droop": {"vary": "m", "proportional": proportional}, "verify_model": "simplified"},
               constraints={"min_damping_ratio": 0.1, **({"max_loading": max_loading} if max_loading else {})},
               analysis={"model": "simplified", "equilibrium": "exact"},
               scenarios=[{"name": "light", "load_scale": 0.5}, {"name": "full", "load_scale": 1.0}])
    d["dgs"][0]["rating"] = 330.0                 # small enough that per-DG droop overloads it unlimited
    return _validate(d)


def _loadings(spec, model="simplified"):
    """|S|/rating of every DG in every scenario, from the analysis of ``spec`` (equilibrium P, Q)."""
    from lvmg_design.analysis import analyze

    out = []
    for s in analyze(spec, model=model, equilibrium="exact").scenarios:
        for name, P, Q in zip(s.op.names, s.op.P, s.op.Q, strict=True):
            out.append((s.name, name, math.hypot(P, Q) / spec.dg(name).rating))
    return out


def test_per_dg_max_droop_keeps_every_rated_dg_within_its_rating():
    from lvmg_design.design import max_droop

    free = max_droop(_droop_spec())
    # verify_model: simplified (fast); a network-dynamic rejection makes it optimistic (issue 25): its own verdict
    assert in_verify_model(free) in ("solved", "feasible")
    over = [x for x in _loadings(free.spec) if x[2] > 1.0]
    # without the limit the per-DG answer shifts the load onto DG1 beyond its rating, and says so
    assert over, "the test spec must overload a DG without the limit (else the limit is not exercised)"
    assert any("DG1 at" in w and "rating" in w for w in free.warnings), free.warnings

    limited = max_droop(_droop_spec(1.0))
    assert in_verify_model(limited) in ("solved", "feasible"), limited.reason
    # 1e-6: the design is verified on the exact boundary of the loading row (bracketing/IPOPT tolerances)
    assert all(ld <= 1.0 + 1e-6 for _s, _n, ld in _loadings(limited.spec)), _loadings(limited.spec)
    # the loading limit binds (alone, or active beside the damping floor), on the DG the unlimited design
    # overloaded, in the heavier scenario
    bl = limited.critical["binding_limit"]
    active = [bl, *bl.get("also_active", [])]
    assert any((a["constraint"], a["kind"], a.get("dg"), a["scenario"]) == (
        "constraints.max_loading", "loading", "DG1", "full") for a in active), bl
    # no worse than proportional droop with the same constraints (a separate design, bracketed)
    prop = max_droop(_droop_spec(1.0, proportional=True))
    assert in_verify_model(prop) in ("solved", "feasible")
    base = np.array([330.0 / 330.0, 330.0 / 600.0]) * 0.005     # m0 ∝ 1/rating (droop_profile)
    mean_per_dg = float(np.mean([d["m"] / b for d, b in zip(limited.dgs, base, strict=True)]))
    # 1e-4: COMMON_SCALE_SLACK of the product's own comparison (the bracketing answer sits ~1e-6 inside)
    assert mean_per_dg >= prop.scale * (1 - 1e-4), (mean_per_dg, prop.scale)


# -- the CIGRE trade-off with a node-voltage band ---------------------------------------------------------------

def _cigre(node_voltage=None) -> dict:
    d = yaml.safe_load(CIGRE.read_text())
    d.pop("tolerances", None)
    d["analysis"] = {"model": "network-static"}
    d["design"] = {"verify_model": "network-static"}
    d["scenarios"] = [{"name": "full", "load_scale": 1.0}]       # one scenario: seconds per point
    d["constraints"] = {"min_damping_ratio": 0.1, "max_frequency_deviation": "0.5 Hz"}
    if node_voltage:
        d["constraints"]["node_voltage"] = node_voltage
    return d


def _node_voltages(data, point, run_cli, tmp_path):
    """Every node voltage (pu) of the point's design, from ``analyze --json`` of its written spec."""
    sp = _validate(data).scale("dgs.*.m", point["droop_factor"])
    for d in point["dgs"]:
        sp = sp.replace(f"dgs.{d['name']}.coupling.Z", d["Z"])
    from lvmg_design.report.spec_file import spec_yaml

    path = tmp_path / f"point_{point['droop_factor']:g}.yaml"
    path.write_text(spec_yaml(sp, []))
    code, out, err = run_cli("analyze", path, "--json", "--model", "network-static")
    assert code == 0, err
    eq = json.loads(out)["scenarios"][0]["equilibrium"]
    return [n["V"] / 326.59863237109045 for n in eq["nodes"]]


def test_cigre_tradeoff_with_a_node_voltage_band(tmp_path, run_cli):
    grid = ("--from", "1.25", "--to", "2", "--steps", "2")
    free = _cigre()
    code, out, err = run_cli("tradeoff", _write(tmp_path, free, "free.yaml"), *grid, "--json")
    assert code == 0, err
    pts = json.loads(out)["points"]
    # without the band the frequency limit is met by collapsing the node voltages (issue 26), with a warning
    low = [p for p in pts if p["sum_Z"] is not None and min(_node_voltages(free, p, run_cli, tmp_path)) < 0.9]
    assert low, "the free trade-off must take a node below 0.9 pu (else the band is not exercised)"
    assert all(any("outside 0.9-1.1 pu" in w for w in p["warnings"]) for p in low)

    banded = _cigre([0.9, 1.1])
    code, out, err = run_cli("tradeoff", _write(tmp_path, banded, "band.yaml"), *grid, "--json")
    assert code == 0, err
    pts = json.loads(out)["points"]
    assert any(p["sum_Z"] is not None for p in pts)
    for p in pts:
        assert p["binding"], p                        # named at every point, solved or not
        if p["sum_Z"] is None:
            # no coupling scale meets the frequency limit inside the band: the reason names the conflict
            assert "constraints.node_voltage" in p["reason"], p["reason"]
            continue
        bl = p["binding_limit"]
        assert bl["constraint"] == p["binding"] or bl["kind"] == "design bound"
        assert bl.get("text") or bl.get("nearest_constraint")
        # 1e-9 pu: the band holds by construction; only round-off of the power flow may touch it
        assert min(_node_voltages(banded, p, run_cli, tmp_path)) >= 0.9 - 1e-9, p


# -- --write-spec keeps the user's form -------------------------------------------------------------------------

def test_designed_spec_keeps_the_coupling_form(tmp_path):
    from lvmg_design.report.spec_file import in_users_form
    from lvmg_design.spec import load_spec

    data = _paper()
    data["dgs"][1]["coupling"] = {"Z": 0.65, "theta": "72 deg"}
    original = _validate(data)
    designed = original.replace("dgs.DG1.coupling.Z", 0.05).replace("dgs.DG2.coupling.Z", 0.3)
    out = in_users_form(designed, original)
    c1, c2 = out["dgs"][0]["coupling"], out["dgs"][1]["coupling"]
    assert set(c1) == {"R", "L"}                           # given as R/L: stays R/L, designed values
    assert isinstance(c2["theta"], str) and c2["theta"].endswith("deg")
    p = tmp_path / "d.yaml"
    p.write_text(yaml.safe_dump(out, sort_keys=False))
    back = load_spec(p)
    w_n = 377.0
    for a, b in zip(back.dgs, designed.dgs, strict=True):
        # 1e-12 relative: the same impedance through cos/sin and a degree conversion
        assert a.coupling.impedance(w_n) == pytest.approx(b.coupling.impedance(w_n), rel=1e-12)
    z2 = back.dgs[1].coupling.impedance(w_n)
    assert math.degrees(math.atan2(z2.imag, z2.real)) == pytest.approx(72.0)     # min-Z keeps the angle
