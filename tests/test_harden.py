"""Hardening (issue 12): loader budgets, physics guards, sweep crossings on wide grids, atomic report
sets under interruption, quiet signals. Subprocesses only where a real process is needed (signals).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from lvmg_design.spec import parse_spec
from tests.conftest import ROOT, TWO_DG

PY = sys.executable
GOOD_TEXT = TWO_DG.read_text()


# -- loader --------------------------------------------------------------------------------------


def test_alias_bomb_refused_before_expanding():
    from lvmg_design.yamlload import load_yaml

    levels = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    levels += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    text = "\n".join(levels) + "\n"          # 1e9 leaves once expanded, 0.6 kB as written
    t0 = time.process_time()
    with pytest.raises(SpecError, match="aliases"):
        load_yaml(text)
    # measured, not expanded: a few hundred nodes visited (generous bound against a 60 s hang)
    assert time.process_time() - t0 < 2.0


def test_aliases_within_the_budget_still_work():
    spec = parse_spec(GOOD_TEXT.replace("m: 0.001, n: 0.001, coupling: {Z: 0.5, theta: 22.5 deg}}",
                                        "m: &m 0.001, n: 0.001, coupling: &c {Z: 0.5, theta: 22.5 deg}}", 1)
                      .replace("{name: DG2, m: 0.001", "{name: DG2, m: *m"))
    assert spec.dgs[1].m == 0.001


def test_duplicate_keys_rejected_at_any_depth():
    with pytest.raises(SpecError, match=r"duplicate key 'R' \(also on line 1\)"):
        parse_spec("x: {R: 1, R: 2}\n")


def test_error_line_capped():
    err = SpecError([(f"f{i}", "x" * 5000) for i in range(50)], source="s.yaml")
    assert len(err.one_line()) <= 1500
    assert "50 problems" in err.one_line()


# -- physics guards ------------------------------------------------------------------------------


def test_trivial_root_refused_in_every_model_path():
    from lvmg_design.analysis import analyze

    data = yaml.safe_load(GOOD_TEXT)
    data["loads"] = [{"name": "short", "R": 1e-4}]
    spec = parse_spec(yaml.safe_dump(data))
    with pytest.raises(InfeasibleOperatingPoint, match="short circuit"):
        analyze(spec, equilibrium="exact")
    data["dgs"][0]["count"] = 3                  # the fleet (class) path
    with pytest.raises(InfeasibleOperatingPoint, match="short circuit"):
        analyze(parse_spec(yaml.safe_dump(data)), equilibrium="exact")


def test_trivial_root_is_infeasible_in_a_study():
    from lvmg_design.study import run_study

    data = yaml.safe_load(GOOD_TEXT)
    data["loads"] = [{"name": "short", "R": 1e-4}]
    data["tolerances"] = {"dgs.*.m": 0.1}
    res = run_study(parse_spec(yaml.safe_dump(data)), 20, seed=0).to_dict(per_sample=False)
    assert res["passed"] == 0 and res["infeasible"] == 20


def test_zero_spectrum_never_stable():
    from lvmg_design.safety import check_spectrum

    A = np.diag([-30.0, -30.0, -1.0])
    check_spectrum(np.linalg.eigvals(A), A)                 # consistent: accepted
    with pytest.raises(SolverFailure, match="trace"):
        check_spectrum(np.zeros(3), A)                      # a lost spectrum of tr A = -61
    with pytest.raises(SolverFailure, match="not finite"):
        check_spectrum([complex("nan")], None)
    with pytest.raises(SolverFailure, match="not finite"):
        check_spectrum([-1.0, -2.0], np.array([[np.inf, 0], [0, -2.0]]))


def test_extreme_but_valid_impedance_gives_a_verdict_or_a_reason(run_cli, tmp_path):
    # Z at the bottom of its accepted range: a trustworthy verdict (finite, trace-consistent
    # spectrum) or exit 1 with a reason -- never an internal error, never exit 2
    data = yaml.safe_load(GOOD_TEXT)
    for d in data["dgs"]:
        d["coupling"]["Z"] = 1e-9
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    code, out, err = run_cli("check", p)
    assert code in (0, 1), err
    assert "internal error" not in err and "Traceback" not in err
    code, out, err = run_cli("analyze", p, "--json")
    if code == 0:
        import json

        for sc in json.loads(out)["scenarios"]:
            eig = [complex(e["re"], e["im"]) for e in sc["eigenvalues"] if not e.get("structural")]
            assert any(abs(e) > 0 for e in eig)


def test_network_dynamic_without_load_has_no_nan_share(run_cli, tmp_path):
    data = yaml.safe_load(GOOD_TEXT)
    data["loads"] = []
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    code, out, err = run_cli("analyze", p, "--model", "network-dynamic")
    import re

    assert code == 0, err
    assert "no load power" in out
    assert not re.search(r"\bnan\b", out + err)


# -- sweep crossings -----------------------------------------------------------------------------


def test_crossing_to_1e6_relative_on_a_wide_linear_grid(two_dg):
    from lvmg_design.analysis import analyze
    from lvmg_design.sweep import sweep

    res = sweep(two_dg, "dgs.*.m", 1e-4, 1e6, 41)
    (c,) = [c for c in res.crossings if c.constraint is None]
    # independent check by brute-force bracketing: the spectral abscissa changes sign within
    # ±1e-6 relative of the reported root (the contract's accuracy)
    def alpha(v):
        return analyze(two_dg.replace("dgs.*.m", v)).scenarios[0].modal.critical.re

    assert alpha(c.value * (1 - 1e-6)) < 0 < alpha(c.value * (1 + 1e-6))
    # and the same root as a fine log grid (both located to 1e-6 relative)
    log = sweep(two_dg, "dgs.*.m", 1e-3, 1e-1, 11, log=True)
    assert c.value == pytest.approx(log.crossings[0].value, rel=2e-6)   # two 1e-6 locations
    assert c.value == pytest.approx(0.008900877, rel=1e-6)


# -- atomic report sets under interruption -------------------------------------------------------

CHILD = textwrap.dedent("""
    import os, sys, time
    marker, pause_at = sys.argv[1], int(sys.argv[2])
    sys.argv = ["lvmg-design", *sys.argv[3:]]
    real = os.replace
    calls = []

    def replace(src, dst):
        real(src, dst)
        if ".lvmg-report-" in str(src) and os.sep + "new" + os.sep in str(src):
            calls.append(dst)
            if len(calls) == pause_at:          # between two renames of the commit: wait for "go"
                open(marker, "w").close()
                t0 = time.monotonic()
                while not os.path.exists(marker + ".go") and time.monotonic() - t0 < 30:
                    time.sleep(0.01)

    os.replace = replace
    from lvmg_design.cli import main
    main()
