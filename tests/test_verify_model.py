"""The verification model follows the data (issue 25).

Where ``design.verify_model`` is not given, a design is verified in the most faithful model the spec
supports: ``detailed`` where every DG has ``inner:`` data, ``network-dynamic`` otherwise. A design that a
more faithful model rejects is ``optimistic`` (exit 1), naming that model, never ``solved`` beside a
warning. The verdicts are checked independently: the written spec goes through ``check`` in the model
the design claims to meet the constraints in.
"""

import json
from pathlib import Path

import pytest
import yaml

from lvmg_design.design.fidelity import continuation_models, default_verify_model, verification_model
from lvmg_design.spec import _validate, load_spec

ROOT = Path(__file__).resolve().parents[1]
DETAILED = ROOT / "problems" / "paper_detailed.yaml"
MIN_Z = ROOT / "problems" / "paper_min_z.yaml"
#: the case of the issue: designed with the simplified model, ζ ≥ 0.1, Re λ ≤ −5 1/s
FLOORS = ("--model", "simplified", "--min-damping", "0.1", "--min-decay", "5")


def _with_verify_model(tmp_path, model: str) -> Path:
    data = yaml.safe_load(DETAILED.read_text())
    data.setdefault("design", {})["verify_model"] = model
    out = tmp_path / f"paper_detailed_{model}.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


def test_default_verify_model_follows_the_inner_data():
    assert default_verify_model(load_spec(DETAILED)).text == "detailed (every DG has inner: data)"
    plain = default_verify_model(load_spec(MIN_Z))
    assert (plain.model, plain.given) == ("network-dynamic", False) and "no DG has inner" in plain.reason
    data = yaml.safe_load(DETAILED.read_text())
    del data["dgs"][1]["inner"]
    mixed = default_verify_model(_validate(data, None))
    assert mixed.model == "network-dynamic" and "DG2" in mixed.reason
    data = yaml.safe_load(DETAILED.read_text())
    data["design"] = {"verify_model": "network-static"}
    given = default_verify_model(_validate(data, None))
    assert (given.model, given.given, given.reason) == ("network-static", True, "design.verify_model")


def test_detailed_without_class_aggregation_stops_at_the_state_budget(monkeypatch):
    """A class fleet whose expanded detailed model exceeds LVMG_MAX_STATES is verified in network-dynamic."""
    data = yaml.safe_load(DETAILED.read_text())
    data["dgs"][0]["count"] = 40
    spec = _validate(data, None)
    monkeypatch.setenv("LVMG_MAX_STATES", "6000")
    assert default_verify_model(spec).model == "detailed"          # 41 units: a few hundred states
    monkeypatch.setenv("LVMG_MAX_STATES", "100")
    low = default_verify_model(spec)
    assert low.model == "network-dynamic" and "LVMG_MAX_STATES" in low.reason and "class aggregation" in low.reason


def test_continuation_goes_through_network_dynamic_into_detailed():
    spec = load_spec(DETAILED)
    vm, reason, _notes = verification_model(spec, "simplified")
    assert (vm, reason) == ("detailed", "every DG has inner: data")
    assert continuation_models(spec, "simplified", vm) == ["simplified", "network-dynamic", "detailed"]
    assert continuation_models(spec, "network-static", vm) == ["network-static", "network-dynamic", "detailed"]
    assert continuation_models(spec, "network-dynamic", vm) == ["network-dynamic", "detailed"]
    plain = load_spec(MIN_Z)
    assert continuation_models(plain, "simplified", verification_model(plain, "simplified")[0]) == \
        ["simplified", "network-dynamic"]


def test_inner_loop_design_is_verified_in_detailed_by_default(run_cli, tmp_path):
    """The issue's case: solved in detailed, and the written spec passes ``check --model detailed``."""
    written = tmp_path / "designed.yaml"
    code, out, err = run_cli("min-Z", DETAILED, *FLOORS, "--json", "--write-spec", written)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["status"] == "solved"
    assert doc["verify_model"] == doc["model"] == doc["verification"]["model"] == "detailed"
    assert doc["verify_model_reason"] == "every DG has inner: data"
    assert [s["model"] for s in doc["continuation"] if not s["source"].endswith("moved along its ray")][:3] == \
        ["simplified", "network-dynamic", "detailed"]
    assert doc["critical"]["damping_ratio"] >= 0.1 - 1e-9       # the floor, up to the verification's round-off
    # independent: the written spec in the check command, detailed model
    code, out, err = run_cli("check", written, "--model", "detailed", "--min-damping", "0.1",
                             "--min-decay", "5", "--json")
    assert code == 0, err
    assert json.loads(out)["pass"] is True


def test_explicit_weaker_verify_model_ends_optimistic_naming_detailed(run_cli, tmp_path):
    spec = _with_verify_model(tmp_path, "network-dynamic")
    code, out, _err = run_cli("min-Z", spec, *FLOORS, "--json")
    assert code == 1
    doc = json.loads(out)
    assert doc["status"] == "optimistic" and doc["verify_model"] == "network-dynamic"
    assert doc["verify_model_reason"] == "design.verify_model"
    assert "detailed" in doc["reason"]
    det = doc["cross_fidelity"]["detailed"]
    # the rejection is the detailed model's own verdict, not a label: outside the floors there
    assert det["applicable"] and not (det["stable"] and det["meets_constraints"])
    # and the text output says it in the status line and the reason
    code, out, _err = run_cli("min-Z", spec, *FLOORS)
    assert code == 1
    assert out.startswith("min-Z: optimistic") and "verify_model: network-dynamic (design.verify_model)" in out


@pytest.mark.parametrize("command", ["max-droop"])
def test_specs_without_inner_data_behave_as_before(run_cli, command):
    code, out, err = run_cli(command, MIN_Z, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["status"] == "solved" and doc["verify_model"] == "network-dynamic"
    assert doc["verify_model_reason"] == "no DG has inner: data"
    assert [s["model"] for s in doc["continuation"]] == ["simplified", "network-dynamic"]
    code, out, _err = run_cli(command, MIN_Z)
    assert "verify_model: network-dynamic (no DG has inner: data)" in out
