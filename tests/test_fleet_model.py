"""check and sweep of a class fleet go through FleetModel: multiplicities, and the same answers as
the expanded fleet (every unit listed on its own, the dense per-unit model) for small counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from lvmg_design import build_model, check, load_spec, sweep
from lvmg_design.core import Model
from lvmg_design.models.fleet import FleetModel
from lvmg_design.models.simplified import SimplifiedModel

TWO_DG = Path(__file__).resolve().parents[1] / "problems" / "parametric_two_dg.yaml"
COUNTS = (3, 2)


def _classes_and_expanded():
    """Two DG classes (x 3, x 2, different droops) sharing a load whose stability a sweep of the
    couplings crosses: as classes and listed unit by unit."""
    spec = load_spec(TWO_DG).replace("dgs.DG2.m", 0.0015)
    pairs = list(zip(spec.dgs, COUNTS, strict=True))
    agg = spec.model_copy(update={"dgs": [d.model_copy(update={"count": k}) for d, k in pairs]})
    units = [d.model_copy(update={"name": f"{d.name}u{j}"}) for d, k in pairs for j in range(k)]
    return agg, spec.model_copy(update={"dgs": units})


def _expand(eigs: list[dict]) -> np.ndarray:
    return np.concatenate([[complex(e["re"], e["im"])] * e.get("multiplicity", 1) for e in eigs])


def _set_distance(a: np.ndarray, b: np.ndarray) -> float:
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def test_build_model_returns_the_class_model_where_classes_apply():
    agg, expanded = _classes_and_expanded()
    assert isinstance(build_model(agg), FleetModel)
    assert isinstance(build_model(expanded), SimplifiedModel)
    for mdl in (build_model(agg), build_model(expanded), build_model(agg, "network-static")):
        assert isinstance(mdl, Model)            # every model implements the protocol


def test_check_of_classes_reports_multiplicities_and_agrees_with_the_expanded_fleet():
    agg, expanded = _classes_and_expanded()
    ca, ce = check(agg).to_dict(), check(expanded).to_dict()
    assert ca["pass"] == ce["pass"]
    for sa, se in zip(ca["scenarios"], ce["scenarios"], strict=True):
        assert any(e.get("multiplicity", 1) > 1 for e in sa["eigenvalues"])
        assert not any(e.get("multiplicity", 1) > 1 for e in se["eigenvalues"])
        la, le = _expand(sa["eigenvalues"]), _expand(se["eigenvalues"])
        assert la.size == le.size == 3 * sum(COUNTS)
        scale = np.abs(le).max()
        # two LAPACK spectra of one operator (3 x 3 blocks + 6 x 6 against 15 x 15, with
        # repeated eigenvalues in the dense one): rounding far below 1e-8 of the largest |λ|
        assert _set_distance(la, le) < 1e-8 * scale
        for key, v in se["margins"].items():
            if key.endswith("factor (-)") and v is None:
                assert sa["margins"][key] is None                # no constraint binds in either
            elif key.endswith("factor (-)"):
                # both located by Brent to 1e-7 relative (check.py _RTOL): agree to 1e-6
                assert sa["margins"][key] == pytest.approx(v, rel=1e-6)
            else:
                # margins are differences of eigenvalue quantities of size ~|λ| (or ζ ≤ 1)
                assert sa["margins"][key] == pytest.approx(v, abs=1e-8 * scale)
        assert sa["binding"] == se["binding"]
        assert all(sa["margins"][k] is not None for k in ("Z factor (-)", "m factor (-)"))


def test_sweep_of_classes_reports_multiplicities_and_agrees_with_the_expanded_fleet():
    agg, expanded = _classes_and_expanded()
    args = ("dgs.*.coupling.Z", 0.05, 1.0, 6)
    sa, se = sweep(agg, *args, log=True).to_dict(), sweep(expanded, *args, log=True).to_dict()
    assert len(sa["points"]) == len(se["points"])
    for pa, pe in zip(sa["points"], se["points"], strict=True):
        assert pa["stable"] == pe["stable"]
        if not pe["feasible"]:
            continue
        assert any(e.get("multiplicity", 1) > 1 for e in pa["eigenvalues"])
        la, le = _expand(pa["eigenvalues"]), _expand(pe["eigenvalues"])
        assert la.size == le.size == 3 * sum(COUNTS)
        assert _set_distance(la, le) < 1e-8 * np.abs(le).max()      # as in the check test
    assert sa["crossings"] and [c["from"] for c in sa["crossings"]] == [c["from"] for c in se["crossings"]]
    for a, e in zip(sa["crossings"], se["crossings"], strict=True):
        assert a["value"] == pytest.approx(e["value"], rel=1e-6)       # both located to 1e-6 (CONTRACT)


def test_check_of_a_million_units_in_classes_finishes():
    spec, _ = _classes_and_expanded()
    big = spec.model_copy(update={"dgs": [d.model_copy(update={"count": 500_000}) for d in spec.dgs]})
    big = big.replace("loads.load.P", 500_000 * 10e3).replace("loads.load.Q", 500_000 * 6e3)
    out = check(big).to_dict()
    total = sum(e.get("multiplicity", 1) for e in out["scenarios"][0]["eigenvalues"])
    assert total == 3 * 1_000_000


@pytest.mark.parametrize("equilibrium", ["analytic", "exact"])
def test_symbolic_class_linearisation_has_the_expanded_fleets_eigenvalues(equilibrium):
    # the design NLP's class linearisation (FleetModel.symbolic: coupled class matrix + one differential block
    # per class, multiplicity count - 1), evaluated at the spec's own values, against the numeric per-unit model
    # of the expanded fleet (every unit its own states): the same 3N - 1 eigenvalues
    import casadi as ca

    from lvmg_design.linear import ClassLinearisation

    agg, expanded = _classes_and_expanded()
    mdl = build_model(agg, equilibrium=equilibrium)
    sc = agg.scenarios[0]
    sl = mdl.symbolic(sc, {})
    assert isinstance(sl, ClassLinearisation) and sl.method == equilibrium
    u = sl.unknowns
    if u.numel():   # exact: the unknowns' start is the class equilibrium; its residual is zero there
        assert float(np.max(np.abs(np.asarray(ca.Function("r", [u], [sl.residual])(sl.guess))))) < 1e-9

    def value(expr):
        return np.asarray(ca.Function("f", [u], [expr])(sl.guess), float)

    lam = [np.linalg.eigvals(value(sl.A_r))]
    for (name, D), k in zip(sl.differential, COUNTS, strict=True):
        assert name in agg.dg_names
        lam += [np.linalg.eigvals(value(D))] * (k - 1)
    lam = np.concatenate(lam)
    ref_mdl = SimplifiedModel(expanded, equilibrium)
    ref = np.linalg.eigvals(np.asarray(ref_mdl.linearise(ref_mdl.operating_point(expanded.scenarios[0])).A_r, float))
    # two eigen-solvers on matrices of ~1e3 entries (w_f, m·P): 1e-8 of the largest |λ| is round-off
    assert _set_distance(lam, ref) <= 1e-8 * float(np.max(np.abs(ref)))
