"""min-Z with the network models: the equilibrium (power flow) inside the NLP, answer verified."""

from __future__ import annotations

import json

from lvmg_design.analysis import analyze
from lvmg_design.constraints import evaluate
from lvmg_design.design import min_z
from lvmg_design.design.problems import choose_formulation
from lvmg_design.spec import load_spec
from tests.conftest import PROBLEMS

MIN_Z = PROBLEMS / "paper_min_z.yaml"


def _passes(spec, model):
    res = analyze(spec, model=model, participation=False)
    return all(evaluate(s, spec.constraints, spec.system.E_s, spec.system.w_s).passed for s in res.scenarios)


def _verified_in(spec, model):
    from lvmg_design.spec import _validate

    data = spec.model_dump(by_alias=True, exclude_none=True)
    data["design"]["verify_model"] = model
    return _validate(data, None)


def test_network_static_min_z_is_a_verified_minimum():
    spec = _verified_in(load_spec(MIN_Z), "network-static")
    result = min_z(spec, model="network-static", sdp=False)
    assert result.status == "solved", result.reason
    assert result.solver["formulation"] == "spectral"       # auto picks it for network models
    assert result.equilibrium_method == "power-flow"
    designed = result.spec
    # independent check with the numeric network-static analysis (no NLP involved)
    assert _passes(designed, "network-static")
    dg2 = next(d for d in result.dgs if d["name"] == "DG2")
    smaller = designed.replace("dgs.DG2.coupling.Z", 0.98 * dg2["Z"])
    assert not _passes(smaller, "network-static")             # 2 % smaller violates a floor: a minimum
    # the simplified method is optimistic here: it asks for less coupling on DG2
    simplified = min_z(_verified_in(spec, "simplified"), sdp=False)
    dg2_s = next(d for d in simplified.dgs if d["name"] == "DG2")
    assert dg2["Z"] > dg2_s["Z"]


def test_auto_formulation_by_model():
    assert choose_formulation("auto", 5, "network-dynamic") == "spectral"
    assert choose_formulation("lmi", 5, "network-dynamic") == "lmi"      # an explicit choice is kept


def test_network_dynamic_min_z_cli(run_cli):
    code, out, err = run_cli("min-Z", MIN_Z, "--model", "network-dynamic", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["status"] == "solved" and doc["model"] == "network-dynamic"
    assert doc["verification"]["eigenvalues"] is True and doc["verification"]["certificate"] is True
    assert "cross_fidelity" not in doc       # the re-check is for simplified designs only
