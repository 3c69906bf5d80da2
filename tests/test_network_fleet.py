"""Class fleets in the network models (lvmg_design.models.network_fleet) against the expanded fleet.

The expanded fleet is the same spec through :class:`NetworkModel` (every unit of a class a unit of its
own). Exactness is tested twice: on the matrices (the expanded state matrix in common/differential
coordinates is block diagonal with exactly the class network's matrix and the differential blocks)
and on the eigenvalues (as sets, with the accuracy LAPACK has on each matrix).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

from lvmg_design import build_model, load_spec
from lvmg_design.core import Model
from lvmg_design.models.network import NetworkModel
from lvmg_design.models.network_fleet import NetworkFleetModel

from .conftest import PAPER, PROBLEMS, TWO_DG

CIGRE = PROBLEMS / "cigre_lv_residential.yaml"
# bus: two classes on one common bus; feeder: the paper's two-node microgrid with the classes at different nodes
CASES = {"bus": (TWO_DG, (3, 2)), "feeder": (PAPER, (2, 3))}


def _classes(path, counts):
    spec = load_spec(path)
    return spec.model_copy(update={"dgs": [d.model_copy(update={"count": k}) for d, k in zip(spec.dgs, counts,
                                                                                              strict=True)]})


def _pair(spec, dynamic: bool, power_at: str, scenario=None):
    sc = scenario or spec.scenarios[-1]
    mf = NetworkFleetModel(spec, dynamic, power_at=power_at)
    me = NetworkModel(spec, dynamic, power_at=power_at)
    opf, ope = mf.operating_point(sc), me.operating_point(sc)
    return mf, opf, mf.linearise(opf), me, ope, me.linearise(ope)


def _coordinates(spec, sm, sme) -> np.ndarray:
    """Columns: the class network's states lifted to the expanded fleet (every copy equal, a coupling
    current split k ways), then per class and copy j = 2..k the differential direction unit 1 − unit j."""
    st, k = list(sme.states), {d.name: d.count for d in spec.dgs}
    cols = []
    for s in sm.states:
        cls = s.split(".")[1] if s.startswith("coupling.") else s.split(".")[0]
        x = np.zeros(len(st))
        for u in range(k.get(cls, 1)):
            name = s.replace(cls, f"{cls}#{u + 1}") if k.get(cls, 1) > 1 else s
            x[st.index(name)] = 1.0 / k[cls] if s.startswith("coupling.") else 1.0
        cols.append(x)
    for blk in sm.differential:
        for j in range(2, blk.count + 1):
            for s in blk.states:
                x = np.zeros(len(st))
                x[st.index(s.replace(blk.name, f"{blk.name}#1"))] = 1.0
                x[st.index(s.replace(blk.name, f"{blk.name}#{j}"))] = -1.0
                cols.append(x)
    return np.array(cols).T


def _set_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative distance |a − b| / max(|b|, 1) of the best one-to-one matching."""
    assert a.size == b.size
    cost = np.abs(a[:, None] - b[None, :]) / np.maximum(np.abs(b), 1.0)[None, :]
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def _all_eigenvalues(modal) -> np.ndarray:
    return np.concatenate([[m.eigenvalue] * m.multiplicity for m in modal.eigenvalues if not m.structural])


