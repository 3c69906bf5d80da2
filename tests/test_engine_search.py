"""The engine's one evaluator, one boundary search and one retreat helper (issue 20, item 2).

The searches are checked on functions whose boundary is known in closed form; the evaluator against
the exact margin computed directly (``certify.worst_margin`` of the applied spec) and against the
verification; the one failure value on a spec whose operating point does not exist.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lvmg_design.certify import verify, worst_constraint, worst_margin
from lvmg_design.design import evaluator as evaluator_mod
from lvmg_design.design import formulation, rows, search, spectral, ssa
from lvmg_design.design.evaluator import SpecEvaluator
from lvmg_design.design.parametrisation import min_z_parametrisation
from lvmg_design.design.records import PolishSummary, SolveRecord
from lvmg_design.spec import load_spec
from tests.conftest import PAPER

#: brentq's relative tolerance of search.boundary (search.RTOL = 1e-9) plus the hair the feasible end moves
#: toward the feasible side (at most 1000·RTOL): the located value is within 2e-6 of the closed-form root
ROOT_RTOL = 2e-6


def test_boundary_locates_the_closed_form_root_on_the_feasible_side():
    # margin 1 − v/2: feasible for v ≤ 2; larger is better (max-droop-like): the answer is the root, feasible
    calls = []

    def margin(v):
        calls.append(v)
        return 1.0 - v / 2.0

    b = search.boundary(margin, 1.0, 0.1, 10.0, better_down=False, target=1e-6)
    assert b.value == pytest.approx(2.0 * (1 - 1e-6), rel=ROOT_RTOL)
    assert margin(b.value) >= 1e-6                       # the answer itself meets the target
    assert not b.at_bound and b.evaluations == len(set(calls[:-1]))      # each value evaluated once
    # smaller is better (min-Z-like), margin v − 3: the answer is 3, from either side of it
    for start in (1.0, 8.0):
        b = search.boundary(lambda v: v - 3.0, start, 0.5, 9.0, better_down=True)
        assert b.value == pytest.approx(3.0, rel=ROOT_RTOL) and b.value - 3.0 >= 0


def test_boundary_on_its_bound_and_with_nothing_feasible():
    b = search.boundary(lambda v: 1.0, 2.0, 1.0, 4.0, better_down=False)
    assert b.value == 4.0 and b.at_bound
    b = search.boundary(lambda v: -1.0 - abs(v - 2.0), 3.0, 1.0, 4.0, better_down=False)
    assert b.value is None and b.best == pytest.approx(2.0, rel=0.3)      # the least violated value tried


def test_boundary_bisects_where_the_operating_point_ends():
    # feasible (margin 1) below 2.5, no operating point (-inf) above: no sign change for brentq, bisection
    b = search.boundary(lambda v: 1.0 if v < 2.5 else search.NO_POINT, 1.0, 0.5, 10.0, better_down=False)
    # the bisection stops at |ln(bad/good)| ≤ 1e-8: the answer is within 1e-8 relative below 2.5
    assert b.value < 2.5 and b.value == pytest.approx(2.5, rel=1e-8)
    # None (an older caller's "no operating point") is the same failure
    b2 = search.boundary(lambda v: 1.0 if v < 2.5 else None, 1.0, 0.5, 10.0, better_down=False)
    assert b2.value == b.value


def test_expand_finds_the_largest_feasible_factor():
    # margin 0.2 − (f − 1): the factor reaches target 1e-6 at f = 1.2 − 1e-6; relative tolerance of the root
    # 1e-7 (the RTOL given) plus its hair: 1e-5 relative is far above both
    f, m, n = search.expand(lambda f: 0.2 - (f - 1.0), 1e-6, 3.0, 0.2, first=0.01, rtol=1e-7)
    assert f == pytest.approx(1.2 - 1e-6, rel=1e-5) and m >= 1e-6 and n > 0
    # already on the boundary: the first step breaks it, one evaluation, no move
    f, m, n = search.expand(lambda f: -(f - 1.0), 0.0, 3.0, 0.0, first=0.01, rtol=1e-7)
    assert (f, n) == (1.0, 1)


def test_root_is_none_without_a_sign_change():
    assert search.root(lambda v: v * v + 1, -1.0, 1.0, xtol=1e-12, rtol=1e-10) is None
    r = search.root(lambda v: v**3 - 2.0, 0.0, 2.0, xtol=1e-14, rtol=1e-12)
    assert r == pytest.approx(2.0 ** (1 / 3), rel=1e-11)    # brentq to rtol 1e-12: 1e-11 is ten times that


class _Verdict:
    def __init__(self, passed):
        self.passed = passed


def test_retreat_takes_the_first_step_that_verifies():
    tried = []

    def check(x):
        tried.append(x)
        return _Verdict(x >= 1.0 + 5e-6)

    r = search.retreat(lambda t: 1.0 + t, check)
    assert r.passed and r.step == 1e-5 and r.tries == len(tried) == 4    # 0, 1e-7, 1e-6 fail, 1e-5 passes
    # stop before verifying (the objective would become worse): nothing accepted
    r = search.retreat(lambda t: 1.0 + t, check, stop=lambda x: x > 1.0 + 1e-6)
    assert not r.passed and r.x == 1.0 + 1e-6
    # once: the answer itself only
    r = search.retreat(lambda t: 1.0 + t, check, once=True)
    assert not r.passed and r.tries == 1
    # none passes: the last point tried is returned with its failed verification
    r = search.retreat(lambda t: 1.0 + t, lambda x: _Verdict(False))
    assert not r.passed and r.step == search.RETREAT_STEPS[-1]


def test_evaluator_margin_is_the_exact_margin_and_cached(monkeypatch):
    spec = load_spec(PAPER)
    par = min_z_parametrisation(spec)
    ev = SpecEvaluator.resolve(spec, par, "simplified", None, sdp=False)
    x = np.asarray(par.starts[0][1], float)           # the spec's own design
    direct = worst_margin(par.apply(spec, x), "simplified", ev.method)        # the exact margin, directly
    assert ev.margin(x) == direct
    assert ev.worst(x).field.startswith("constraints.")
    assert ev.verify(x).passed == verify(par.apply(spec, x), "simplified", ev.method, sdp=False).passed
    calls = []
    monkeypatch.setattr(evaluator_mod, "worst_constraint", lambda *a: calls.append(a) or worst_constraint(*a))
    ev2 = SpecEvaluator(spec, par, "simplified", ev.method, sdp=False)
    for _ in range(3):
        ev2.margin(x.copy())
    ev2.margin(0.5 * x)
    assert len(calls) == 2                                  # once per x, however often it is asked
    assert ev2.along(x)(0.5) == ev2.margin(np.clip(x * 0.5, par.lbx, par.ubx))


def test_one_failure_value_without_an_operating_point():
    spec = load_spec(PAPER)
    # 200 times the load: the load-bus voltage collapses (no physical operating point)
    bad = spec.edited(lambda d: [s.update(load_scale=200.0) for s in d["scenarios"]])
    w = worst_constraint(bad, "simplified", "exact")
    assert w.margin == -math.inf and not w.feasible and w.field.startswith("operating point")
    assert worst_margin(bad, "simplified", "exact") == search.NO_POINT
    assert search.finite(w.margin) == search.FAILED and search.failed(w.margin)


def test_one_row_type_for_the_per_mode_formulations():
    # spectral and ssa build their rows with the same function, of the same type
    assert spectral.SpectralRow is ssa.SsaRow is rows.Row
    r_sp = spectral.scenario_rows("nominal", 0.5, 0.1, True)
    r_ss = ssa.scenario_rows("nominal", 0.5, 0.1, True)
    assert r_sp == r_ss and [r.w for r in r_sp] == [1.0, complex(math.sqrt(1 - 0.01), 0.1)]
    masked = formulation.masked(r_sp, (True, False))
    assert masked[0].droop_mask is None and masked[1].droop_mask == (True, False)    # damping rows only
    assert set(formulation.FORMULATIONS) == {"lmi", "spectral", "ssa", "modal"}


def test_records_render_the_contract_keys():
    rec = SolveRecord("boundary located", name="bracketing", evaluations=12, states=None, always=("states",))
    assert rec.to_dict() == {"return_status": "boundary located", "name": "bracketing", "evaluations": 12,
                             "states": None}
    pol = PolishSummary(start_margin=0.1, note="start not feasible: not polished")
    assert "sweeps" not in pol.to_dict() and pol.to_dict()["note"].startswith("start not feasible")
    rec.polish = PolishSummary(sweeps=2, final_margin=1e-6, objective_before=1.0, objective_after=0.9,
                               accepted=True, retreat=0.0)
    d = rec.to_dict()["polish"]
    assert d["sweeps"] == 2 and d["accepted"] is True and d["retreat"] == 0.0 and "coordinate_change" in d
