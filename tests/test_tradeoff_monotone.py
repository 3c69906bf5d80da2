"""The Z–droop trade-off is monotone, or each fall is shown to be physical (issue 15 point 3)."""

from __future__ import annotations

import dataclasses

import pytest

from lvmg_design.certify import worst_margin
from lvmg_design.spec import load_spec, parse_spec
from lvmg_design.tradeoff import MONOTONE_RTOL, tradeoff
from tests.conftest import in_verify_model

from .test_robust import SPEC


def with_couplings(spec, dgs):
    for d in dgs:
        spec = spec.replace(f"dgs.{d['name']}.coupling.Z", d["Z"])
    return spec


def test_network_dynamic_tradeoff_falls_only_where_physics_says_so():
    # the tolerance example in network-dynamic, zeta >= 0.1: the decay floor binds at low droop, where a
    # network mode decays faster with more droop, so sum Z falls by ~0.3 % from x0.25 to x0.75; then the
    # damping floor binds and the curve rises
    sp = load_spec("problems/paper_tolerance_robust.yaml")
    res = tradeoff(sp, 0.25, 1.0, 4, min_damping=[0.1])
    pts = res.points
    assert all(p["status"] == "solved" and p["verified"] for p in pts)
    for a, b in zip(pts, pts[1:], strict=False):
        if a["monotone"]:
            assert b["sum_Z"] >= a["sum_Z"] * (1 - MONOTONE_RTOL)   # non-decreasing (round-off of brentq)
        else:
            # independently of the check (analyze, not certify.verify): b's design at a's droop violates
            # the constraints, so a's larger sum Z is needed there
            at_a = with_couplings(sp.replace("constraints.min_damping_ratio", 0.1).scale("dgs.*.m", a["droop_factor"]),
                                  b["dgs"])
            assert worst_margin(at_a, "network-dynamic") < 0
            assert a["binding"] == "constraints.min_decay_rate" and "physical" in a["monotone_note"]
    assert [p["monotone"] for p in pts] == [False, False, True, True]
    assert pts[-1]["sum_Z"] > pts[-2]["sum_Z"]                    # the damping floor: more droop, more Z


def test_a_non_minimal_point_is_repaired(monkeypatch):
    # a solver artefact, made on purpose: the min-Z answer at droop x1.0 comes back 50 % over-coupled (still
    # verified, not minimal), so sum Z falls to the next point; the check finds that the next point's design
    # holds at x1.0 too and takes it, and the curve is monotone again
    import lvmg_design.design as design
    from lvmg_design.design.problems import _dg_rows

    real = design.min_z

    def sloppy(sp, **kw):
        res = real(sp, **kw)
        if in_verify_model(res) in ("solved", "feasible") and sp.dgs[0].m == pytest.approx(0.005):  # droop x1.0
            big = res.spec.scale("dgs.*.coupling.Z", 1.5)
            res = dataclasses.replace(res, spec=big, dgs=_dg_rows(big, {d.name for d in big.dgs}))
        return res

    monkeypatch.setattr(design, "min_z", sloppy)
    sp = parse_spec(SPEC)
    res = tradeoff(sp, 0.75, 1.25, 3)
    pts = res.points
    assert "repaired" in pts[1] and pts[1]["status_in_verify_model"] == "feasible" and pts[1]["monotone"]
    assert pts[1]["sum_Z"] == pytest.approx(pts[2]["sum_Z"], rel=1e-12)
    z = [p["sum_Z"] for p in pts]
    assert all(b >= a * (1 - MONOTONE_RTOL) for a, b in zip(z, z[1:], strict=False))
    # the repaired point is a real design: it meets the constraints at its droop (exact eigenvalues)
    at1 = with_couplings(sp.scale("dgs.*.m", 1.0), pts[1]["dgs"])
    assert worst_margin(at1, "simplified") >= 0
    assert "repaired" in res.text()