@pytest.mark.parametrize("case", ["bus", "feeder", "cigre"])
@pytest.mark.parametrize("dynamic", [False, True], ids=["static", "dynamic"])
@pytest.mark.parametrize("power_at", ["terminal", "node"])
def test_expanded_matrix_is_block_diagonal_with_the_class_blocks(case, dynamic, power_at):
    path, counts = CASES.get(case, (CIGRE, (2, 3, 1, 2)))
    spec = _classes(path, counts)
    _mf, _opf, sm, _me, _ope, sme = _pair(spec, dynamic, power_at)
    T = _coordinates(spec, sm, sme)
    M = np.linalg.solve(T, sme.A @ T)
    B = sla.block_diag(sm.A, *[blk.A for blk in sm.differential for _ in range(blk.count - 1)])
    scale = np.abs(sme.A).max()
    # the change of coordinates is exact (entries 0, ±1, 1/k): what differs is round-off of the two AD
    # Jacobians and of the solve, ~1e-16 of the largest entry (measured ≤ 1.4e-15 over these cases,
    # largest entries from 2e3 in network-static to 2e11 in network-dynamic with shunts)
    assert np.abs(M - B).max() <= 1e-12 * scale
    # and entry by entry where an entry is not negligible (measured ≤ 1.2e-13 relative)
    big = np.abs(B) > 1e-6 * scale
    assert np.max(np.abs(M - B)[big] / np.abs(B)[big]) <= 1e-10


@pytest.mark.parametrize("case", ["bus", "feeder"])
@pytest.mark.parametrize("dynamic", [False, True], ids=["static", "dynamic"])
@pytest.mark.parametrize("power_at", ["terminal", "node"])
def test_coupled_and_differential_modes_are_the_expanded_fleets_eigenvalues(case, dynamic, power_at):
    spec = _classes(*CASES[case])
    mf, _opf, sm, _me, _ope, sme = _pair(spec, dynamic, power_at)
    res = mf.modal(sm, participation=True)
    assert any(m.multiplicity > 1 for m in res.eigenvalues)
    la, le = _all_eigenvalues(res), np.linalg.eigvals(sme.A_r)
    assert la.size == le.size
    # network-static: well conditioned (‖A_r‖ ~ 1e4), measured ≤ 3e-15 relative. network-dynamic: the branch
    # currents make A_r stiff (‖A_r‖ ~ 1e10, shunt modes near −1e10), LAPACK's eigenvalues of the expanded
    # matrix are accurate to ~eps·‖A_r‖ times their condition, and the repeated (differential) ones are worse
    # conditioned: measured ≤ 1.5e-8 relative with power_at=terminal and ≤ 8.3e-7 with power_at=node
    # (the node-side power has the shunt resistance in its Jacobian); the block test above is the exact one
    # (and the only one on the CIGRE feeder, whose expanded network-dynamic eigenvalues LAPACK gets to only
    # ~4e-3 relative with power_at=node, measured)
    tol = 1e-10 if not dynamic else 1e-5
    assert _set_distance(la, le) <= tol


@pytest.mark.parametrize("dynamic", [False, True], ids=["static", "dynamic"])
def test_operating_point_per_unit_and_network_tables_equal_the_expanded_fleet(dynamic):
    spec = _classes(*CASES["feeder"])
    mf, opf, _sm, _me, ope, _sme = _pair(spec, dynamic, "terminal")
    k = np.array([d.count for d in spec.dgs])
    first = np.concatenate([[0], np.cumsum(k)[:-1]])
    assert opf.names == tuple(d.name for d in spec.dgs)
    assert np.array_equal(mf.unit_counts(opf), k)
    # two Newton solutions of the same power flow to 1e-11 (scaled residual): agree to ~1e-9 relative
    for name in ("P", "Q", "E", "E_droop", "delta"):
        np.testing.assert_allclose(getattr(opf, name), getattr(ope, name)[first], rtol=1e-9, atol=1e-9)
    assert opf.w_e == pytest.approx(ope.w_e, rel=1e-12)
    assert float(np.sum(k * opf.P)) == pytest.approx(float(np.sum(ope.P)), rel=1e-9)
    for a, b in zip(opf.extra["nodes"], ope.extra["nodes"], strict=True):
        assert a["V"] == pytest.approx(b["V"], rel=1e-10)
    # a class's coupling carries its k units together; lines and loads are the expanded network's
    rows_e = {r["name"]: r for r in ope.extra["branches"]}
    for r in opf.extra["branches"]:
        if r["kind"] == "coupling":
            c = [d.name for d in spec.dgs].index(r["name"])
            unit = rows_e[r["name"] + "#1"]
            assert r["units"] == k[c]
            assert r["I"] == pytest.approx(k[c] * unit["I"], rel=1e-9)
            assert r["I_unit"] == pytest.approx(unit["I"], rel=1e-9)
            assert r["P_loss"] == pytest.approx(k[c] * unit["P_loss"], rel=1e-8)
            assert r["P_from"] == pytest.approx(k[c] * unit["P_from"], rel=1e-9)
        else:
            assert r["I"] == pytest.approx(rows_e[r["name"]]["I"], rel=1e-9)
    for key, value in ope.extra["losses"].items():
        assert opf.extra["losses"][key] == pytest.approx(value, rel=1e-8, abs=1e-12)


