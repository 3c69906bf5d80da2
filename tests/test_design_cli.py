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
    assert doc["status"] == "solved" and doc["model"] == "simplified"
    for d in doc["dgs"]:
        assert {"name", "Z", "theta", "R", "L", "m", "n"} <= set(d)
    assert {"re", "im", "damping_ratio"} <= set(doc["critical"])
    assert doc["verification"]["eigenvalues"] is True and doc["verification"]["certificate"] is True
    assert doc["scale"] > 1.0                 # the spec's own droop is not the largest one allowed


def test_infeasible_exits_1_with_reason(capsys):
    code = cli.run(["min-Z", PROBLEM, "--json", "--min-damping", "0.9"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 1
    assert doc["status"] == "infeasible"
    assert "constraints.min_damping_ratio" in doc["reason"] and "scenario" in doc["reason"]


def test_bad_override_exits_2(capsys):
    code = cli.run(["min-Z", PROBLEM, "--min-damping", "1.5"])
    err = capsys.readouterr().err
    assert code == 2
    assert "constraints.min_damping_ratio" in err and len(err.strip().splitlines()) == 1
