"""lvmg-design sweep: grid, contract JSON, located crossings checked by direct eigenvalues."""

import json

import numpy as np
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.cli import run
from lvmg_design.sweep import sweep
from tests.conftest import TWO_DG


def abscissa(spec, path, value):
    """Spectral abscissa of the reduced model, straight from eigvals of A_r (not the sweep code)."""
    sm = analyze(spec.replace(path, value), participation=False).scenarios[0].state_matrix
    return float(np.max(np.linalg.eigvals(sm.A_r).real))


def min_zeta(spec, path, value):
    lam = np.linalg.eigvals(analyze(spec.replace(path, value), participation=False).scenarios[0].state_matrix.A_r)
    return float(np.min(-lam.real / np.abs(lam)))


def test_sweep_json_and_crossing(capsys, two_dg):
    argv = ["sweep", str(TWO_DG), "--param", "dgs.*.coupling.Z", "--from", "0.05", "--to", "1",
            "--steps", "12", "--log", "--json"]
    assert run(argv) == 0
    captured = capsys.readouterr()
    assert captured.err == ""          # no progress bar under --json
    doc = json.loads(captured.out)
    assert doc["param"] == "dgs.*.coupling.Z" and doc["model"] == "simplified"
    assert len(doc["points"]) == 12
    assert doc["points"][0]["value"] == pytest.approx(0.05) and doc["points"][-1]["value"] == pytest.approx(1)
    for p in doc["points"]:
        assert {"value", "critical", "eigenvalues", "stable"} <= set(p)
        # 3N eigenvalues, the structural zero included (N = 2)
        assert len(p["eigenvalues"]) == 6
    (c,) = doc["crossings"]
    assert (c["from"], c["to"]) == ("unstable", "stable")
    z = c["value"]
    # located to 1e-6 relative: 2e-6 either side the direct eigenvalues have opposite signs
    assert abscissa(two_dg, "dgs.*.coupling.Z", z * (1 - 2e-6)) > 0
    assert abscissa(two_dg, "dgs.*.coupling.Z", z * (1 + 2e-6)) < 0
    lo, hi = c["bracket"]
    assert lo < z < hi


def test_constraint_floor_crossing(two_dg):
    spec = two_dg.replace("constraints.min_damping_ratio", 0.1)
    res = sweep(spec, "dgs.*.m", 1e-4, 2e-2, 6, log=True)
    floors = [c for c in res.crossings if c.constraint == "min_damping_ratio"]
    stab = [c for c in res.crossings if c.constraint is None]
    assert len(floors) == 1 and len(stab) == 1
    m = floors[0].value
    assert (floors[0].from_, floors[0].to) == ("satisfied", "violated")    # damping falls as m rises
    # 1e-6 relative location, checked 2e-6 either side with an independent eigenvalue computation
    assert min_zeta(spec, "dgs.*.m", m * (1 - 2e-6)) > 0.1 > min_zeta(spec, "dgs.*.m", m * (1 + 2e-6))
    assert stab[0].value > m          # instability comes after the damping floor is crossed


@pytest.mark.parametrize("extra, option", [
    (["--param", "dgs.DG9.m"], "--param"),
    (["--param", "dgs.*.name"], "--param"),
    (["--param", "dgs.*.m", "--steps", "1"], "--steps"),
    (["--param", "dgs.*.m", "--log", "--from", "0"], "--from"),
    (["--param", "dgs.*.m", "--from", "-1"], "--from"),
    (["--param", "dgs.*.m", "--report", "x.docx"], "--report"),
])
def test_bad_options_exit_2(capsys, extra, option):
    argv = ["sweep", str(TWO_DG), "--from", "0.001", "--to", "0.01", "--steps", "3", *extra]
    assert run(argv) == 2
    err = capsys.readouterr().err.strip()
    assert option in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_zero_crossing_agrees_with_check_factor(two_dg):
    """Two routes to the same boundary: the sweep's crossing and check's Z factor × Z."""
    from lvmg_design.check import binding_factor

    res = sweep(two_dg, "dgs.*.coupling.Z", 0.1, 0.5, 5)
    (c,) = res.crossings
    f = binding_factor(two_dg, "dgs.*.coupling.Z", "nominal", rising=False)
    # both are located to 1e-6 relative; every DG has Z = 0.5 ohm
    assert c.value == pytest.approx(0.5 * f.value, rel=3e-6)
