"""The ``modal`` formulation on the simplified model (``verify_model: simplified``, issue 19's simplified target).

Independent references: central differences of the exact eigenvalues (gradients, analytic and exact
equilibrium), the verification's own measure :func:`lvmg_design.certify.worst_constraint` (the rows), the
exact bracketing of the common scale (the design is no worse), ``check --model simplified`` and the 1 %
single-DG steps of the written spec, and the design path before (``ssa``/``spectral`` on the same spec).
"""

import json

import numpy as np
import pytest
import yaml

from lvmg_design.certify import worst_constraint
from lvmg_design.design import max_droop, min_z, problems
from lvmg_design.design.modal.simplified import SimplifiedModalEvaluator
from lvmg_design.models import build_model
from tests.conftest import assert_each_smaller_coupling_fails, bus_fleet_spec, in_verify_model


def common_bus(N: int, equilibrium: str | None = None, design: dict | None = None):
    """N heterogeneous DGs on the simplified common bus (:func:`tests.conftest.bus_fleet_spec`, verified in the
    simplified model), with ``analysis.equilibrium`` where given."""
    spec = bus_fleet_spec(N, design=design)
    return spec.edited(lambda d: d.update(analysis={"equilibrium": equilibrium})) if equilibrium else spec


@pytest.mark.parametrize("equilibrium", ["analytic", "exact"])
def test_gradients_match_central_differences(equilibrium):
    spec = common_bus(4, equilibrium)
    par = problems.min_z_parametrisation(spec)
    ev = SimplifiedModalEvaluator(spec, par, build_model(spec, "simplified", equilibrium))
    s = ev.scenarios[0]
    assert (s.nu > 0) == (equilibrium == "exact")         # the exact equilibrium's unknowns are in the chain
    ev.window = np.inf
    x = np.array([0.9, 1.2, 1.0, 1.4])
    res = ev._scenario(s, x, s.u, True)
    # relative step 1e-5: the simplified matrix is not stiff (eigenvalues to ~1e-12 relative), so the
    # quotient's round-off stays ~1e-7 and its O(h²) truncation ~1e-9; measured max 9e-6 relative
    h = 1e-5
    for j in range(4):
        xp, xm = x.copy(), x.copy()
        xp[j] *= 1 + h
        xm[j] *= 1 - h
        lp, lm = ev._scenario(s, xp, s.u, False)["lam"], ev._scenario(s, xm, s.u, False)["lam"]
        for ks, cl in res["clusters"]:
            mu = res["lam"][ks[0]]
            fd = (lp[np.argmin(np.abs(lp - mu))] - lm[np.argmin(np.abs(lm - mu))]) / (2 * h * x[j])
            assert abs(fd - cl.E[0, 0, j]) <= 1e-4 * max(abs(fd), 1e-3)


def test_rows_equal_the_verification_measure():
    spec = common_bus(6)
    par = problems.min_z_parametrisation(spec)
    ev = SimplifiedModalEvaluator(spec, par, build_model(spec, "simplified"))
    for x in (np.full(6, 1.0), np.linspace(0.5, 1.5, 6), np.full(6, 3.0)):
        pt = ev.point(x, gradients=False)
        ref = worst_constraint(par.apply(spec, x), "simplified", None)
        # the same A_r diagonalised twice (the rows and analyze): equal to round-off, 1e-9 relative
        assert -pt.worst == pytest.approx(ref.margin, rel=1e-9, abs=1e-12)


