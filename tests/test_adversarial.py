"""What an adversarial re-run found (issue 21, item 4): internal errors, contract slips, budgets and
round-off verdicts. Each test failed before its fix. Signals: ``tests/test_interrupts.py``.
"""

from __future__ import annotations

import os
import stat

import pytest
import yaml

from lvmg_design.errors import SpecError
from lvmg_design.spec import parse_spec
from tests.conftest import PROBLEMS, TWO_DG

MIN_Z = PROBLEMS / "paper_min_z.yaml"
DETAILED = PROBLEMS / "paper_detailed.yaml"


def _write(tmp_path, data: dict, name: str = "s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


# -- internal errors -----------------------------------------------------------------------------


def test_a_300_character_spec_name_gets_a_default_report(run_cli, tmp_path, monkeypatch):
    data = yaml.safe_load(TWO_DG.read_text())
    data["name"] = "x" * 300
    p = _write(tmp_path, data)
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli("check", p, "--report", "default")
    assert code == 0, err
    (folder,) = (tmp_path / "reports").iterdir()
    assert len(folder.name) <= 96 and folder.name.startswith("x" * 50)    # cut, with a hash of the whole name
    assert (folder / "check.md").exists() and (folder / "check.xlsx").exists()
    data["name"] = "x" * 299 + "y"          # another long name: another folder (the hash differs)
    code, _, err = run_cli("check", _write(tmp_path, data), "--report", "default")
    assert code == 0, err
    assert len(list((tmp_path / "reports").iterdir())) == 2


@pytest.mark.parametrize(("option", "suffix"), [("--write-spec", ".yaml"), ("--report", ".md"), ("--report", "/")])
def test_a_file_name_too_long_is_refused_before_work(run_cli, tmp_path, option, suffix):
    target = tmp_path / ("y" * 300 + suffix)
    command = "min-Z" if option == "--write-spec" else "check"
    spec = MIN_Z if option == "--write-spec" else TWO_DG
    code, out, err = run_cli(command, spec, option, str(target))
    assert code == 2, (out, err)
    assert err.startswith(f"lvmg-design: {option}:") and "255" in err and err.count("\n") == 1, err
    assert out == ""                        # refused before work: nothing computed, nothing printed


def test_min_z_of_a_single_dg_is_a_real_answer(tmp_path):
    from lvmg_design.analysis import analyze
    from lvmg_design.check import check
    from lvmg_design.design import min_z

    data = yaml.safe_load(MIN_Z.read_text())
    data["dgs"] = [{k: v for k, v in data["dgs"][0].items() if k != "node"}]
    data["loads"] = [{"name": "load1", "R": 47, "X": 56.5}]
    data["lines"] = []
    spec = parse_spec(yaml.safe_dump(data))
    res = min_z(spec)
    assert res.status == "solved", res.reason
    (dg,) = res.dgs
    lo = spec.design.min_Z.bounds.Z[0]
    # independent check: the answer meets the constraints in the verification model, and since it sits
    # on its lower bound nothing smaller is allowed -- the bound is the minimum (1e-9: the bound is
    # written back exactly, up to the R/X round trip)
    assert dg["Z"] == pytest.approx(lo, rel=1e-9)
    verdict = check(res.spec, model=res.verify_model, factors=False)
    assert verdict.passed
    assert analyze(res.spec, model=res.verify_model).scenarios[0].modal.stable


def test_sdp_certificate_of_one_and_zero_states_is_closed_form():
    import numpy as np

    from lvmg_design.certify import sdp_certificate

    assert sdp_certificate(np.array([[-3.0]])).passed is True
    assert sdp_certificate(np.array([[0.5]])).passed is False
    assert sdp_certificate(np.zeros((0, 0))).passed is True


# -- contract slips ------------------------------------------------------------------------------


def test_a_quoted_star_is_a_name_not_a_wildcard(two_dg):
    from lvmg_design.paths import join_path, split_path

    assert len(two_dg.get("loads.*.P")) == len(two_dg.loads)
    with pytest.raises(SpecError, match=r"no loads item named '\*'"):
        two_dg.get('loads["*"].P')
    with pytest.raises(SpecError, match=r"no dgs item named '\*'"):
        two_dg.replace('dgs."*".m', 0.002)
    assert join_path(split_path('loads["*"].P')) == 'loads["*"].P'
    assert join_path(split_path("loads.*.P")) == "loads.*.P"


def test_a_quoted_star_names_an_item_called_star():
    data = yaml.safe_load(TWO_DG.read_text())
    data["loads"] = [{**data["loads"][0], "name": "*"}, {**data["loads"][0], "name": "other", "P": 99.0}]
    spec = parse_spec(yaml.safe_dump(data))
    new = spec.replace('loads["*"].P', 12.0)
    assert [ld.P for ld in new.loads] == [12.0, 99.0]          # only the load called *


def test_tradeoff_to_out_of_range_names_the_option(run_cli):
    code, out, err = run_cli("tradeoff", MIN_Z, "--to", "1e300")
    assert code == 2
    assert err.startswith("lvmg-design: --to:"), err
    code, out, err = run_cli("tradeoff", MIN_Z, "--from", "1e-300")
    assert code == 2 and err.startswith("lvmg-design: --from:"), err


def test_written_spec_has_the_mode_an_ordinary_write_gives(tmp_path):
    from lvmg_design.report.spec_file import write_spec_file

    old = os.umask(0o022)
    try:
        new = write_spec_file(tmp_path / "new.yaml", "a: 1\n")
        assert stat.S_IMODE(new.stat().st_mode) == 0o644          # 0666 less the umask, as open() gives
        kept = tmp_path / "kept.yaml"
        kept.write_text("old\n")
        kept.chmod(0o640)
        write_spec_file(kept, "a: 2\n")
        assert stat.S_IMODE(kept.stat().st_mode) == 0o640          # an existing file keeps its mode
        assert kept.read_text() == "a: 2\n"
        os.umask(0o077)
        assert stat.S_IMODE(write_spec_file(tmp_path / "private.yaml", "a: 3\n").stat().st_mode) == 0o600
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.yaml", "new.yaml", "private.yaml"]


@pytest.mark.parametrize(("spec", "param", "model"), [
    (DETAILED, "dgs.*.inner.Kiv", "simplified"),
    (DETAILED, "dgs.*.inner.Kpc", "network-dynamic"),
    (MIN_Z, "lines.*.R", "simplified"),
])
def test_sweep_of_a_field_the_model_does_not_use_is_refused(run_cli, spec, param, model):
    code, out, err = run_cli("sweep", spec, "--param", param, "--from", "1", "--to", "2", "--steps", "3",
                             "--model", model)
    assert code == 2, out
    assert err.startswith(f"lvmg-design: --param {param}:") and model in err, err


def test_sweep_of_an_inner_field_in_the_detailed_model_moves_the_spectrum(detailed_spec):
    from lvmg_design.sweep import sweep

    res = sweep(detailed_spec, "dgs.*.inner.Kiv", 100.0, 500.0, 3, model="detailed")
    crit = [p.critical.real for p in res.points]
    assert max(crit) - min(crit) > 0.1          # not flat: the detailed model uses Kiv (measured ~1.5 1/s)


@pytest.fixture
def detailed_spec():
    from lvmg_design.spec import load_spec

    return load_spec(DETAILED)
