"""network-static and network-dynamic against the simplified method, each other and finite differences."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design import cli
from lvmg_design.design.netcheck import verify_with_network
from lvmg_design.errors import InfeasibleOperatingPoint
from lvmg_design.models import build_model
from lvmg_design.models.network import SHUNT_SHARE_RANGE, NetworkModel
from lvmg_design.models.simplified import SimplifiedModel
from lvmg_design.spec import Spec, load_spec, parse_spec

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper_test_microgrid.yaml"


@pytest.fixture(scope="module")
def paper() -> Spec:
    return load_spec(PAPER)


def _common_bus(spec: Spec) -> Spec:
    d = spec.model_dump(by_alias=True, exclude_none=True)
    for item in d["dgs"] + d["loads"]:
        item.pop("node", None)
    d["lines"] = []
    return parse_spec(yaml.safe_dump(d))


def _eig(model, spec):
    op = model.operating_point(spec.scenarios[0])
    return op, np.linalg.eigvals(model.linearise(op).A_r)


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative distance from each eigenvalue of ``a`` to the nearest of ``b`` (sets, not order)."""
    return max(float(np.min(np.abs(b - x)) / abs(x)) for x in a)


@pytest.mark.parametrize("form", ["no nodes", "zero line"])
def test_zero_lines_and_load_bus_powers_equal_the_exact_simplified_network(paper, form):
    """With no line impedance and powers at the load bus, network-static is (A4) exactly."""
    spec = _common_bus(paper) if form == "no nodes" else paper.replace("lines.line12.R", 0.0).replace(
        "lines.line12.X", 0.0)
    ref = SimplifiedModel(spec, "exact")
    op_s, lam_s = _eig(ref, spec)
    net = NetworkModel(spec, dynamic=False, power_at="node", reactance_at="w_n")
    op_n, lam_n = _eig(net, spec)
    # 1e-9 relative: two Newton solutions of the same equations, each to ~1e-12 relative residual
    np.testing.assert_allclose(op_n.P, op_s.P, rtol=1e-9)
    np.testing.assert_allclose(op_n.Q, op_s.Q, rtol=1e-9)
    np.testing.assert_allclose(op_n.E, op_s.E, rtol=1e-9)
    assert op_n.w_e == pytest.approx(op_s.w_e, rel=1e-12)
    assert op_n.V_L == pytest.approx(op_s.V_L, rel=1e-9)
    # 1e-8: the AD Jacobian with Kron reduction against the hand-derived (24)-(30)
    assert _match(lam_n, lam_s) < 1e-8 and _match(lam_s, lam_n) < 1e-8
    assert not op_n.extra["shunts"]      # load2 is resistive: no shunt needed here


def test_terminal_powers_include_the_coupling_losses(paper):
    """At one equilibrium, terminal power = node power + the coupling's p·R·|i|² (and the loss total agrees)."""
    spec = _common_bus(paper)
    op = NetworkModel(spec, False, power_at="node", reactance_at="w_n").operating_point(spec.scenarios[0])
    pf = op.power_flow
    i_c = pf["i"][:2]
    S_term = 1.5 * pf["E"] * np.exp(1j * pf["phi"]) * np.conj(i_c)
    R = np.array([d.coupling.impedance(spec.system.nominal_frequency).real for d in spec.dgs])
    # 1e-12: an identity of complex arithmetic on the converged currents
    np.testing.assert_allclose(S_term.real, op.P + 1.5 * R * np.abs(i_c) ** 2, rtol=1e-12)
    assert float(np.sum(1.5 * R * np.abs(i_c) ** 2)) == pytest.approx(op.extra["losses"]["P_couplings"], rel=1e-12)
    at_term = NetworkModel(spec, False, reactance_at="w_n").operating_point(spec.scenarios[0])
    assert float(np.sum(at_term.P)) > float(np.sum(op.P))      # the inverter also supplies the coupling loss


def test_network_static_is_the_quasi_static_limit_of_network_dynamic(paper):
    """Shrinking every inductance, the slow eigenvalues of network-dynamic tend to network-static's."""
    errors = []
    for eps in (1e-1, 1e-2, 1e-3):
        spec = (paper.scale("dgs.*.coupling.L", eps).scale("lines.*.X", eps).scale("loads.load1.X", eps))
        _, lam_static = _eig(NetworkModel(spec, dynamic=False), spec)
        _, lam_dyn = _eig(NetworkModel(spec, dynamic=True), spec)
        errors.append(_match(lam_static, lam_dyn))
    # first order in eps (a singular perturbation): each decade of eps takes a decade of error,
    # within a factor 3 of slack for the higher-order terms
    assert errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3
    assert errors[2] < 2e-3        # measured 7e-4 at eps = 1e-3