def test_design_is_solved_no_worse_than_before_and_checked(run_cli, tmp_path):
    """Per-DG min-Z of 8 DGs on the common bus, ``verify_model: simplified``, under ``auto``: ``solved`` in its
    verification model, no worse than the ``ssa`` path on the same spec nor than the common scale (exact
    bracketing); the designed spec passes ``check --model simplified`` and a 1 % smaller coupling on any single
    DG fails it. (The network-dynamic cross-check calls this simplified answer optimistic, so the CLI does not
    write it: the designed spec of the result is checked.)"""
    spec = common_bus(8)
    r = min_z(spec)
    assert in_verify_model(r) == "solved", r.warnings
    Z0 = {d.name: abs(d.coupling.impedance(377.0)) for d in spec.dgs}
    obj = sum(d["Z"] for d in r.dgs) / sum(Z0.values())
    before = min_z(spec, formulation="ssa")
    obj_before = sum(d["Z"] for d in before.dgs) / sum(Z0.values())
    assert in_verify_model(before) in ("solved", "feasible") and obj <= obj_before * (1 + 1e-9)
    cs = r.optimality["common_scale_comparison"]["common_scale"]
    assert cs is not None and obj <= cs * (1 + 1e-9)
    # the common scale (located on the rows, bracketed on the exact measure) against brentq on the
    # verification's own measure: both stop within 1e-6 relative margin of the boundary, whose slope in the
    # scale is O(1) here, so 1e-5 relative
    from scipy.optimize import brentq

    cpar = problems.min_z_parametrisation(spec.edited(lambda d: d["design"]["min_Z"].update(common_scale=True)))
    root = brentq(lambda v: worst_constraint(cpar.apply(spec, np.array([v])), "simplified", None).margin,
                  0.3 * cs, 3.0 * cs, xtol=1e-12)
    assert cs == pytest.approx(root, rel=1e-5) and cs >= root * (1 - 1e-9)
    designed = r.spec.model_dump(by_alias=True, exclude_none=True)
    out = tmp_path / "designed.yaml"
    out.write_text(yaml.safe_dump(designed), encoding="utf-8")
    code, stdout, _ = run_cli("check", out, "--model", "simplified", "--json")
    assert code == 0 and json.loads(stdout)["pass"] is True
    assert_each_smaller_coupling_fails(run_cli, tmp_path, designed, "simplified")


def test_max_droop_per_dg_on_request_is_solved_and_beats_the_proportional_design():
    """Per-DG max-droop of 6 DGs on request: ``solved`` in the simplified model and no worse than the
    proportional design (bracketing of the one common factor). ``auto`` takes the modal rows for max-droop in
    the simplified model from 50 variables on only
    (:data:`lvmg_design.design.modal.route.AUTO_MIN_VARIABLES_SIMPLIFIED_MAX_DROOP`): below, ``ssa`` ends better
    (measured here: mean m/m⁰ 1.4804 against 1.4071; docs/fleet.md)."""
    spec = common_bus(6, design={"max_droop": {"proportional": False}})
    r = max_droop(spec, formulation="modal")
    assert in_verify_model(r) == "solved", r.warnings
    prop = max_droop(common_bus(6, design={"max_droop": {"proportional": True}}))
    mean = float(np.mean([d["m"] / s.m for d, s in zip(r.dgs, spec.dgs, strict=True)]))
    mean_prop = float(np.mean([d["m"] / s.m for d, s in zip(prop.dgs, spec.dgs, strict=True)]))
    assert in_verify_model(prop) == "solved" and mean >= mean_prop * (1 - 1e-9)


def test_auto_takes_the_simplified_rows_where_measured_to_win():
    from lvmg_design.design import modal
    from lvmg_design.design.modal.route import AUTO_MIN_VARIABLES_SIMPLIFIED_MAX_DROOP as N_MD

    per_dg = {"max_droop": {"proportional": False}}
    spec = common_bus(6, design=per_dg)
    mz, md = problems.min_z_parametrisation(spec), problems.max_droop_parametrisation(spec)
    assert modal.route(spec, mz, "simplified", "simplified", None) == ("simplified", "modal")
    assert modal.route(spec, md, "simplified", "simplified", None) == ("simplified", None)
    assert modal.route(spec, md, "simplified", "simplified", "modal") == ("simplified", "modal")
    big = common_bus(N_MD, design=per_dg)
    assert modal.route(big, problems.max_droop_parametrisation(big), "simplified", "simplified", None) == \
        ("simplified", "modal")
