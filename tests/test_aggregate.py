"""Exact class aggregation and the structured path against the expanded, dense fleet."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.optimize import linear_sum_assignment

from lvmg_design import aggregate as ag
from lvmg_design.analysis import analyze, analyze_scenario
from lvmg_design.cli import run
from lvmg_design.examples import synthetic_fleet
from lvmg_design.models.simplified import SimplifiedModel
from lvmg_design.spec import load_spec, parse_spec

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper_test_microgrid.yaml"


def _classes_and_expanded(counts=(3, 2)):
    """The paper microgrid with DG1 x counts[0], DG2 x counts[1]: as classes and listed unit by unit."""
    spec = load_spec(PAPER)
    pairs = list(zip(spec.dgs, counts, strict=True))
    agg = spec.model_copy(update={"dgs": [d.model_copy(update={"count": k}) for d, k in pairs]})
    units = [d.model_copy(update={"name": f"{d.name}u{j}"}) for d, k in pairs for j in range(k)]
    return agg, spec.model_copy(update={"dgs": units})


def _spectrum(modal) -> np.ndarray:
    return np.concatenate([[m.eigenvalue] * m.multiplicity for m in modal.eigenvalues])


def _max_set_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance after the best one-to-one matching (eigenvalues are sets, not sequences)."""
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


@pytest.mark.parametrize("equilibrium", ["analytic", "exact"])
def test_classes_match_the_expanded_fleet(equilibrium):
    agg, expanded = _classes_and_expanded()
    ra = analyze(agg, equilibrium=equilibrium).scenarios[0]
    re_ = analyze(expanded, equilibrium=equilibrium).scenarios[0]   # foundation path: every count is 1
    la, le = _spectrum(ra.modal), _spectrum(re_.modal)
    assert la.size == le.size == 3 * 5                               # sum of multiplicities = 3 x units
    scale = np.abs(le).max()
    # both are LAPACK spectra of the same operator (dense 15 x 15 vs 3 x 3 blocks + 6 x 6):
    # rounding of a few eps x |A| x condition, far below the 1e-9 used
    assert _max_set_distance(la, le) < 1e-9 * scale
    assert any(m.multiplicity == 2 for m in ra.modal.eigenvalues)   # DG1's differential modes (3 - 1)
    assert ra.modal.critical.re == pytest.approx(re_.modal.critical.re, abs=1e-9 * scale)
    # the class equilibrium is that of every unit of the class (same equations, weighted sums);
    # the exact one comes from Newton to 1e-12 relative residual
    np.testing.assert_allclose(np.repeat(ra.op.P, [3, 2]), re_.op.P, rtol=1e-9)
    np.testing.assert_allclose(np.repeat(ra.op.Q, [3, 2]), re_.op.Q, rtol=1e-9)
    # the expanded class matrix is the foundation's state matrix of the expanded fleet (to rounding)
    full = ra.state_matrix.expanded()
    np.testing.assert_allclose(full.A, re_.state_matrix.A, rtol=0, atol=1e-10 * np.abs(full.A).max())


def test_rank_two_form_is_the_published_state_matrix():
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(7, seed=3)))
    model = SimplifiedModel(spec)
    op = model.operating_point(spec.scenarios[0])
    sm = model.linearise(op)
    bus, counts = ag.class_bus(spec)
    rt = ag.rank_two(op.P, op.Q, op.E, op.V_L, bus, counts)
    # the same numbers assembled two ways (outer products of (24)-(30) vs blocks + rank 2)
    np.testing.assert_allclose(rt.dense(), sm.A, rtol=0, atol=1e-13 * np.abs(sm.A).max())
    # the 2-column coupling really has rank 2 (it is what makes the structured solvers possible)
    coupling = rt.dense() - ag.RankTwo(rt.D, rt.U, 0 * rt.G, rt.B, counts).dense()
    assert np.linalg.matrix_rank(coupling) == 2


