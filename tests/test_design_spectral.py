"""The spectral formulation of the design NLP (eigenvalue constraints through a CasADi Callback).

Checked against the LMI formulation and brentq on the published 2-DG test microgrid
(problems/paper_min_z.yaml), and, where the LMI one is too slow, against the exact eigenvalues of
the designed spec and of a 2 % smaller one on an 8-DG fleet.
"""

from pathlib import Path

import pytest
from scipy.optimize import brentq

from lvmg_design.analysis import analyze
from lvmg_design.cli import run
from lvmg_design.constraints import evaluate
from lvmg_design.design import max_droop, min_z
from lvmg_design.design.problems import LMI_MAX_STATES, choose_formulation
from lvmg_design.spec import _validate, load_spec
from tests.conftest import bus_fleet_spec, in_verify_model

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "paper_min_z.yaml"


@pytest.fixture(scope="module")
def spec():
    # the formulations compared in the simplified model alone (design.verify_model)
    data = load_spec(PROBLEM).model_dump(by_alias=True, exclude_none=True)
    data["design"]["verify_model"] = "simplified"
    return _validate(data, None)


def _with(sp, section: str | None, key: str, value):
    data = sp.model_dump(by_alias=True, exclude_none=True)
    (data["design"][section] if section else data["design"])[key] = value
    return _validate(data, None)


def _worst(sp) -> float:
    """Smallest margin (decay in 1/s, damping in -) over every scenario, from exact eigenvalues."""
    res = analyze(sp, participation=False)
    return min(min(evaluate(s, sp.constraints, sp.system.E_s, sp.system.w_s).margins.values())
               for s in res.scenarios)


def test_min_z_common_scale_same_as_lmi_and_brentq(spec):
    sp = _with(spec, "min_Z", "common_scale", True)
    lmi, spectral = min_z(sp, formulation="lmi"), min_z(sp, formulation="spectral")
    assert in_verify_model(lmi) == in_verify_model(spectral) == "solved"
    assert lmi.verification.eigenvalues and spectral.verification.eigenvalues
    Z0 = spec.get("dgs.*.coupling.Z")
    root = brentq(lambda s: _worst(sp.replace("dgs.DG1.coupling.Z", s * Z0[0])
                                   .replace("dgs.DG2.coupling.Z", s * Z0[1])), 0.05, 1.0, xtol=1e-12)
    # the spectral rows are the exact eigenvalues (no certificate margin): IPOPT's 1e-8 tolerance on
    # the scaled problem plus the verification's retreat leave ~1e-7; 1e-5 keeps an order of headroom
    assert spectral.scale == pytest.approx(root, rel=1e-5)
    # the LMI answer keeps the certificate margin 1/(2κ) (~1e-5 relative here): 1e-4 between the two
    assert spectral.scale == pytest.approx(lmi.scale, rel=1e-4)
    assert spectral.scale >= root * (1 - 1e-9)        # feasible side (1e-9: brentq's xtol relative to ~0.4)
    assert spectral.verification.bracket.agrees


def test_max_droop_same_as_lmi_and_brentq(spec):
    lmi, spectral = max_droop(spec, formulation="lmi"), max_droop(spec, formulation="spectral")
    assert in_verify_model(lmi) == in_verify_model(spectral) == "solved"

    def margin(k):
        sp = spec
        for name, m0 in (("DG1", 0.005), ("DG2", 0.0025)):
            sp = sp.replace(f"dgs.{name}.m", k * m0)
        return _worst(sp)

    root = brentq(margin, 1.0, 10.0, xtol=1e-12)
    assert spectral.scale == pytest.approx(root, rel=1e-5)    # as for min-Z: exact rows, IPOPT tolerance
    assert spectral.scale == pytest.approx(lmi.scale, rel=1e-4)  # the LMI certificate margin ~1e-5
    assert spectral.scale <= root * (1 + 1e-9)


def _fleet(N: int) -> object:
    """N distinct DGs on one bus (no count aggregation): 3N - 1 reduced states, damping floor 0.1."""
    return bus_fleet_spec(N)


def test_per_dg_min_z_on_eight_dgs_is_a_verified_minimum():
    sp = _fleet(8)
    r = min_z(sp)                                     # auto: 23 states, above LMI_MAX_STATES
    # the outcome, whichever formulation auto ended with (spectral, or ssa where its rows stall: the
    # choice itself is tested in test_formulation_choice_and_validation)
    assert in_verify_model(r) == "solved" and r.verification.eigenvalues and r.verification.certificate
    assert r.solver["states"] == 23
    assert _worst(r.spec) >= 0
    assert _worst(r.spec.scale("dgs.*.coupling.Z", 0.98)) < 0      # 2 % smaller violates: a minimum


def test_impossible_damping_is_infeasible_with_spectral(spec):
    r = min_z(spec.replace("constraints.min_damping_ratio", 0.9), formulation="spectral")
    assert r.status == "infeasible"
    assert "constraints.min_damping_ratio" in r.reason


def test_formulation_choice_and_validation(tmp_path, capsys):
    assert choose_formulation("auto", LMI_MAX_STATES) == "lmi"
    assert choose_formulation("auto", LMI_MAX_STATES + 1) == "spectral"
    assert choose_formulation("auto", 23, variables=8) == "spectral"     # the 8-DG per-DG min-Z above
    assert choose_formulation("lmi", 100) == "lmi"
    bad = tmp_path / "bad.yaml"
    bad.write_text(PROBLEM.read_text().replace("\ndesign:", "\ndesign:\n  formulation: fast", 1))
    assert run(["min-Z", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "design.formulation" in err and len(err.strip().splitlines()) == 1