def test_build_model_returns_the_class_network_model_for_classes():
    spec = _classes(*CASES["feeder"])
    for fid in ("network-static", "network-dynamic"):
        mdl = build_model(spec, fid)
        assert isinstance(mdl, NetworkFleetModel) and isinstance(mdl, Model) and mdl.name == fid
    single = load_spec(PAPER)
    assert type(build_model(single, "network-dynamic")) is NetworkModel


def test_network_static_reactances_take_the_count_weighted_mean_frequency():
    """network-static's reactances act at the mean DG frequency; a class counts k times in that mean, so
    a model that weighted every class once would get the common-mode eigenvalues wrong. The two classes'
    counts differ (2 and 3), so the test sees the weighting."""
    spec = _classes(*CASES["feeder"])
    mf, _opf, sm, _me, _ope, sme = _pair(spec, False, "terminal")
    la, le = _all_eigenvalues(mf.modal(sm, False)), np.linalg.eigvals(sme.A_r)

    class Unweighted(NetworkFleetModel):
        def _w_react(self, w_frame, net, x_dg=None, online=None):
            return NetworkModel._w_react(self, w_frame, net, x_dg, online)

    mu = Unweighted(spec, False)
    lu = _all_eigenvalues(mu.modal(mu.linearise(mu.operating_point(spec.scenarios[-1])), False))
    assert _set_distance(la, le) <= 1e-10          # as the test above (network-static, measured 3e-15)
    assert _set_distance(lu, le) > 1e-6            # the unweighted mean is measurably off


