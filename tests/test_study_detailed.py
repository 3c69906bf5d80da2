"""``study --model detailed`` (issue 14, point 3): the compiled per-sample path of the inner loops."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lvmg_design.errors import SpecError
from lvmg_design.spec import load_spec, parse_spec
from lvmg_design.study import _network_evaluator, _parameters, draw_factors, problem_of, run_study, sample_spec

SPEC = Path(__file__).resolve().parents[1] / "problems" / "paper_detailed.yaml"


def _spec(tolerances: dict, kiv: float | None = None, virtual: bool = False):
    data = load_spec(SPEC).model_dump(by_alias=True, exclude_none=True)
    for d in data["dgs"]:
        if kiv is not None:
            d["inner"]["Kiv"] = kiv
        if virtual:                     # Pogaku's 0.35 mH inductor plus a virtual impedance
            d["inner"].update(coupling="virtual", Lc=0.35e-3, rLc=0.03)
            d["inner"].pop("Rv", None)
            d["inner"].pop("Lv", None)
    data["tolerances"] = tolerances
    return parse_spec(json.dumps(data), source="test")


@pytest.mark.parametrize("virtual", [False, True])
def test_batch_matches_the_full_detailed_model_per_sample(virtual):
    """The compiled parametric path against DetailedModel rebuilt on each sample's spec."""
    spec = _spec({"dgs.*.coupling.Z": 0.3, "dgs.*.m": 0.2, "dgs.*.inner.Kiv": 0.3,
                  "dgs.DG1.inner.Kpc": 0.2, "dgs.DG2.inner.Cf": 0.2, "loads.load1.R": 0.2}, virtual=virtual)
    pr = problem_of(spec, model="detailed")
    F = draw_factors(pr, 3, 5)
    ev = _network_evaluator(pr)
    par = _parameters(pr, F)
    for k in range(3):
        a = ev.evaluate(0, ev.parameter_vector(0, par, k))
        b = ev.evaluate_spec(sample_spec(pr, F[k]), 0)
        assert a is not None and b is not None
        assert a["lam"].size == b["lam"].size
        # The shunt mode (|λ| ~ 2e10) is left out: the batch keeps the nominal shunt resistances
        # (documented), the full model re-sizes them per sample, so that one mode differs by ~1 %.
        # Every other mode (up to the ~7e4 1/s filter modes) is the same equations by two code
        # paths; LAPACK's absolute error is ~eps·|A| ≈ 2e-16 · 2e10 ≈ 5e-6, i.e. below 2e-7 of
        # the slowest (~30 1/s) mode: measured 1.6e-7 at most, so 1e-6 relative.
        slow_a = a["lam"][np.abs(a["lam"]) < 1e6]
        slow_b = b["lam"][np.abs(b["lam"]) < 1e6]
        assert slow_a.size == slow_b.size == a["lam"].size - 2
        for lam in slow_a:
            assert np.min(np.abs(slow_b - lam)) < 1e-6 * abs(lam)
        # both stop Newton at a scaled residual below 1e-9: the frequencies agree far closer than 1e-8
        assert a["w_e"] == pytest.approx(b["w_e"], rel=1e-8)
        np.testing.assert_allclose(a["P"], b["P"], rtol=1e-6)


def test_kiv_tolerance_near_the_stability_window():
    """README "The inverter as built": the paper microgrid is stable for 112.0 < Kiv < 1049.2 (every DG).

    At Kiv = 130 (just inside) a ±30 % tolerance reaches below 112: the probability drops below 1,
    every sample with both DGs' Kiv above 130 passes and every sample with both below 112 fails. At
    the published 390 the same ±30 % (273 .. 507) stays inside the window: probability 1.
    """
    near = run_study(_spec({"dgs.*.inner.Kiv": 0.3}, kiv=130.0), 40, seed=2, model="detailed")
    kiv = near.factors * 130.0
    hi, lo = (kiv > 130.0).all(axis=1), (kiv < 112.0).all(axis=1)
    assert hi.sum() >= 5 and lo.sum() >= 2               # the draw covers both sides (seed fixed)
    assert near.passed[hi].all() and not near.passed[lo].any()
    assert 0.5 < near.probability < 1.0
    inside = run_study(_spec({"dgs.*.inner.Kiv": 0.3}, kiv=390.0), 40, seed=2, model="detailed")
    assert inside.probability == 1.0
    assert near.problem.model == "detailed"


def test_fallback_to_the_full_model_is_counted():
    """A sample the compiled path cannot start (no nominal power flow here) goes to DetailedModel."""
    from lvmg_design.study import _network_batch

    spec = _spec({"dgs.*.coupling.Z": 0.2, "dgs.*.inner.Kiv": 0.3})
    pr = problem_of(spec, model="detailed")
    F = draw_factors(pr, 3, 1)
    fast = _network_batch(pr, F)
    ev = _network_evaluator(pr)
    ev.scenarios[0].u0 = None                   # as if Newton had no start point
    slow = _network_batch(pr, F)
    assert not fast["fallback"].any() and slow["fallback"].all()
    # the same samples by the full model: the critical mode to the eigenvalue agreement above
    np.testing.assert_allclose(slow["abscissa"], fast["abscissa"], rtol=1e-6)
    assert slow["feasible"].all()


def test_inner_tolerance_needs_the_detailed_model():
    spec = _spec({"dgs.*.inner.Kiv": 0.3})
    with pytest.raises(SpecError, match=r"tolerances\.dgs\.DG1\.inner\.Kiv"):
        problem_of(spec, model="network-dynamic")


def test_cli_study_detailed(run_cli, tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SPEC.read_text() + "tolerances: {dgs.*.coupling.Z: 0.2, dgs.*.inner.Kpv: 0.5}\n")
    code, out, err = run_cli("study", path, "--samples", "4", "--model", "detailed")
    assert code == 0, err
    assert "model detailed" in out and "dgs.DG1.inner.Kpv ±50 %" in out
    code, out, err = run_cli("study", path, "--samples", "3", "--model", "detailed", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "detailed" and doc["samples"] == 3 and len(doc["table"]) == 3
    code, _, err = run_cli("study", path, "--samples", "3", "--model", "network-static")
    assert code == 2 and "tolerances.dgs.DG1.inner.Kpv" in err and len(err.strip().splitlines()) == 1


@pytest.fixture
def run_cli(capsys):
    from lvmg_design.cli import run

    def _run(*argv):
        code = run([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return _run
