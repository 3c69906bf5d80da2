"""GFL (PLL) fleets verified in network-dynamic: the decay certificate follows the exact eigenvalues.

A PV unit at a node held by an automatic shunt reads that node's voltage ``v = R_sh·Σ i``: the common mode of
the coupling currents near 1e10 1/s is spread over many states and stayed in the slow block of the state
split, whose Lyapunov ``P`` then failed Cholesky by round-off (docs/gfl.md, "Certificates with GFL units").
"""

from __future__ import annotations

import json

import numpy as np
import yaml

from lvmg_design.certify import certify_matrix, verify
from lvmg_design.design import problems
from lvmg_design.models import build_model
from tests.test_design_modal import bus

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
