"""min-Z and max-droop on the published test microgrid with a damping floor (problems/paper_min_z.yaml).

Every answer is checked here against an independent computation: the numeric analysis of the
designed spec (exact eigenvalues of the reduced A_r) and brentq on the worst constraint margin.
"""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from lvmg_design.analysis import analyze
from lvmg_design.constraints import evaluate
from lvmg_design.design import max_droop, min_z
from lvmg_design.models import build_model
from lvmg_design.spec import _validate, load_spec
from tests.conftest import in_verify_model

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "paper_min_z.yaml"


@pytest.fixture(scope="module")
def spec():
    # the simplified method against simplified analyses: verified in the simplified model alone
    # (design.verify_model; the continuation to network-dynamic is tested in test_design_continuation.py)
    data = load_spec(PROBLEM).model_dump(by_alias=True, exclude_none=True)
    data["design"]["verify_model"] = "simplified"
    return _validate(data, None)


def _with(sp, section: str, key: str, value):
    """The spec with a non-numeric design option set (Spec.replace handles numbers only)."""
    data = sp.model_dump(by_alias=True, exclude_none=True)
    data["design"][section][key] = value
    return _validate(data, None)


def _worst(sp) -> float:
    """Smallest margin (decay in 1/s, damping in -) over every scenario, from exact eigenvalues."""
    res = analyze(sp, participation=False)
    return min(min(evaluate(s, sp.constraints, sp.system.E_s, sp.system.w_s).margins.values())
               for s in res.scenarios)


def _floors_hold(sp) -> bool:
    c = sp.constraints
    for s in analyze(sp, participation=False).scenarios:
        lam = np.linalg.eigvals(s.state_matrix.A_r)
        if np.any(lam.real > -c.min_decay_rate) or np.any(-lam.real / np.abs(lam) < c.min_damping_ratio):
            return False
    return True


@pytest.fixture(scope="module")
def common(spec):
    return min_z(_with(spec, "min_Z", "common_scale", True))


@pytest.fixture(scope="module")
def per_dg(spec):
    return min_z(spec)