@pytest.mark.parametrize("dynamic", [False, True])
def test_ad_state_matrix_equals_finite_differences_of_the_nonlinear_model(paper, dynamic):
    model = NetworkModel(paper, dynamic=dynamic)
    sc = paper.scenarios[0]
    sm = model.linearise(model.operating_point(sc))
    nl = model.nonlinear(sc)
    f = lambda x: np.array(nl.f(x, nl.p0)).ravel()  # noqa: E731
    scale = np.abs(sm.A).max(axis=1)
    # the equilibrium: f(x0) = 0 relative to the size of each row's dynamics
    assert np.all(np.abs(f(nl.x0)) <= 1e-8 * scale * np.maximum(np.abs(nl.x0).max(), 1.0))
    n = nl.x0.size
    A_fd = np.empty((n, n))
    for j in range(n):
        h = 1e-6 * max(abs(nl.x0[j]), 1.0)
        e = np.zeros(n)
        e[j] = h
        A_fd[:, j] = (f(nl.x0 + e) - f(nl.x0 - e)) / (2 * h)
    # central differences with a 1e-6 relative step: truncation ~1e-12 and rounding ~1e-10 relative
    # to each row's largest entry; 1e-6 leaves room for the stiff shunt rows (|A| ~ 1e10)
    np.testing.assert_array_less(np.abs(A_fd - sm.A).max(axis=1), 1e-6 * scale)
    # the null vector of the angle reference (currents rotate with the angles): A·v = 0
    assert np.abs(sm.A @ sm.null_vector).max() < 1e-9 * np.abs(sm.A).max()


def test_results_do_not_depend_on_the_shunt_within_its_stated_range(paper):
    lo, hi = SHUNT_SHARE_RANGE
    ops, lams = [], []
    for share in (lo, hi):
        model = NetworkModel(paper, dynamic=True, shunt_share=share)
        op, lam = _eig(model, paper)
        ops.append(op)
        lams.append(lam[np.abs(lam) < 1e4])         # the DG and network modes, not the shunt's own
        # the share stated in the output is the share asked for (to 1 %: at V ≠ V_n)
        assert op.extra["shunts"][0]["share_of_load"] == pytest.approx(share, rel=2e-2)
    # 1e-3 relative: the shunt takes at most 1e-4 of the load power, which moves the powers and
    # eigenvalues by about that much
    np.testing.assert_allclose(ops[0].P, ops[1].P, rtol=1e-3)
    assert len(lams[0]) == len(lams[1])
    assert _match(lams[0], lams[1]) < 1e-3


def test_symbolic_linearisation_matches_the_numeric_one(paper):
    import casadi as ca

    for dynamic in (False, True):
        model = NetworkModel(paper, dynamic=dynamic)
        sc = paper.scenarios[0]
        sm = model.linearise(model.operating_point(sc))
        from lvmg_design.models.simplified import CommonBus

        bus = CommonBus.from_spec(paper)
        params = {k: ca.SX.sym(k, bus.N) for k in ("Z", "theta", "m", "n")}
        sym = model.symbolic(sc, params)
        args = [sym.unknowns, *params.values()]
        F = ca.Function("F", args, [sym.residual, sym.A_r, sym.inequalities])
        r, A_r, h = (np.array(a) for a in F(sym.guess, bus.Z, bus.theta, bus.m, bus.n))
        assert np.abs(r).max() < 1e-9            # the guess is the converged power flow
        assert np.all(h > 0)
        # 1e-9 of the largest entry: the same AD expressions evaluated through two graphs
        assert np.abs(A_r - sm.A_r).max() < 1e-9 * np.abs(sm.A_r).max()
        assert sym.residual.shape[0] == sym.unknowns.shape[0]


def test_infeasible_power_flow_reports_the_residual(paper):
    heavy = paper.scale("loads.*.R", 1e-3).scale("loads.load1.X", 1e-3)
    with pytest.raises(InfeasibleOperatingPoint, match="residual"):
        NetworkModel(heavy, dynamic=False).operating_point(heavy.scenarios[0])