def test_cli_analyze_of_a_class_spec_in_network_dynamic(tmp_path, run_cli):
    text = PAPER.read_text()
    text = text.replace("  - name: DG1\n", "  - name: DG1\n    count: 2\n").replace(
        "  - name: DG2\n", "  - name: DG2\n    count: 3\n")
    path = tmp_path / "classes.yaml"
    path.write_text(text)
    code, out, err = run_cli("analyze", path, "--model", "network-dynamic", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "network-dynamic"
    sc = doc["scenarios"][0]
    assert [d["count"] for d in sc["equilibrium"]["dgs"]] == [2, 3]
    assert sc["equilibrium"]["units"] == 5
    assert any(e.get("multiplicity", 1) == 2 for e in sc["eigenvalues"])
    units = {b["name"]: b.get("units") for b in sc["equilibrium"]["branches"] if b["kind"] == "coupling"}
    assert units == {"DG1": 2, "DG2": 3}
    # all eigenvalues of the expanded fleet: 5 units x (3 droop + 2 coupling current) + line + load1 currents
    # (load2 is resistive: algebraic), structural zero included
    n = sum(e.get("multiplicity", 1) for e in sc["eigenvalues"])
    assert n == 5 * 5 + 2 + 2
    code, out, err = run_cli("analyze", path, "--model", "network-dynamic")
    assert code == 0 and "DG2 (x3)" in out and "(x2)" in out and not err.strip().startswith("Traceback")


def _expanded(spec):
    """The same fleet with every unit listed as a DG of its own (count 1)."""
    units = [d.model_copy(update={"name": f"{d.name}u{j}", "count": 1}) for d in spec.dgs for j in range(d.count)]
    return spec.model_copy(update={"dgs": units})


def test_class_design_in_network_dynamic_holds_on_the_expanded_fleet():
    """min-Z of a class fleet under the default config (network-dynamic verification): the NLP is re-run in
    network-dynamic per class and the answer meets the constraints, with the margin the class model reports,
    in the expanded fleet's exact eigenvalues."""
    from lvmg_design import check
    from lvmg_design.design import min_z

    spec = _classes(*CASES["feeder"])
    r = min_z(spec)
    assert r.status == "solved" and r.verify_model == "network-dynamic"
    assert r.continuation[-1]["model"] == "network-dynamic"
    designed = r.spec
    assert [d.count for d in designed.dgs] == [2, 3]
    ca, ce = check(designed, model="network-dynamic"), check(_expanded(designed), model="network-dynamic")
    assert ca.passed and ce.passed
    for sa, se in zip(ca.to_dict()["scenarios"], ce.to_dict()["scenarios"], strict=True):
        assert sa["binding"] == se["binding"]
        for key, m in se["margins"].items():
            # the same eigenvalues (tests above: ≤ 1e-5 relative in network-dynamic through LAPACK's accuracy on
            # the stiff expanded matrix), the margins are differences of them: 1e-6 of the natural size
            size = {"decay": 5.0, "damping": 0.1}.get(key.split(" ")[0], 1.0)
            assert sa["margins"][key] == pytest.approx(m, abs=1e-6 * max(size, abs(m)))
    # it is a boundary design: 1 % smaller couplings on every class break a constraint in the expanded fleet
    from lvmg_design.check import scenario_margin

    smaller = _expanded(designed.scale("dgs.*.coupling.Z", 0.99))
    assert min(scenario_margin(smaller, s.name, "network-dynamic")[0] for s in smaller.scenarios) < 0


@pytest.mark.parametrize("model", ["network-static", "network-dynamic"])
def test_study_batch_of_classes_equals_the_expanded_batch(model):
    """study varies a class as one field: the class batch (class network + differential blocks) gives every
    sample's margins of the expanded batch (every unit in the compiled functions)."""
    from lvmg_design.models.network_batch import NetworkBatch, margins
    from lvmg_design.models.network_fleet_batch import ClassNetworkBatch
    from lvmg_design.study import _parameters, draw_factors, problem_of, sample_spec

    spec = _classes(PROBLEMS / "paper_tolerance_study.yaml", (2, 3))
    spec = spec.model_copy(update={"constraints": spec.constraints.model_copy(
        update={"max_voltage_deviation": 5.0, "max_frequency_deviation": 3.0})})
    pr = problem_of(spec, model=model)
    factors = draw_factors(pr, 4, 1)
    par = _parameters(pr, factors)
    ec, ee = ClassNetworkBatch(spec, model), NetworkBatch(spec, model)
    for k in range(factors.shape[0]):
        rc, re_ = ec.evaluate(0, ec.parameter_vector(0, par, k)), ee.evaluate(0, ee.parameter_vector(0, par, k))
        assert rc is not None and re_ is not None
        assert rc["lam"].size == re_["lam"].size
        # every eigenvalue of the expanded fleet (network-static: ≤ 1e-10 relative as above; network-dynamic
        # through LAPACK on the stiff expanded matrix ≤ 1e-5)
        assert _set_distance(rc["lam"], re_["lam"]) <= (1e-5 if model == "network-dynamic" else 1e-10)
        mc, me = margins(rc, pr), margins(re_, pr)
        # the same eigenvalues and equilibrium from two Newton solves (1e-11) and two LAPACK calls
        # (≤ 1e-5 relative in network-dynamic, see above): margins to 1e-6 of their natural size
        for key, size in (("abscissa", 10.0), ("zeta", 0.1), ("voltage", 5.0), ("frequency", 3.0)):
            assert mc[key] == pytest.approx(me[key], abs=1e-6 * size)
    # the fallback (the full class model on the sample's spec) gives the same numbers too
    sp = sample_spec(pr, factors[0])
    mc, me = margins(ec.evaluate_spec(sp, 0), pr), margins(ee.evaluate_spec(sp, 0), pr)
    assert mc["zeta"] == pytest.approx(me["zeta"], abs=1e-7) and mc["abscissa"] == pytest.approx(me["abscissa"],
                                                                                                abs=1e-5)


def test_study_of_a_class_spec_in_network_dynamic_runs_per_class():
    from lvmg_design.study import _network_evaluator, problem_of, run_study

    spec = _classes(PROBLEMS / "paper_tolerance_study.yaml", (2, 3))
    res = run_study(spec, samples=4, seed=0, model="network-dynamic")
    assert res.samples == 4 and 0.0 <= res.probability <= 1.0
    assert type(_network_evaluator(problem_of(spec, model="network-dynamic"))).__name__ == "ClassNetworkBatch"


def test_state_budget_counts_one_unit_per_class_in_the_network_models(tmp_path, run_cli):
    from lvmg_design.limits import estimate_states

    spec = _classes(*CASES["feeder"]).model_copy()
    big = spec.model_copy(update={"dgs": [d.model_copy(update={"count": 1500}) for d in spec.dgs]})
    assert estimate_states(big, "network-dynamic") == 5 * 2 + 2 * 3           # 2 classes, 1 line + 2 loads
    assert estimate_states(big, "network-dynamic", expanded=True) == 5 * 3000 + 2 * 3   # simulate: every unit
    text = PAPER.read_text().replace("  - name: DG1\n", "  - name: DG1\n    count: 1500\n").replace(
        "  - name: DG2\n", "  - name: DG2\n    count: 1500\n")
    path = tmp_path / "big.yaml"
    path.write_text(text)
    code, out, err = run_cli("analyze", path, "--model", "network-dynamic", "--json")
    assert code == 0, err
    assert json.loads(out)["scenarios"][0]["equilibrium"]["units"] == 3000
    code, out, err = run_cli("simulate", path, "--model", "network-dynamic")
    assert code == 2 and "LVMG_MAX_STATES" in err and len(err.strip().splitlines()) == 1


def test_an_ssa_answer_beaten_by_a_verified_start_returns_the_best_verified_design():
    """auto on 20 units in 10 classes (bus, network-dynamic verification): ssa converges to a worse local
    optimum (1.120) than the simplified answer moved along its ray (1.096); the exact per-mode rows from
    that design go lower (1.022 measured). The returned design is the best row of the continuation and
    holds in the expanded fleet's exact eigenvalues."""
    import sys

    from lvmg_design import check
    from lvmg_design.design import min_z
    from lvmg_design.spec import _validate

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_design_scale import bus_fleet

    data = bus_fleet(10, "min-Z per-DG", [2] * 10)
    data["design"].pop("verify_model", None)
    r = min_z(_validate(data, None))
    assert r.ok and r.verify_model == "network-dynamic"
    rows = [c for c in r.continuation if c["model"] == "network-dynamic" and c.get("objective") is not None
            and c.get("verified")]
    assert rows
    best = min(rows, key=lambda c: c["objective"])
    # the returned design is the best verified row of the continuation, whichever stage produced it (the
    # same numbers, passed through; 1e-9 for the float round trip)
    assert [d["Z"] for d in best["dgs"]] == pytest.approx([d["Z"] for d in r.to_dict()["dgs"]], rel=1e-9)
    # (so never worse than the simplified answer moved along its ray, itself a verified row: measured
    # 1.020 against 1.096 for the ray and 1.120 for the ssa stage)
    assert check(_expanded(r.spec), model="network-dynamic").passed
