"""``study`` and ``design.robust`` with secondary loops and voltage-dependent loads (issue 22, docs/loads2.md).

Such specs take the per-sample path: every sample's spec through check's exact path. The reference
here is independent of the study's code: each sample's spec is rebuilt in the test by editing the
spec document with the drawn factors (not through ``study.sample_spec``) and checked with ``check``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.check import check
from lvmg_design.spec import parse_spec
from lvmg_design.study import run_study
from tests.conftest import json_in_verify_model

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_test_microgrid.yaml"
SECONDARY = {"frequency": {"ki": 2.0}, "voltage": {"ki": 1.0}}
# the nominal slowest decay of this spec is ~1.026 1/s (the restoration mode); a floor just under it
# puts the samples of the tolerance box on both sides of the verdict
FLOOR = 1.0255


def _doc(tolerances: dict) -> dict:
    d = yaml.safe_load(PAPER.read_text())
    d["secondary"] = SECONDARY
    for ld in d["loads"]:
        ld["model"] = {"z": 0.5, "p": 0.5}          # 50 % constant power
    d["constraints"] = {"min_decay_rate": FLOOR}
    d["tolerances"] = tolerances
    return d


def _sample_doc(d: dict, factors: dict[str, float]) -> dict:
    """The sample's spec document, built by hand: m of every DG and load1's constant-power share."""
    d = json.loads(json.dumps(d))
    d.pop("tolerances")
    nominal = parse_spec(yaml.safe_dump(d))           # m in SI (the file may give it with a unit)
    for dg, nom in zip(d["dgs"], nominal.dgs, strict=True):
        f = factors.get(f"dgs.{dg['name']}.m")
        if f is not None:
            dg["m"] = float(nom.m) * float(f)
    for ld in d["loads"]:
        f = factors.get(f"loads.{ld['name']}.model.p")
        if f is not None:
            p = ld["model"]["p"] * float(f)
            ld["model"] = {"z": 1.0 - p, "p": p}     # the share taken from z (the path setter's rule)
    return d


def test_study_verdicts_equal_check_of_every_sampled_spec():
    d = _doc({"dgs.*.m": 0.6, "loads.load1.model.p": 0.5})
    st = run_study(parse_spec(yaml.safe_dump(d)), 8, seed=3)
    assert 0 < st.passed.sum() < st.samples          # the floor splits the box (else the test proves little)
    for k in range(st.samples):
        factors = st.sample_dict(k)["factors"]
        ref = check(parse_spec(yaml.safe_dump(_sample_doc(d, factors))), factors=False)
        assert bool(st.passed[k]) == ref.passed
        crit = ref.analysis.scenarios[0].modal.critical
        # the same equations solved the same way on an equal spec: agreement to rounding
        assert st.values["abscissa"][k, 0] == pytest.approx(crit.re, rel=1e-9, abs=1e-12)
        margin = ref.scenarios[0].check.margins["decay (1/s)"]
        assert st.values["decay"][k, 0] == pytest.approx(margin, rel=1e-9, abs=1e-12)


def test_tolerance_on_the_constant_power_share_moves_the_share():
    d = _doc({"loads.load1.model.p": 0.4})
    st = run_study(parse_spec(yaml.safe_dump(d)), 4, seed=0, model="network-dynamic")
    f = st.factors[:, 0]
    assert np.all(np.abs(f - 1.0) <= 0.4) and np.ptp(f) > 0
    for k in range(st.samples):
        ref = check(parse_spec(yaml.safe_dump(_sample_doc(d, {"loads.load1.model.p": f[k]}))),
                    model="network-dynamic", factors=False)
        crit = ref.analysis.scenarios[0].modal.critical
        # as above: the same computation on an equal spec
        assert st.values["abscissa"][k, 0] == pytest.approx(crit.re, rel=1e-9, abs=1e-12)
    # the share changes the critical mode (the samples are not all the nominal spec)
    assert np.ptp(st.values["abscissa"][:, 0]) > 0


def test_a_share_box_outside_zero_one_exits_2_naming_the_tolerance(tmp_path, run_cli):
    d = _doc({"loads.load1.model.p": 0.5})
    d["loads"][0]["model"] = {"z": 0.2, "p": 0.8}     # p up to 1.2: z = -0.2 at that corner
    path = tmp_path / "box.yaml"
    path.write_text(yaml.safe_dump(d))
    code, _, err = run_cli("study", str(path), "--samples", "4")
    assert code == 2 and "tolerances.loads.load1.model.p" in err and "corner" in err and "Traceback" not in err


def test_the_time_budget_refuses_before_work_with_the_estimate(tmp_path, run_cli, monkeypatch):
    d = _doc({"dgs.*.m": 0.1})
    path = tmp_path / "budget.yaml"
    path.write_text(yaml.safe_dump(d))
    monkeypatch.setenv("LVMG_MAX_SECONDS", "5")
    # 1000 samples at >= 0.04 s each (limits.PER_SAMPLE_BASE) is at least 40 s: over a 5 s budget
    code, _, err = run_cli("study", str(path), "--samples", "1000")
    assert code == 2 and "--samples" in err and "LVMG_MAX_SECONDS" in err and "Traceback" not in err


def test_batches_do_not_change_the_numbers():
    """A local run and a Dask run evaluate the same fixed batches: the cut must not matter either."""
    from lvmg_design.study import evaluate_batch

    d = _doc({"dgs.*.m": 0.6})
    st = run_study(parse_spec(yaml.safe_dump(d)), 23, seed=5)      # batches of 20 and 3
    whole = evaluate_batch(st.problem, st.factors)
    np.testing.assert_array_equal(whole["abscissa"], st.values["abscissa"])


def test_robust_min_z_with_the_loops_meets_every_corner_by_check(tmp_path, run_cli):
    """``min-Z --robust`` takes the per-sample path; its design is checked at every vertex of the box by
    ``check`` of hand-built specs (m scaled in the document), independent of the design's own search."""
    import itertools

    d = _doc({"dgs.*.m": 0.1})
    d["constraints"] = {"min_damping_ratio": 0.1}      # binds near the nominal min-Z answer (ζ ~ 0.17 today)
    d["design"] = {"verify_model": "simplified"}
    path, out_spec = tmp_path / "rb.yaml", tmp_path / "designed.yaml"
    path.write_text(yaml.safe_dump(d))
    code, out, err = run_cli("min-Z", str(path), "--robust", "--certificate-samples", "50", "--json",
                             "--write-spec", str(out_spec))
    assert "Traceback" not in err
    doc = json.loads(out)
    # verify_model: simplified; a network-dynamic rejection makes it optimistic (issue 25): its own verdict
    assert json_in_verify_model(doc, code) == "solved" and doc["robust"]["robust"]
    # the nominal design does not meet the whole box (else robustness was free and the test proves little)
    assert doc["robust"]["nominal"]["probability"] < 1.0
    # the designed couplings from the document (--write-spec writes only a design every check accepts)
    designed = json.loads(json.dumps(d))
    for dg, row in zip(designed["dgs"], doc["dgs"], strict=True):
        dg["coupling"] = {"Z": row["Z"], "theta": row["theta"]}
    designed.pop("tolerances", None)
    for signs in itertools.product((0.9, 1.1), repeat=2):
        corner = _sample_doc({**designed, "tolerances": {}},
                             {f"dgs.{dg['name']}.m": s for dg, s in zip(designed["dgs"], signs, strict=True)})
        assert check(parse_spec(yaml.safe_dump(corner)), factors=False).passed, signs


def test_a_tolerance_on_a_zero_share_is_said_to_vary_nothing():
    d = _doc({"loads.*.model.i": 0.3})               # both loads have i = 0
    st = run_study(parse_spec(yaml.safe_dump(d)), 2, seed=0)
    assert any("varies nothing" in n and "loads.load1.model.i" in n for n in st.notes)
