"""The analyze command: JSON contract fields, options and exit codes."""

from __future__ import annotations

import json

from tests.conftest import PROBLEMS

PAPER = PROBLEMS / "paper_test_microgrid.yaml"


def test_analyze_json_has_contract_fields(run_cli):
    code, out, err = run_cli("analyze", PAPER, "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    for key in ("name", "model", "equilibrium_method", "scenarios"):
        assert key in doc
    assert doc["model"] == "simplified" and doc["equilibrium_method"] == "analytic"
    sc = doc["scenarios"][0]
    for key in ("name", "equilibrium", "eigenvalues", "modes", "critical", "stable"):
        assert key in sc
    assert {"frequency", "V_L", "dgs"} <= set(sc["equilibrium"])
    assert {"name", "P", "Q", "E"} <= set(sc["equilibrium"]["dgs"][0])
    assert len(sc["eigenvalues"]) == 6            # 3N, the structural zero included
    assert sum(1 for e in sc["eigenvalues"] if e.get("structural")) == 1
    assert {"re", "im", "damping_ratio", "frequency_hz", "participation"} <= set(sc["modes"][0])
    for m in sc["modes"]:
        # participation factors are normalised per mode (1e-9: round-off of the sum)
        assert abs(sum(m["participation"].values()) - 1.0) < 1e-9
    assert {"re", "im", "damping_ratio"} <= set(sc["critical"])
    assert sc["stable"] is True


def test_analyze_human_output(run_cli):
    code, out, _ = run_cli("analyze", PAPER)
    assert code == 0
    assert "P (W)" in out and "Re λ (1/s)" in out and "stable" in out


def test_infeasible_analytic_exits_1_and_auto_falls_back(tmp_path, run_cli):
    text = PAPER.read_text().replace("coupling: {R: 0.19, L: 1.57 mH}", "coupling: {R: 0.5, L: 0}")
    path = tmp_path / "resistive.yaml"
    path.write_text(text)
    code, out, err = run_cli("analyze", path, "--equilibrium", "analytic")
    assert code == 1 and out == ""
    assert "DG2 cannot deliver" in err and "--equilibrium exact" in err
    assert len(err.strip().splitlines()) == 1
    code, out, err = run_cli("analyze", path, "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["equilibrium_method"] == "exact" and doc["warnings"]


def test_equilibrium_option_overrides_spec(run_cli):
    code, out, _ = run_cli("analyze", PAPER, "--equilibrium", "exact", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["equilibrium_method"] == "exact"
    assert doc["scenarios"][0]["equilibrium"]["residual"] < 1e-9


def test_bad_options_exit_2(run_cli):
    for argv in (["analyze", PAPER, "--model", "fancy"], ["analyze", PAPER, "--bogus"], ["analyze"],
                 ["frobnicate", PAPER]):
        code, out, err = run_cli(*argv)
        assert code == 2, argv
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_console_script_entry_point():
    """The installed command runs as a process (exit code and stdout through the real entry point)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "lvmg_design", "analyze", str(PAPER), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["scenarios"][0]["stable"] is True


def test_bad_options_of_other_commands_exit_2_naming_the_option(run_cli):
    cases = [
        (["study", PROBLEMS / "paper_tolerance_study.yaml", "--samples", "0"], "--samples"),
        (["min-Z", PROBLEMS / "paper_min_z.yaml", "--report", "x.pdf"], "--report"),
        (["simulate", PAPER, "--plot", "x.jpg"], "--plot"),
        (["simulate", PAPER, "--t-end", "-1"], "--t-end"),
    ]
    for argv, option in cases:
        code, out, err = run_cli(*argv)
        assert code == 2 and out == "", argv
        assert option in err and len(err.strip().splitlines()) == 1, err
