"""min-Z and max-droop on the command line: JSON contract, exit codes, overrides."""

import json
from pathlib import Path

from lvmg_design import cli

PROBLEM = str(Path(__file__).resolve().parents[1] / "problems" / "paper_min_z.yaml")


def test_max_droop_json_contract(capsys):
    code = cli.run(["max-droop", PROBLEM, "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    doc = json.loads(out.out)
    # designed with the simplified model, continued in and verified with network-dynamic (design.verify_model)
    assert doc["status"] == "solved" and doc["model"] == "network-dynamic" and doc["design_model"] == "simplified"
    assert [s["model"] for s in doc["continuation"]] == ["simplified", "network-dynamic"]
    for d in doc["dgs"]:
        assert {"name", "Z", "theta", "R", "L", "m", "n"} <= set(d)
    assert {"re", "im", "damping_ratio"} <= set(doc["critical"])
    assert doc["verification"]["eigenvalues"] is True and doc["verification"]["certificate"] is True
    assert doc["scale"] > 1.0                 # the spec's own droop is not the largest one allowed


def test_infeasible_exits_1_with_reason(tmp_path, capsys):
    # the simplified model alone: zeta >= 0.9 is out of reach there (network-dynamic, whose current modes meet
    # the decay floor only, has a design at that floor: see test_design_continuation.py)
    spec = tmp_path / "simplified_only.yaml"
    spec.write_text(Path(PROBLEM).read_text().replace("\ndesign:", "\ndesign:\n  verify_model: simplified", 1))
    code = cli.run(["min-Z", str(spec), "--json", "--min-damping", "0.9"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1
    assert doc["status"] == "infeasible"
    assert "constraints.min_damping_ratio" in doc["reason"] and "scenario" in doc["reason"]


def test_bad_override_exits_2(capsys):
    code = cli.run(["min-Z", PROBLEM, "--min-damping", "1.5"])
    err = capsys.readouterr().err
    assert code == 2
    assert "constraints.min_damping_ratio" in err and len(err.strip().splitlines()) == 1


def test_design_is_rechecked_with_network_dynamic_and_reported(tmp_path, capsys):
    """A simplified design gets the network-dynamic verdict (JSON, warning, xlsx sheet)."""
    import pandas as pd

    out = tmp_path / "maxdroop.xlsx"
    spec = tmp_path / "simplified_only.yaml"        # verified with the simplified model alone: then re-checked
    spec.write_text(Path(PROBLEM).read_text().replace("\ndesign:", "\ndesign:\n  verify_model: simplified", 1))
    code = cli.run(["max-droop", str(spec), "--json", "--report", str(out)])
    doc = json.loads(capsys.readouterr().out)
    cc = doc["cross_fidelity"]
    assert cc["model"] == "network-dynamic" and cc["applicable"] is True
    assert isinstance(cc["stable"], bool) and cc["message"]
    assert doc["verification"]["network_dynamic"] == bool(cc["stable"] and cc["meets_constraints"])
    if doc["verification"]["network_dynamic"]:
        assert code == 0 and doc["status"] == "solved"
    else:           # the more faithful model rejects it: optimistic (exit 1), naming it, and in plain words
        assert code == 1 and doc["status"] == "optimistic" and "network-dynamic" in doc["reason"]
        assert any("network-dynamic" in w for w in doc["warnings"])
    sheets = pd.read_excel(out, sheet_name=None)
    assert {"Inputs", "Design", "Verification", "Modes", "Cross-check", "Summary", "Meta"} <= set(sheets)
    assert len(sheets["Cross-check"]) == 2                            # both scenarios of the spec
    assert "critical Re λ (1/s)" in sheets["Cross-check"].columns


def test_text_output_of_a_solved_design(capsys):
    # the text path (not --json) formats every section: the continuation, the optimality evidence and the
    # damping rule line (a formatting error there once surfaced only as an internal error)
    code = cli.run(["max-droop", PROBLEM])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert out.out.startswith("max-droop: solved (model network-dynamic")
    for part in ("continuation", "optimality (network-dynamic)", "constraints.damping_modes"):
        assert part in out.out, part