def test_resolvent_by_adjugate():
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(4, seed=1)))
    sr = analyze(spec).scenarios[0]
    bus, counts = ag.class_bus(spec)
    rt = ag.rank_two(sr.op.P, sr.op.Q, sr.op.E, sr.op.V_L, bus, counts)
    lam = np.array([-3.0 + 40j, 12.5 - 1j])
    RU, BR = ag.resolvent_products(lam, rt)
    for i, lv in enumerate(lam):
        for c in range(rt.C):
            R = np.linalg.inv(lv * np.eye(3) - rt.D[c])
            # well-conditioned 3 x 3 inverses: agreement to rounding
            np.testing.assert_allclose(RU[i, c], R @ rt.U[c], rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(BR[i, c], rt.B[c] @ R, rtol=1e-12, atol=1e-14)


def test_structured_participation_matches_dense():
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(120, seed=2)))   # 360 states: structured path
    assert ag.uses_fleet_path(spec)
    fast = analyze(spec).scenarios[0]
    dense = analyze_scenario(SimplifiedModel(spec), spec.scenarios[0])   # foundation, dense eig + lift
    la = np.array([m.eigenvalue for m in fast.modal.eigenvalues])
    ld = np.array([m.eigenvalue for m in dense.modal.eigenvalues])
    assert _max_set_distance(la, ld) < 1e-8 * np.abs(ld).max()       # same LAPACK call on the same A_r
    assert "structured eigenvectors" in " ".join(fast.notes)
    by_eig = {round(m.re, 6) + 1j * round(m.im, 6): m for m in dense.modal.modes}
    checked = 0
    for m in fast.modal.modes:
        ref = by_eig.get(round(m.re, 6) + 1j * round(m.im, 6))
        if ref is None:
            continue
        for state, value in m.participation.items():
            # participation of well-separated modes from two eigenvector algorithms; 1e-6 absolute
            # covers the conditioning of the dense left/right vectors of a 360-state matrix
            assert value == pytest.approx(ref.participation[state], abs=1e-6)
        checked += 1
    assert checked > 100


def test_analyze_json_reports_multiplicity(tmp_path, capsys):
    doc = synthetic_fleet(1000, classes=4, seed=5)
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert run(["analyze", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    sc = out["scenarios"][0]
    assert sum(e.get("multiplicity", 1) for e in sc["eigenvalues"]) == 3 * 1000
    assert [d["count"] for d in sc["equilibrium"]["dgs"]] == [250] * 4
    assert any(e.get("multiplicity") == 249 for e in sc["eigenvalues"])
    assert sc["equilibrium"]["units"] == 1000


def _fleet_matrix(units: int, classes: int | None = None, seed: int = 0) -> ag.FleetStateMatrix:
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(units, classes=classes, seed=seed)))
    op, bus, counts = ag.class_operating_point(spec, spec.scenarios[0], "auto")
    return ag.fleet_state_matrix(op, bus, counts)


@pytest.mark.parametrize("units, classes", [(60, None), (900, 30)])
def test_secular_solver_matches_lapack(units, classes):
    from lvmg_design import secular

    sm = _fleet_matrix(units, classes)
    lam = np.linalg.eigvals(sm.A_r)
    # the log-derivative of det(λ − A_r) by structure equals Σ 1/(z − λ_i) from the dense spectrum
    z = np.array([3.0 + 50j, -20.0 - 7j])
    dense = np.array([np.sum(1.0 / (zz - lam)) for zz in z])
    # both sides are sums of ~200 well-separated terms: agreement to rounding, 1e-10 relative
    np.testing.assert_allclose(secular.log_derivative(z, sm.structured), dense, rtol=1e-10)
    # and so does the partial-fraction form the solver iterates with (eigenvectors of 3 x 3 blocks)
    pf = secular.PoleForm.of(sm.structured)
    np.testing.assert_allclose(secular.log_derivative_poles(z, pf, sm.structured.G), dense, rtol=1e-10)
    res = secular.solve(sm.structured)
    assert res.converged and res.eigenvalues.size == sm.A_r.shape[0]
    # Newton stops at 1e-13 relative correction; LAPACK is backward stable: far below 1e-10
    assert _max_set_distance(res.eigenvalues, lam) < 1e-10 * np.abs(lam).max()
    assert secular.power_sums_agree(res.eigenvalues, sm.A_r)
    wrong = res.eigenvalues.copy()
    wrong[np.argmax(wrong.real)] += 1.0                     # one eigenvalue 1/s off: must be caught
    assert not secular.power_sums_agree(wrong, sm.A_r)


def test_analyze_uses_the_secular_solver_for_large_fleets():
    spec = parse_spec(yaml.safe_dump(synthetic_fleet(210, seed=4)))   # 629 reduced states
    sr = analyze(spec).scenarios[0]
    assert any("secular" in n for n in sr.notes)
    got = np.array([m.eigenvalue for m in sr.modal.eigenvalues if not m.structural])
    ref = np.linalg.eigvals(sr.state_matrix.A_r)
    assert _max_set_distance(got, ref) < 1e-10 * np.abs(ref).max()    # as in the solver test
    # real eigenvalues are reported as real (one mode per conjugate pair, as LAPACK's real Schur form)
    assert sum(m.im == 0 for m in sr.modal.modes) == int(np.sum(ref.imag == 0))


def test_identical_units_listed_one_by_one_fall_back_to_lapack():
    doc = synthetic_fleet(210, seed=4)
    doc["dgs"][1] = {**doc["dgs"][0], "name": "twin"}              # two identical units, not a class
    sr = analyze(parse_spec(yaml.safe_dump(doc))).scenarios[0]
    assert any("LAPACK" in n for n in sr.notes)
    got = np.array([m.eigenvalue for m in sr.modal.eigenvalues if not m.structural])
    assert _max_set_distance(got, np.linalg.eigvals(sr.state_matrix.A_r)) == 0.0   # the very same call