def test_cli_analyze_with_network_models(paper, capsys):
    for model in ("network-static", "network-dynamic"):
        assert cli.run(["analyze", str(PAPER), "--model", model, "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc["model"] == model
        sc = doc["scenarios"][0]
        assert sc["equilibrium_method"] == "power-flow"
        assert [nd["name"] for nd in sc["equilibrium"]["nodes"]] == ["bus1", "bus2"]
        assert sc["equilibrium"]["shunts"][0]["node"] == "bus1"
        assert any("shunt" in w for w in sc["warnings"])
        n_states = 6 if model == "network-static" else 6 + 2 * 4   # 2 couplings, line, load1
        assert sum(e.get("multiplicity", 1) for e in sc["eigenvalues"]) == n_states
    assert build_model(paper, "network-dynamic").name == "network-dynamic"


def test_verify_with_network_reports_both_verdicts(paper):
    out = verify_with_network(paper, paper)
    assert out["model"] == "network-dynamic" and out["stable"] and out["simplified_stable"] and out["agree"]
    assert out["critical"]["re"] < 0 and "confirms" in out["message"] and out["meets_constraints"]
    assert out["scenarios"][0]["margins"]["decay (1/s)"] == pytest.approx(-out["critical"]["re"], rel=1e-12)


def test_verify_with_network_says_when_the_models_disagree(paper):
    # m x 3: past network-dynamic's boundary (x 2.89, README) but well inside the simplified one
    designed = paper.scale("dgs.*.m", 3.0)
    out = verify_with_network(paper, designed)
    assert out["simplified_stable"] and not out["stable"] and not out["agree"]
    assert out["critical"]["re"] > 0 and "disagree" in out["message"] and "UNSTABLE" in out["message"]


def test_symbolic_parameters_are_wired_like_the_spec(paper):
    """Solve the symbolic equilibrium at a changed coupling and droop: A_r equals that spec's numeric one."""
    import casadi as ca

    from lvmg_design.models.simplified import CommonBus

    bus = CommonBus.from_spec(paper)
    changed = paper.scale("dgs.DG1.coupling.Z", 1.3).scale("dgs.DG2.m", 0.8)
    new = CommonBus.from_spec(changed)
    for dynamic in (False, True):
        model = NetworkModel(paper, dynamic=dynamic)
        sc = paper.scenarios[0]
        params = {k: ca.SX.sym(k, bus.N) for k in ("Z", "theta", "m", "n")}
        sym = model.symbolic(sc, params)
        pvec = ca.vertcat(*params.values())
        G = ca.Function("G", [sym.unknowns, pvec], [sym.residual])
        solve = ca.rootfinder("solve", "newton", G, {"abstol": 1e-12})
        pnum = np.concatenate([new.Z, new.theta, new.m, new.n])
        u = np.array(solve(sym.guess, pnum)).ravel()
        A_r = np.array(ca.Function("A", [sym.unknowns, pvec], [sym.A_r])(u, pnum))
        ref = NetworkModel(changed, dynamic=dynamic)
        A_ref = ref.linearise(ref.operating_point(sc)).A_r
        # 1e-8 of the largest entry: two Newton solutions (1e-12) of the same equations
        assert np.abs(A_r - A_ref).max() < 1e-8 * np.abs(A_ref).max()


def test_fleet_of_identical_units_equals_separate_units(paper):
    d = paper.model_dump(by_alias=True, exclude_none=True)
    d["dgs"][1]["count"] = 2
    fleet = parse_spec(yaml.safe_dump(d))
    d["dgs"][1]["count"] = 1
    d["dgs"].append({**d["dgs"][1], "name": "DG2b"})
    separate = parse_spec(yaml.safe_dump(d))
    _, lam_f = _eig(NetworkModel(fleet, dynamic=True), fleet)
    _, lam_s = _eig(NetworkModel(separate, dynamic=True), separate)
    slow = lambda lam: lam[np.abs(lam) < 1e4]  # noqa: E731
    # 1e-7: the same equations in the same order; only the shunt-dominated fast modes are left out,
    # whose absolute rounding (~1e-16·1e10) is large
    assert len(slow(lam_f)) == len(slow(lam_s)) and _match(slow(lam_f), slow(lam_s)) < 1e-7


def test_capacitive_load_is_a_spec_error_naming_the_load(paper, tmp_path, capsys):
    d = paper.model_dump(by_alias=True, exclude_none=True)
    d["loads"][0]["X"] = -5.0
    path = tmp_path / "cap.yaml"
    path.write_text(yaml.safe_dump(d))
    assert cli.run(["analyze", str(path), "--model", "network-static"]) == 2
    err = capsys.readouterr().err
    assert "loads[0]" in err and "capacitive" in err and len(err.strip().splitlines()) == 1


def test_resistive_coupling_and_line_need_no_shunt(paper):
    spec = paper.replace("dgs.DG1.coupling.L", 0.0).replace("lines.line12.X", 0.0)
    model = NetworkModel(spec, dynamic=True)
    op = model.operating_point(spec.scenarios[0])
    sm = model.linearise(op)
    assert op.extra["shunts"] == [] and not op.warnings     # bus1 reaches DG1's source resistively
    # states: 6 DG + DG2's coupling and load1 (d, q each); DG1's coupling and the line are algebraic
    assert sm.n == 6 + 4
    assert np.abs(sm.A @ sm.null_vector).max() < 1e-9 * np.abs(sm.A).max()


def test_network_dynamic_matches_an_independent_dq_model_of_the_paper_microgrid(paper):
    """A hand-written dq model (explicit node voltages, numpy complex) linearised by finite differences.

    bus1: DG1's coupling, load1 (47 + j56.5 ohm at w_n) and the line; every branch inductive, so
    the shunt of the documented rule holds its voltage, v1 = R_sh·(i_c1 − i_line − i_load1);
    bus2: DG2's coupling, the line and load2 (47 ohm), v2 = 47·(i_c2 + i_line).
    """
    share = 1e-4                                       # a softer shunt keeps the FD Jacobian accurate
    model = NetworkModel(paper, dynamic=True, shunt_share=share)
    op, lam = _eig(model, paper)
    s = paper.system
    p, w_n, V = s.p, s.nominal_frequency, s.nominal_voltage
    w_e = op.w_e
    R_sh = p * V**2 / (share * p * V**2 * (47 / (47**2 + 56.5**2) + 1 / 47))
    Rc, Lc = np.array([0.11, 0.19]), np.array([0.77e-3, 1.57e-3])
    Rl, Ll = 0.0815, 0.068 / w_n
    Rd, Ld = 47.0, 56.5 / w_n
    m, n, wf = np.array([0.005, 0.0025]), np.array([0.01, 0.005]), 31.85

    def f(x):
        E, phi, w = x[0:2], x[2:4], x[4:6]
        i = x[6:10] + 1j * x[10:14]                    # coupling 1, coupling 2, line 1->2, load1
        v1 = R_sh * (i[0] - i[2] - i[3])
        v2 = 47.0 * (i[1] + i[2])
        e = E * np.exp(1j * phi)
        S = p * e * np.conj(i[:2])
        di = np.array([
            (e[0] - v1 - (Rc[0] + 1j * w_e * Lc[0]) * i[0]) / Lc[0],
            (e[1] - v2 - (Rc[1] + 1j * w_e * Lc[1]) * i[1]) / Lc[1],
            (v1 - v2 - (Rl + 1j * w_e * Ll) * i[2]) / Ll,
            (v1 - (Rd + 1j * w_e * Ld) * i[3]) / Ld,
        ])
        return np.concatenate([wf * (s.E_s - n * S.imag - E), w - w_e, wf * (s.w_s - m * S.real - w),
                               di.real, di.imag])

    pf = op.power_flow
    i_e = pf["i"][[0, 1, 2, 3]]                        # couplings, line12, load1 (load2 and shunt algebraic)
    x0 = np.concatenate([pf["E"], pf["phi"], [w_e, w_e], i_e.real, i_e.imag])
    assert np.abs(f(x0)[:6]).max() < 1e-6             # the power flow is this model's equilibrium too
    A = np.empty((14, 14))
    for j in range(14):
        h = 1e-7 * max(abs(x0[j]), 1.0)
        e = np.zeros(14)
        e[j] = h
        A[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    lam_ref = np.linalg.eigvals(A)
    lam_ref = np.delete(lam_ref, np.argmin(np.abs(lam_ref)))          # the structural zero
    slow = lam[np.abs(lam) < 1e4]
    # 1e-6 relative (measured 4e-8): finite differences with a 1e-7 step of a Jacobian whose shunt
    # rows reach 1e9; both directions, so no mode is missing on either side
    assert _match(slow, lam_ref) < 1e-6 and _match(lam_ref[np.abs(lam_ref) < 1e4], slow) < 1e-6


def test_symbolic_keys_left_out_keep_the_spec_values(paper):
    """min-Z passes only Z and theta: m and n must come from the spec (as SimplifiedModel.symbolic)."""
    import casadi as ca

    from lvmg_design.models.simplified import CommonBus

    bus = CommonBus.from_spec(paper)
    model = NetworkModel(paper, dynamic=False)
    sc = paper.scenarios[0]
    sm = model.linearise(model.operating_point(sc))
    params = {k: ca.SX.sym(k, bus.N) for k in ("Z", "theta")}
    sym = model.symbolic(sc, params)
    F = ca.Function("F", [sym.unknowns, *params.values()], [sym.A_r])
    A_r = np.array(F(sym.guess, bus.Z, bus.theta))
    # same AD expressions through two graphs: 1e-9 of the largest entry
    assert np.abs(A_r - sm.A_r).max() < 1e-9 * np.abs(sm.A_r).max()