""")


def _inodes(folder: Path) -> dict[str, int]:
    return {p.name: p.stat().st_ino for p in folder.iterdir() if not p.name.startswith(".")}


def _set_state(before: dict[str, int], after: dict[str, int]) -> str:
    """'old' if every artefact is the old one, 'new' if every one was replaced, else 'mixed'."""
    assert before.keys() <= after.keys(), (before, after)
    same = [after[k] == before[k] for k in before]
    return "old" if all(same) else "new" if not any(same) else "mixed"


def _child(tmp_path: Path, pause_at: int, target: Path, *argv: str) -> tuple[subprocess.Popen, Path]:
    marker = tmp_path / "marker"
    marker.unlink(missing_ok=True)
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    p = subprocess.Popen([PY, str(script), str(marker), str(pause_at), *argv, "--report", str(target)],
                         cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not marker.exists():
        assert p.poll() is None, p.stderr.read().decode()
        assert time.monotonic() < deadline, "the report writer never reached its commit"
        time.sleep(0.02)
    return p, marker


@pytest.fixture
def old_report(tmp_path):
    from lvmg_design.cli import run

    out = tmp_path / "rep"
    assert run(["check", str(TWO_DG), "--report", str(out) + "/"]) == 0   # xlsx + csv folder + md + PNGs
    folder = out / "parametric-two-dg"
    return folder, _inodes(folder)


def test_sigterm_between_renames_completes_the_new_set(tmp_path, old_report):
    folder, before = old_report
    p, marker = _child(tmp_path, 2, folder.parent, "check", str(TWO_DG))
    p.send_signal(signal.SIGTERM)          # held back during the renames, delivered right after
    time.sleep(0.2)
    Path(str(marker) + ".go").touch()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    assert b"Traceback" not in err
    assert _set_state(before, _inodes(folder)) == "new"
    assert not [q for q in folder.iterdir() if q.name.startswith(".lvmg-")]


def test_sigkill_between_renames_is_finished_by_the_next_run(tmp_path, old_report):
    from lvmg_design.report.atomic import recover

    folder, before = old_report
    p, _ = _child(tmp_path, 2, folder.parent, "check", str(TWO_DG))
    p.kill()
    p.communicate(timeout=60)
    assert _set_state(before, _inodes(folder)) == "mixed"      # what SIGKILL leaves, until ...
    done = recover(folder)                                     # ... the next report write runs this
    assert done and "finished" in done[0]
    assert _set_state(before, _inodes(folder)) == "new"
    assert not [q for q in folder.iterdir() if q.name.startswith(".lvmg-")]


def test_error_between_renames_restores_the_old_set(tmp_path, old_report, monkeypatch, run_cli):
    import lvmg_design.report.atomic as atomic

    folder, before = old_report
    real = os.replace
    calls = []

    def failing(src, dst):
        if ".lvmg-report-" in str(src) and f"{os.sep}new{os.sep}" in str(src):
            calls.append(dst)
            if len(calls) == 3:
                raise OSError(28, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing)
    code, out, err = run_cli("check", TWO_DG, "--report", str(folder.parent) + "/")
    monkeypatch.setattr(atomic.os, "replace", real)
    assert code == 2 and "--report" in err and "No space left" in err, err
    assert _set_state(before, _inodes(folder)) == "old"
    assert not [q for q in folder.iterdir() if q.name.startswith(".lvmg-")]


def test_sigterm_while_rendering_leaves_no_staging_folder(tmp_path):
    out = tmp_path / "rep"
    out.mkdir()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    p = subprocess.Popen([str(Path(PY).parent / "lvmg-design"), "sweep", str(TWO_DG), "--param", "dgs.*.m",
                          "--from", "1e-3", "--to", "1e-1", "--steps", "30", "--log", "--report", str(out / "s.md")],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not any(q.name.startswith(".lvmg-report-") for q in out.iterdir()):
        if p.poll() is not None:
            pytest.skip("the writer finished before it could be interrupted")
        assert time.monotonic() < deadline
        time.sleep(0.005)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert b"Traceback" not in err
    assert not [q for q in out.iterdir() if q.name.startswith(".lvmg-")]
    names = sorted(q.name for q in out.iterdir())
    assert names == [] or "s.md" in names          # nothing, or (signal after the commit) the whole set


@pytest.fixture(scope="module")
def interpreter_start():
    """Seconds the bare interpreter needs to start (its own ``site`` import, before any package code).

    An interrupt inside that window is Python's own (a traceback from ``site``) and not covered;
    the delays below start after it, measured on the machine as loaded now.
    """
    t0 = time.monotonic()
    subprocess.run([PY, "-c", "pass"], check=True)
    return time.monotonic() - t0


@pytest.mark.parametrize("delay", [0.05, 0.2, 0.5])
def test_ctrl_c_during_start_up_prints_no_traceback(delay, interpreter_start):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    p = subprocess.Popen([str(Path(PY).parent / "lvmg-design"), "check", str(TWO_DG)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(interpreter_start + delay)       # inside the imports of numpy, pydantic, click ...
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert b"Traceback" not in err, err.decode()
    assert p.returncode in (0, 1, 130), (p.returncode, err)
