"""Issue 21: results checked against outside references, per-unit inputs with a stated basis, honest output.

- the Pogaku 2007 microgrid (problems/pogaku2007_microgrid.yaml, n on the tool's peak phase-neutral
  basis) against an independent port of a public Pogaku state-matrix script (tests/data);
"""

from __future__ import annotations

import json
import math

import pytest
from scipy.optimize import brentq

from lvmg_design.analysis import analyze
from lvmg_design.spec import load_spec
from tests.conftest import PROBLEMS

DATA = PROBLEMS.parent / "tests" / "data"
POGAKU = PROBLEMS / "pogaku2007_microgrid.yaml"


@pytest.fixture(scope="module")
def pogaku_ref() -> dict:
    return json.loads((DATA / "pogaku2007_reference.json").read_text())


def _critical(spec) -> complex:
    return analyze(spec, model="detailed", participation=False).scenarios[0].modal.critical.eigenvalue


def test_pogaku_n_is_on_the_peak_phase_neutral_basis():
    # the paper's n_q = 1.3e-3 V/var is power-invariant; this tool's basis is peak phase-neutral, p = 3/2
    spec = load_spec(POGAKU)
    # 1e-4 relative: the spec writes the converted value to 5 significant figures
    assert all(d.n == pytest.approx(1.3e-3 * math.sqrt(2 / 3), rel=1e-4) for d in spec.dgs)


def test_pogaku_detailed_critical_mode_matches_the_independent_port(pogaku_ref):
    ref = complex(pogaku_ref["critical_mode"]["re"], pogaku_ref["critical_mode"]["im"])
    lam = _critical(load_spec(POGAKU))
    # 0.5 % (the bound): the reference is printed to 4-5 significant figures (≤ 0.006 %) and
    # the port's network details may differ slightly
    # (measured 0.0014 % on |λ − ref|/|ref|); the old, unconverted n was 7.6 % off in Re λ
    assert abs(lam - ref) <= 5e-3 * abs(ref)
    assert lam.real == pytest.approx(ref.real, rel=5e-3) and lam.imag == pytest.approx(ref.imag, rel=5e-3)


def test_pogaku_mp_stability_limit(pogaku_ref):
    spec = load_spec(POGAKU)
    limit = brentq(lambda m: _critical(spec.replace("dgs.*.m", m)).real, 1.5e-4, 2.5e-4, xtol=1e-10)
    # 0.5 %: the same bound as the critical mode (the reference printed to 5 figures; measured 1.836498e-4);
    # the old n gave 3.5 % off
    assert limit == pytest.approx(pogaku_ref["mp_stability_limit"]["value"], rel=5e-3)
