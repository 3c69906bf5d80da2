"""``min-Z`` / ``max-droop --write-spec PATH``: the designed spec as YAML, read back to the same design.

The independent check is the round trip through the other commands: the written file is loaded by
``load_spec`` and ``check`` in the verification model passes on it, with the designed values
exactly those of the design's JSON.
"""

import json
from pathlib import Path

import pytest
import yaml

from lvmg_design.spec import load_spec

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper_min_z.yaml"


def test_designed_spec_round_trips_and_passes_check(run_cli, tmp_path):
    out = tmp_path / "designed.yaml"
    code, stdout, _ = run_cli("min-Z", PAPER, "--json", "--write-spec", out)
    assert code == 0
    design = json.loads(stdout)
    assert design["status"] in ("solved", "feasible")
    text = out.read_text(encoding="utf-8")
    assert text.startswith("# Designed by: lvmg-design min-Z")
    spec = load_spec(out)
    for row in design["dgs"]:
        # written with YAML's shortest repr of the float: the value read back is the same double
        assert spec.get(f"dgs.{row['name']}.coupling.Z")[0] == pytest.approx(row["Z"], rel=1e-12)
    code, stdout, _ = run_cli("check", out, "--model", design["verify_model"], "--json")
    assert code == 0, stdout
    # the design sits on the boundary of the verification model; the check only needs its own verdict
    assert json.loads(stdout)["pass"] is True


def test_write_spec_refuses_a_wrong_suffix_before_work(run_cli, tmp_path):
    out = tmp_path / "designed.txt"
    code, _, err = run_cli("min-Z", PAPER, "--write-spec", out)
    assert code == 2
    assert err.strip().count("\n") == 0 and "--write-spec" in err and ".yaml" in err
    assert not out.exists()


def test_no_spec_written_for_a_design_that_is_not_verified(run_cli, tmp_path):
    data = yaml.safe_load(PAPER.read_text(encoding="utf-8"))
    data.setdefault("design", {}).setdefault("min_Z", {})["bounds"] = {"Z": [0.01, 0.02]}
    data["design"]["verify_model"] = "simplified"
    spec = tmp_path / "tight.yaml"
    spec.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "designed.yaml"
    code, _, err = run_cli("min-Z", spec, "--write-spec", out)
    assert code == 1
    assert not out.exists()
    assert "not written" in err


def test_write_spec_under_a_file_is_refused_before_work(run_cli, tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x", encoding="utf-8")
    code, _, err = run_cli("min-Z", PAPER, "--write-spec", blocker / "designed.yaml")
    assert code == 2
    assert err.strip().count("\n") == 0 and "--write-spec" in err and "not a folder" in err
