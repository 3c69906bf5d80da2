"""The modal formulation on class fleets (count > 1): the class-aggregated network and the differential blocks.

Independent references: central differences of the exact eigenvalues (gradients, differential modes included),
``certify.worst_constraint`` of the applied spec (a fresh ``analyze`` in the class model of
``models/network_fleet.py``) for the evaluator's measure, and the verification of the design's answer.
"""

import math

import numpy as np
import pytest

from lvmg_design.certify import verify, worst_constraint
from lvmg_design.design import modal, problems
from lvmg_design.design.nlp import NlpOutcome
from lvmg_design.spec import _validate

from .test_design_modal import bus


def classes(counts=(3, 2, 1), design: dict | None = None):
    """The 3-DG bus of test_design_modal with the DGs turned into classes of ``counts`` identical units."""
    spec = bus(len(counts), design=design)
    data = spec.model_dump(by_alias=True, exclude_none=True)
    for d, k in zip(data["dgs"], counts, strict=True):
        d["count"] = k
    # the load scaled to the units (bus() sizes it for N single DGs)
    for ld in data["loads"]:
        ld["R"] *= len(counts) / sum(counts)
        ld["X"] *= len(counts) / sum(counts)
    return _validate(data, None)


def _nearest(lam: np.ndarray, z: complex) -> complex:
    return complex(lam[np.argmin(np.abs(lam - z))])


def test_class_fleet_eigenvalue_gradients_match_central_differences():
    spec = classes()
    par = problems.min_z_parametrisation(spec)
    assert par.x.numel() == 3                      # one coupling per class
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    ev.window = math.inf
    x = np.array([1.3, 1.1, 0.9])
    s = ev.scenarios[0]
    assert [d.count for d in s.diff] == [3, 2]     # the classes with differential modes
    res = ev._scenario(s, x, s.u, True)
    n_diff = sum(len(d.states) for d in s.diff)
    first_diff = res["lam"].size - n_diff
    # a relative step of 1e-3: the real coupled mode near -181 1/s curves strongly in the count-1 class's coupling
    # (measured: central differences 10.561 at h = 1e-2, 10.519 at 1e-3, exact 10.5186); the eigenvalues'
    # round-off (~1e-6 1/s) over the 2e-3 step stays below 1e-3 absolute
    h = 1e-3
    checked = {"coupled": 0, "differential": 0}
    steps = [h * x[j] * np.eye(x.size)[j] for j in range(x.size)]
    plus = [ev._scenario(s, x + e, s.u, False)["lam"] for e in steps]
    minus = [ev._scenario(s, x - e, s.u, False)["lam"] for e in steps]
    for cl, data in res["clusters"]:
        lam = complex(data.lam[0])
        if abs(lam) > 2e3:
            continue
        for j in range(x.size):
            fd = (_nearest(plus[j], lam) - _nearest(minus[j], lam)) / (2 * steps[j][j])
            exact = complex(data.E[0, 0, j])
            # 2e-3 relative plus 1e-3 absolute (the round-off above): measured at most 8e-4 apart, far below a
            # missing term (the operating point's sensitivity changes these derivatives by 10-100 %)
            assert abs(fd - exact) <= 2e-3 * abs(exact) + 1e-3, (cl, j, fd, exact)
            checked["differential" if cl[0] >= first_diff else "coupled"] += 1
    assert checked["coupled"] >= 6 and checked["differential"] >= 6, checked


def test_class_fleet_measure_equals_worst_constraint():
    """The evaluator's rows and exact measure against a fresh ``analyze`` of the applied spec (class model)."""
    spec = classes()
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    rng = np.random.default_rng(3)
    signs = set()
    for _ in range(6):
        x = np.clip(rng.uniform(0.4, 3.5, par.lbx.size), par.lbx, par.ubx)
        w = worst_constraint(par.apply(spec, x), "network-dynamic", None)
        mine = ev.worst(x)
        assert mine[1:3] == (w.field, w.scenario)
        # the same eigen-decompositions of matrices built in a different order: ~1e-5 apart (test_design_modal),
        # 1e-4 above that and far below the 1 % steps' margins (~1e-3) the evidence decides
        assert mine[0] == pytest.approx(w.margin, abs=1e-4)
        # the decoupled rows the SQP sees (differential modes included) give the same worst margin: the whole
        # stiff matrix and its decoupled slow block agree to ~1e-5 away from a coalescence (evaluator.EXACT_BAND)
        pt = ev.point(x, gradients=False)
        assert -pt.worst == pytest.approx(w.margin, abs=1e-3)
        signs.add(w.margin > 0)
    assert signs == {True, False}


def test_class_fleet_design_is_modal_and_verified():
    spec = classes()
    par = problems.min_z_parametrisation(spec)
    assert modal.route(spec, par, "simplified", "network-dynamic", "modal") == ("network-dynamic", "modal")
    out = NlpOutcome(**modal.solve(spec, par, par.starts[1][1], "network-dynamic"))
    assert out.success, out.return_status
    assert verify(par.apply(spec, out.x), "network-dynamic", None, sdp=False).passed
    # on the boundary: a 1 % smaller coupling on every class breaks a constraint of the class model
    w = worst_constraint(par.apply(spec, out.x * 0.99), "network-dynamic", None)
    assert w.margin < 0


def test_class_fleet_max_droop_measure_equals_worst_constraint():
    """Per-class droop gains (``vary: both``): the rows and exact measure against a fresh ``analyze``."""
    spec = classes(design={"max_droop": {"proportional": False, "vary": "both"}})
    par = problems.max_droop_parametrisation(spec)
    assert par.x.numel() == 6                      # m and n per class
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    rng = np.random.default_rng(5)
    signs = set()
    for scale in (0.4, 0.7, 1.0, 1.3):             # gain factors: the common factor's boundary is near 0.9
        x = np.clip(scale * rng.uniform(0.8, 1.2, par.lbx.size), par.lbx, par.ubx)
        w = worst_constraint(par.apply(spec, x), "network-dynamic", None)
        mine = ev.worst(x)
        assert mine[1:3] == (w.field, w.scenario)
        # tolerances as in test_class_fleet_measure_equals_worst_constraint
        assert mine[0] == pytest.approx(w.margin, abs=1e-4)
        assert -ev.point(x, gradients=False).worst == pytest.approx(w.margin, abs=1e-3)
        signs.add(w.margin > 0)
    assert signs == {True, False}