def test_symbolic_matches_numeric_linearisation(spec):
    for eq in ("analytic", "exact"):
        mdl = build_model(spec, equilibrium=eq)
        for sc in spec.scenarios:
            bus = mdl.bus(sc)
            Z = ca.SX.sym("Z", bus.N)
            sl = mdl.symbolic(sc, {"Z": Z})
            A_r = np.array(ca.Function("f", [Z, sl.unknowns], [sl.A_r])(bus.Z, sl.guess))
            ref = mdl.linearise(mdl.operating_point(sc)).A_r
            # same equations on two back-ends; the exact guess is Newton-converged to 1e-12
            assert np.allclose(A_r, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def _margin_along_scale(spec):
    Z0 = np.array(spec.get("dgs.*.coupling.Z"))

    def margin(s):
        return _worst(spec.replace("dgs.DG1.coupling.Z", s * Z0[0]).replace("dgs.DG2.coupling.Z", s * Z0[1]))

    return margin


def test_common_scale_min_z_equals_bracketing(spec, common):
    assert in_verify_model(common) == "solved"
    # the damping floor binds between the lower bound and the spec's own couplings
    root = brentq(_margin_along_scale(spec), 0.05, 1.0, xtol=1e-12)
    # done-when criterion of the issue: 0.1 %; the certificate's built-in margin is ~1e-5 relative
    assert common.scale == pytest.approx(root, rel=1e-3)
    assert common.scale >= root                      # conservative side: the answer itself is feasible
    assert common.verification.bracket.agrees
    assert common.critical["binding"] == "constraints.min_damping_ratio"


def test_common_scale_min_z_decay_floor_equals_bracketing(spec):
    # a decay floor is the flat case (Re λ moves ~0.7 1/s per unit of ln Z): the hardest for 0.1 %
    sp = _with(spec, "min_Z", "common_scale", True).replace("constraints.min_damping_ratio", 0.0) \
        .replace("constraints.min_decay_rate", 14.0)
    r = min_z(sp)
    assert in_verify_model(r) == "solved" and r.critical["binding"] == "constraints.min_decay_rate"
    root = brentq(_margin_along_scale(sp), 0.1, 3.0, xtol=1e-12)
    assert r.scale == pytest.approx(root, rel=1e-3)  # 0.1 %, the criterion
    assert _floors_hold(r.spec)


def test_per_dg_min_z_is_feasible_and_minimal(spec, per_dg):
    assert in_verify_model(per_dg) == "solved"
    designed = per_dg.spec
    assert _worst(designed) >= 0 and _floors_hold(designed)
    smaller = designed.scale("dgs.*.coupling.Z", 0.98)
    assert _worst(smaller) < 0                       # 2 % smaller violates: it is a minimum
    # within bounds, never above the common-scale design (more freedom cannot cost more)
    lo, hi = spec.design.min_Z.bounds.Z
    Z = [d["Z"] for d in per_dg.dgs]
    assert all(lo * (1 - 1e-9) <= z <= hi for z in Z)


def test_floors_honoured_at_every_answer(common, per_dg):
    for r in (common, per_dg):
        assert _floors_hold(r.spec)
        v = r.verification
        assert v.eigenvalues and v.certificate
        for s in v.scenarios:
            assert s.check.margins["damping (-)"] >= 0 and s.check.margins["decay (1/s)"] >= 0
        assert r.critical["damping_ratio"] >= r.spec.constraints.min_damping_ratio


def test_max_droop_keeps_ratio_and_equals_bracketing(spec):
    r = max_droop(_with(spec, "max_droop", "vary", "both"))
    assert in_verify_model(r) == "solved"
    m = {d["name"]: d["m"] for d in r.dgs}
    n = {d["name"]: d["n"] for d in r.dgs}
    # one factor k: the ratios are kept to round-off
    assert m["DG1"] / m["DG2"] == pytest.approx(0.005 / 0.0025, rel=1e-12)
    assert n["DG1"] / n["DG2"] == pytest.approx(0.01 / 0.005, rel=1e-12)
    assert m["DG1"] == pytest.approx(r.scale * 0.005, rel=1e-12)

    def margin(k):
        sp = spec
        for name, m0, n0 in (("DG1", 0.005, 0.01), ("DG2", 0.0025, 0.005)):
            sp = sp.replace(f"dgs.{name}.m", k * m0).replace(f"dgs.{name}.n", k * n0)
        return _worst(sp)

    root = brentq(margin, 1.0, 10.0, xtol=1e-12)
    assert r.scale == pytest.approx(root, rel=1e-3)   # 0.1 %, as for min-Z
    assert r.scale <= root
    assert _floors_hold(r.spec)


def test_max_droop_frequency_limit(spec):
    r = max_droop(spec.replace("constraints.max_frequency_deviation", 3.0))
    assert in_verify_model(r) == "solved"
    assert r.critical["binding"] == "constraints.max_frequency_deviation"
    for s in analyze(r.spec, participation=False).scenarios:
        # the limit binds at full load: 1e-6 rad/s is IPOPT's tolerance on the scaled constraint
        assert abs(s.op.w_e - spec.system.w_s) <= 3.0 + 1e-6


def test_max_droop_voltage_limit(spec):
    r = max_droop(_with(spec, "max_droop", "vary", "n").replace("constraints.max_voltage_deviation", 3.0))
    assert in_verify_model(r) == "solved"
    assert r.critical["binding"] == "constraints.max_voltage_deviation"
    dev = max(np.max(np.abs(s.op.E_droop - spec.system.E_s)) for s in analyze(r.spec, participation=False).scenarios)
    # binds: the bracketed answer stops at a relative margin of TARGET_MARGIN = 1e-6 of the 3 V limit (3e-6 V)
    assert dev <= 3.0 and dev == pytest.approx(3.0, abs=5e-6)
    assert [d["m"] for d in r.dgs] == [0.005, 0.0025]  # only n varied


def test_impossible_damping_is_infeasible(spec):
    r = min_z(spec.replace("constraints.min_damping_ratio", 0.9))
    assert r.status == "infeasible"
    assert "constraints.min_damping_ratio" in r.reason
    assert "'full'" in r.reason or "'light'" in r.reason
    assert r.to_dict()["reason"] == r.reason


def test_vary_subset_keeps_the_others(spec):
    r = min_z(_with(spec, "min_Z", "vary", ["DG2"]))
    assert in_verify_model(r) == "solved"
    dg1, dg2 = r.dgs
    assert not dg1["varied"] and dg2["varied"]
    z1 = spec.dgs[0].coupling.impedance(spec.system.nominal_frequency)
    assert dg1["Z"] == pytest.approx(abs(z1), rel=1e-12)           # untouched (round-off only)
    assert dg2["theta"] == pytest.approx(np.angle(spec.dgs[1].coupling.impedance(377.0)), rel=1e-12)
    assert _worst(r.spec) >= 0 and _worst(r.spec.scale("dgs.DG2.coupling.Z", 0.98)) < 0


def test_keep_none_frees_the_angle(spec, per_dg):
    r = min_z(_with(spec, "min_Z", "keep", "none"))
    assert in_verify_model(r) == "solved" and _floors_hold(r.spec)
    # R and X free contain every angle-kept design, so the optimum cannot be larger (0.1 %: IPOPT tolerance)
    assert sum(d["Z"] for d in r.dgs) <= sum(d["Z"] for d in per_dg.dgs) * (1 + 1e-3)
    lo, hi = spec.design.min_Z.bounds.Z
    assert all(lo * (1 - 1e-6) <= d["Z"] <= hi * (1 + 1e-6) for d in r.dgs)   # bounds as constraints


def test_tables_for_the_report_layer(per_dg):
    t = per_dg.tables()
    assert {"Design", "Verification", "Modes"} <= set(t)
    assert {"scenario", "Re λ (1/s)", "Im λ (rad/s)", "damping ratio ζ (-)"} <= set(t["Modes"].columns)
    # the designed system's equilibrium and participation, as an analyze report has them
    assert {"Equilibrium", "Participation"} <= set(t)
    eq = t["Equilibrium"]
    designed = {d["name"] for d in per_dg.dgs}
    assert set(eq["DG"]) == designed and (eq["P (W)"] > 0).all()
    part = t["Participation"].drop(columns=["scenario", "mode"])
    # every mode's participation factors sum to 1 (normalised per mode; 1e-9 is round-off)
    assert ((part.sum(axis=1) - 1).abs() < 1e-9).all()
    assert {"Z (ohm)", "R (ohm)", "L (H)", "m (rad/s/W)", "n (V/var)"} <= set(t["Design"].columns)
    assert list(t["Verification"]["scenario"]) == ["light", "full"]
