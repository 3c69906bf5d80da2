"""GFL (PLL) fleets verified in network-dynamic: the decay certificate follows the exact eigenvalues.

A PV unit at a node held by an automatic shunt reads that node's voltage ``v = R_sh·Σ i``: the common mode of
the coupling currents near 1e10 1/s is spread over many states and stayed in the slow block of the state
split, whose Lyapunov ``P`` then failed Cholesky by round-off (docs/gfl.md, "Certificates with GFL units").
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.analysis import analyze
from lvmg_design.certify import certify_matrix, verify
from lvmg_design.design import problems
from lvmg_design.errors import IllConditioned
from lvmg_design.models import build_model
from lvmg_design.spec import load_spec
from lvmg_design.sweep import sweep
from lvmg_design.text import sweep_text
from tests.test_design_modal import bus

CIGRE = Path(__file__).resolve().parent.parent / "problems" / "cigre_lv_pv.yaml"
PV = [{"name": "PV1", "node": "n2", "P": "200 W", "Q": "0 var"}]


def _with_pv():
    return bus(5).edited(lambda d: d.update(gfls=PV))


def _reproduction_point():
    """bus(5) + PV1 at twice the start couplings of per-DG min-Z (the lead's reproduction of the failure)."""
    s = _with_pv()
    par = problems.min_z_parametrisation(s)
    x = np.clip(np.asarray(par.starts[0][1], float) * 2.0, par.lbx, par.ubx)
    return par.apply(s, x)


def _reduced_matrix(spec):
    m = build_model(spec, "network-dynamic", None)
    return m.linearise(m.operating_point(spec.scenarios[0])).A_r


def test_certificate_passes_at_reproduction_point():
    v = verify(_reproduction_point(), "network-dynamic", None, sdp=False)
    sc = v.scenarios[0]
    assert sc.check.passed
    assert sc.certificate.decay.passed and sc.certificate.damping.passed
    assert v.passed


def test_certificate_follows_exact_eigenvalues_both_ways():
    """The decay certificate against the exact slowest decay of the same matrix: a floor 1 % inside it is
    certified, a floor 1 % beyond it (a violating design for that floor) is not. 1 %: ~0.1 1/s at a
    slowest decay of ~10.9 1/s, far above the decoupling's residual (1e-14 relative) and the eigenvalue
    round-off of the slow block (~1e-9 1/s), so neither side can be decided by round-off."""
    A_r = _reduced_matrix(_reproduction_point())
    slowest = -float(np.max(np.linalg.eigvals(A_r).real))
    assert slowest > 5.0
    assert certify_matrix(A_r, 0.99 * slowest, 0.0, sdp=False).decay.passed is True
    assert certify_matrix(A_r, 1.01 * slowest, 0.0, sdp=False).decay.passed is False


def test_unstable_gfl_design_fails_certificate():
    """A genuinely unstable matrix of the GFL fleet: the reproduction point's A_r shifted right by 1 1/s past
    its slowest mode (the same stiff structure, the shunt-held node and the PLL included) has one exact
    eigenvalue with Re λ = +1 1/s: neither the whole matrix nor the decoupled leaves certify it (σ = 0)."""
    A_r = _reduced_matrix(_reproduction_point())
    slowest = -float(np.max(np.linalg.eigvals(A_r).real))
    unstable = A_r + (slowest + 1.0) * np.eye(A_r.shape[0])
    assert float(np.max(np.linalg.eigvals(unstable).real)) > 0.5     # ~ +1 1/s, round-off ~1e-3 at ‖A‖ 1e13
    assert certify_matrix(unstable, 0.0, 0.0, sdp=False).decay.passed is False


def test_min_z_with_pv_unit_is_verified_and_written(run_cli, tmp_path):
    """Per-DG min-Z of bus(5) + a PV unit in the default config (verification in network-dynamic): solved,
    verified, and ``--write-spec`` passes ``check --model network-dynamic``."""
    spec = _with_pv()
    src = tmp_path / "fleet_pv.yaml"
    src.write_text(yaml.safe_dump(spec.model_dump(by_alias=True, exclude_none=True)), encoding="utf-8")
    out = tmp_path / "designed.yaml"
    code, stdout, _err = run_cli("min-Z", src, "--json", "--write-spec", out)
    r = json.loads(stdout)
    assert code == 0 and r["status"] == "solved", r.get("warnings")
    assert r["verification"]["model"] == "network-dynamic"
    assert r["verification"]["eigenvalues"] is True and r["verification"]["certificate"] is True
    code, stdout, _ = run_cli("check", out, "--model", "network-dynamic", "--json")
    assert code == 0 and json.loads(stdout)["pass"] is True
    assert yaml.safe_load(out.read_text(encoding="utf-8"))["gfls"][0]["name"] == "PV1"


def _cigre_pv(tmp_path, P: str):
    """problems/cigre_lv_pv.yaml with every PV unit at ``P`` and the srf-20hz PLL (gfl2's observation)."""
    data = yaml.safe_load(CIGRE.read_text(encoding="utf-8"))
    for g in data["gfls"]:
        g["pll"], g["P"] = {"preset": "srf-20hz"}, P
    path = tmp_path / "cigre_pv.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return load_spec(path)


def test_sweep_says_no_verdict_where_analyze_refuses(tmp_path):
    """At 2 MW of PV (10 x 200 kW) ``analyze`` refuses the light scenario as ill-conditioned (state-matrix
    norm ~5e14 from the automatic shunts): sweep labels that point "no verdict: ill-conditioned" (not "no
    operating point"), in the text, the JSON (``outcome``) and the warning; a point with no power-flow
    solution (the PV units drawing 20 MW) keeps the label "no operating point"."""
    spec = _cigre_pv(tmp_path, "200 kW")
    with pytest.raises(IllConditioned, match="light"):
        analyze(spec, participation=False)
    r = sweep(spec, "gfls.*.P", 150e3, 200e3, 2, scenario="light")
    ok, refused = r.points
    assert ok.feasible and ok.outcome is None and ok.label == "stable"
    assert not refused.feasible and refused.outcome == "ill-conditioned"
    assert refused.to_dict()["outcome"] == "ill-conditioned"
    text = sweep_text(r)
    assert "no verdict: ill-conditioned" in text and "no operating point" not in text
    assert any("stability verdict (ill-conditioned) lost" in w for w in r.warnings)
    r = sweep(spec, "gfls.*.P", -2e6, 150e3, 2, scenario="light")
    assert r.points[0].outcome == "no operating point" and r.points[0].to_dict()["outcome"] == "no operating point"
    assert "no operating point" in sweep_text(r)


def test_split_blocks_separates_a_fast_mode_spread_over_every_state():
    """A fast pair (−1e10 ± 1e9j 1/s) whose eigenvectors are spread over all 8 states (participation ~1/8 each,
    so no state split exists) beside 6 slow modes: the rotated split returns a 2-state fast block with the
    fast pair and a slow block with the 6 slow eigenvalues of the construction. Tolerance 1e-5 1/s: the
    constructed matrix carries a backward error ~1e-16·‖A‖ ≈ 1e-6 on every eigenvalue."""
    from lvmg_design.decouple import qss_states, split_blocks

    rng = np.random.default_rng(7)
    slow = np.array([-1.0, -2.5, -4.0, -7.0, -11.0, -30.0])
    D = np.zeros((8, 8))
    D[:6, :6] = np.diag(slow)
    D[6:, 6:] = [[-1e10, 1e9], [-1e9, -1e10]]
    H = np.linalg.qr(rng.standard_normal((8, 8)))[0] @ np.diag(rng.uniform(1.0, 2.0, 8))
    A = H @ D @ np.linalg.inv(H)
    assert qss_states(A) is None
    A_s, F = split_blocks(A)
    assert F.shape == (2, 2)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(F)), [-1e10 - 1e9j, -1e10 + 1e9j], rtol=1e-9)
    assert np.allclose(np.sort(np.linalg.eigvals(A_s).real), np.sort(slow), atol=1e-5)
    assert certify_matrix(A, 0.99, 0.0, sdp=False).decay.passed is True      # slowest decay 1 1/s
    assert certify_matrix(A, 1.01, 0.0, sdp=False).decay.passed is False


def test_worst_constraint_marks_a_point_without_verdict_undecided(tmp_path):
    """The one worst-margin definition: an ill-conditioned point (the 2 MW PV case above, refused by
    ``analyze``) is outside for every search (margin -inf) but undecided, unlike a point without a power-flow
    solution (the PV units drawing 20 MW), which has no operating point and is not undecided."""
    from lvmg_design.certify import worst_constraint

    w = worst_constraint(_cigre_pv(tmp_path, "200 kW"))
    assert w.margin == -math.inf and w.undecided
    w = worst_constraint(_cigre_pv(tmp_path, "-2 MW"))
    assert w.margin == -math.inf and not w.undecided
