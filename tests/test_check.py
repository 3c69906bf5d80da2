"""lvmg-design check: verdicts, exit codes, and the Z / m factors against direct evaluation."""

import json

import pytest

from lvmg_design.check import binding_factor, check, scenario_margin
from lvmg_design.cli import run
from tests.conftest import TWO_DG


def test_stable_fleet_passes_and_unreachable_floor_fails(capsys):
    assert run(["check", str(TWO_DG)]) == 0
    assert "PASS" in capsys.readouterr().out
    # ζ ≥ 0.99 is out of reach for an oscillatory fleet (its critical mode has ζ ≈ 0.16)
    assert run(["check", str(TWO_DG), "--min-damping", "0.99"]) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and "damping" in out


def test_check_json(capsys):
    assert run(["check", str(TWO_DG), "--json", "--min-decay", "100"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["pass"] is False
    (sc,) = doc["scenarios"]
    assert sc["pass"] is False and "decay (1/s)" in sc["violations"]
    assert sc["margins"]["decay (1/s)"] < 0
    assert {"Z factor (-)", "m factor (-)"} <= set(sc["margins"])
    assert sc["critical"]["re"] < 0


@pytest.mark.parametrize("argv, option", [
    (["--min-damping", "1.5"], "--min-damping"),
    (["--min-decay", "-1"], "--min-decay"),
    (["--report", "out.pdf"], "--report"),
])
def test_bad_options_exit_2(capsys, argv, option):
    assert run(["check", str(TWO_DG), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert option in err and len(err.splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("path, zeta", [("dgs.*.coupling.Z", 0.0), ("dgs.*.m", 0.0), ("dgs.*.coupling.Z", 0.3)])
def test_factor_is_where_the_verdict_flips(two_dg, path, zeta):
    """Independent of the bracketing: the verdict of check at k·(1 ∓ 1e-5) on either side."""
    spec = two_dg.replace("constraints.min_damping_ratio", zeta)
    base = check(spec, factors=False).passed
    rising = (path == "dgs.*.m") == base
    f = binding_factor(spec, path, "nominal", rising=rising)
    assert f.value is not None
    assert (f.value > 1) == rising
    # the factor is located to 1e-6 relative, so 1e-5 either side is safely on each side
    near, far = (1 - 1e-5, 1 + 1e-5) if rising else (1 + 1e-5, 1 - 1e-5)
    assert check(spec.scale(path, f.value * near), factors=False).passed == base
    assert check(spec.scale(path, f.value * far), factors=False).passed != base
    if zeta == 0.3:
        # ζ ≥ 0.3 is first met where auto switches from the analytic to the exact equilibrium
        # (the analytic one ceases to exist at Z ≈ 0.74 ohm), so the margin jumps there; check says so
        assert "switches" in f.note
    else:
        # the relative margin is continuous here and located to 1e-7 relative by brentq; its slope
        # is O(1) per unit factor, so 1e-5 is a generous bound
        assert scenario_margin(spec.scale(path, f.value), "nominal")[0] == pytest.approx(0, abs=1e-5)


def test_m_factor_on_the_frequency_limit(two_dg):
    """Closed form: with the analytic equilibrium (15) each DG carries P = 5 kW and w_s − w_e = m·P,
    so a 10 rad/s limit binds when m rises from 0.001 to 0.002 rad/s/W, a factor of exactly 2."""
    spec = two_dg.replace("constraints.max_frequency_deviation", 10.0)
    f = check(spec).scenarios[0].factors["m factor (-)"]
    assert f.binding == "frequency (rad/s)"
    # brentq to 1e-7 relative on a margin linear in the factor
    assert f.value == pytest.approx(2.0, rel=1e-6)
