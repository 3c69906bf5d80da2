"""simulate: the nonlinear model against the closed form, the fitted mode against the eigenvalue,
the final state against the equilibrium after the events, and the command's contract."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lvmg_design.models.simplified import (
    CommonBus,
    SimplifiedModel,
    exact_equilibrium,
    load_bus_phasor,
    powers,
    state_matrix,
)
from lvmg_design.ops import NP
from lvmg_design.simulate import matrix_pencil, simulate
from tests.conftest import PROBLEMS

PAPER = PROBLEMS / "paper_test_microgrid.yaml"


@pytest.fixture(scope="module")
def paper():
    from lvmg_design.spec import load_spec

    return load_spec(PAPER)


@pytest.fixture(scope="module")
def small_step(paper):
    """A 2 % load step on the published microgrid, long enough for the mode (−14/s) to die out."""
    return simulate(paper, events=["t=0.05 load_scale=1.02"], t_end=1.5, dt=2e-3)


def test_jacobian_of_nonlinear_model_is_the_state_matrix(paper):
    """AD of the nonlinear RHS at the exact equilibrium equals the closed form (24)-(30)."""
    spec = paper.replace("dgs.DG2.count", 2)          # a fleet: units DG2#1, DG2#2
    model = SimplifiedModel(spec, "exact")
    sc = spec.scenarios[0]
    nl = model.nonlinear(sc)
    assert nl.units == ("DG1", "DG2#1", "DG2#2")
    r = nl.rhs(nl.x0, nl.p0)
    # at rest: the exact equilibrium solves (A4) to 1e-12 relative; RHS entries scale with w_f·E ~ 4e3
    assert np.max(np.abs(r)) < 1e-7
    op = model.operating_point(sc)
    A = state_matrix(op.P, op.Q, op.E, op.V_L, model.bus(sc))
    # both are exact derivatives of the same equations; 1e-9 relative is round-off
    assert np.max(np.abs(nl.jacobian() - A)) < 1e-9 * np.max(np.abs(A))


def test_load_bus_phasor_satisfies_the_power_balance(paper):
    """The closed-form bus phasor makes Σ P_i = p·V²·G_L and Σ Q_i = p·V²·B_L hold (A4, (21)-(22))."""
    bus = CommonBus.from_spec(paper, 1.3)
    rng = np.random.default_rng(1)
    E = 125 + 10 * rng.random(bus.N)
    phi = rng.normal(0, 0.2, bus.N)
    V, phi_L = load_bus_phasor(E, phi, bus.Z, bus.theta, np.ones(bus.N), bus.G_L, bus.B_L, NP)
    P, Q = powers(E, phi, V, phi_L, bus.Z, bus.theta, bus.p)
    # 1e-9 relative: round-off of sums of ~1 kW terms
    assert abs(P.sum() - bus.p * V**2 * bus.G_L) < 1e-9 * np.abs(P).sum()
    assert abs(Q.sum() - bus.p * V**2 * bus.B_L) < 1e-9 * np.abs(Q).sum()


def test_matrix_pencil_recovers_known_poles():
    """Synthetic sum of a damped oscillation, a real pole and a constant."""
    t = np.arange(400) * 2e-3
    y = np.exp(-9 * t) * np.cos(60 * t + 0.3) + 0.5 * np.exp(-40 * t) + 0.2
    s, _, resid = matrix_pencil(y[:, None], 2e-3)
    lam = s[np.argmin(np.abs(s - (-9 + 60j)))]
    # noise-free data: the poles come out to round-off (1e-6 is generous)
    assert abs(lam - (-9 + 60j)) < 1e-6 * 60
    assert np.min(np.abs(s + 40)) < 1e-6 * 40 and np.min(np.abs(s)) < 1e-6
    assert resid < 1e-8


def test_small_step_fitted_mode_matches_critical_eigenvalue(small_step):
    ag = small_step.agreement()
    assert ag is not None and ag["small_disturbance"]
    fit, eig = ag["fitted"], ag["eigenvalue"]
    # the criterion: 5 % on the oscillation frequency and on the decay rate
    assert abs(fit["im"] - eig["im"]) < 0.05 * abs(eig["im"])
    assert abs(fit["re"] - eig["re"]) < 0.05 * abs(eig["re"])
    assert abs(fit["damping_ratio"] - eig["damping_ratio"]) < 0.05 * eig["damping_ratio"]
    assert eig["re"] < 0


def test_final_state_is_the_exact_equilibrium_after_the_step(paper, small_step):
    """Independent reference: Newton on (A4) for the scenario with load scale 1.02."""
    eq = exact_equilibrium(CommonBus.from_spec(paper, 1.02))
    # the slowest mode decays at 14/s for 1.45 s (factor 1e-9 on a ~10 W excursion): 1e-6 relative
    assert np.allclose(small_step.P[-1], eq["P"], rtol=1e-6)
    assert np.allclose(small_step.Q[-1], eq["Q"], rtol=1e-6)
    assert np.allclose(small_step.E[-1], eq["E"], rtol=1e-8)
    assert np.allclose(small_step.w[-1], eq["w_e"], rtol=1e-9)
    assert small_step.settling_time() is not None and small_step.nadir()["frequency"] < small_step.w_e


def test_trip_final_state_is_the_single_dg_equilibrium(paper):
    res = simulate(paper, events=["t=0.05 trip=DG1"], t_end=1.0, dt=2e-3)
    assert res.status == "completed"
    assert not res.online[-1, 0] and res.online[0, 0]
    assert res.P[-1, 0] == 0.0
    from lvmg_design.spec import parse_spec

    text = PAPER.read_text()
    alone = parse_spec(text[:text.index("  - name: DG1")] + text[text.index("  - name: DG2"):])
    eq = exact_equilibrium(CommonBus.from_spec(alone))
    # only real modes (−31.85/s and faster) remain with one DG: settled to 1e-8 relative by t = 1 s
    assert res.P[-1, 1] == pytest.approx(float(eq["P"][0]), rel=1e-8)
    assert res.w[-1, 1] == pytest.approx(float(eq["w_e"][0]), rel=1e-10)


def test_unstable_case_grows(paper):
    """Couplings at 0.8 rad and five times the droop m: critical mode +4.4 ± j167 (simplified)."""
    spec = paper.replace("dgs.*.coupling.theta", 0.8).scale("dgs.*.m", 5)
    res = simulate(spec, events=["t=0.05 load_scale=1.01"], t_end=0.8, dt=1e-3)
    assert res.critical_after.real > 0
    w = res.w[:, 0]

    def swing(a, b):
        sel = (res.t > a) & (res.t < b)
        return np.ptp(w[sel])

    # growth e^{4.4·0.3} = 3.7 between the windows; 2 leaves room for the transient of other modes
    assert swing(0.65, 0.75) > 2 * swing(0.35, 0.45)
    fit = res.fit.eigenvalue
    # the growing mode dominates the fit: same 5 % criterion as the stable case
    assert abs(fit.real - res.critical_after.real) < 0.05 * abs(res.critical_after.real)
    assert abs(fit.imag - res.critical_after.imag) < 0.05 * abs(res.critical_after.imag)
    assert "grows" in res.agreement()["regime"]


def test_tables_have_units(small_step):
    tables = small_step.tables()
    assert {"Simulation", "Node voltages", "Events", "Agreement", "Final state"} <= set(tables)
    sim = tables["Simulation"]
    assert list(sim.columns) == ["time (s)", "DG", "online (-)", "frequency (rad/s)", "frequency (Hz)",
                                 "E (V)", "P (W)", "Q (var)"]
    assert len(sim) == small_step.t.size * 2
    assert "Re λ (1/s)" in tables["Agreement"].columns


def test_simulate_json_and_plot(run_cli, tmp_path):
    png = tmp_path / "f.png"
    code, out, err = run_cli("simulate", PAPER, "--t-end", "0.4", "--event", "t=0.05 load_scale=1.02",
                             "--event", "t=0.2, dgs.DG1.m=0.0055", "--json", "--plot", png)
    assert code == 0 and err == ""
    doc = json.loads(out)
    for key in ("model", "status", "events", "settling_time", "frequency_nadir", "final", "fit",
                "critical_after", "agreement", "solver", "equilibrium_after"):
        assert key in doc
    assert doc["response"] == "nonlinear" and doc["solver"]["rtol"] == 1e-10
    assert [e["t"] for e in doc["events"]] == [0.05, 0.2]
    assert {"name", "P", "Q", "E", "frequency", "equilibrium"} <= set(doc["final"]["dgs"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("event, fragment", [
    ("load_scale=1.2", "no time t="),
    ("t=0.1 foo=3", "unknown key 'foo'"),
    ("t=0.1 trip=DG9", "no DG or unit named 'DG9'"),
    ("t=0.1 dgs.DG1.m=-1", "dgs.DG1.m=-1"),
    ("t=5 load_scale=1.1", "outside (0, t_end"),
    ("t=0.1 lines.line12.R=1", "neglects lines"),
    ("t=0.1 trip=DG1 trip=DG2", "disconnects every DG"),
    ("t=0.1", "nothing changes"),
])
def test_bad_event_exits_2_naming_the_option(run_cli, event, fragment):
    code, out, err = run_cli("simulate", PAPER, "--t-end", "0.5", "--event", event)
    assert code == 2 and out == ""
    assert err.startswith("lvmg-design: --event:") and fragment in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("model", ["simplified", "network-static", "network-dynamic"])
def test_each_fidelity_agrees_with_its_own_linearisation(paper, model):
    """Any model with ``nonlinear``: AD Jacobian spectrum = its linearisation; 2 % step: fit within
    5 % of the critical eigenvalue, final state = its equilibrium after the step."""
    from lvmg_design.analysis import analyze_scenario
    from lvmg_design.models import build_model

    mdl = build_model(paper, model, "exact")
    nl = mdl.nonlinear(paper.scenarios[0])
    ref = analyze_scenario(mdl, paper.scenarios[0], participation=False)
    lam = np.linalg.eigvals(nl.jacobian())
    for m in ref.modal.eigenvalues:
        # the same derivatives (AD of the same RHS, or the closed form): 1e-6 relative
        assert np.min(np.abs(lam - m.eigenvalue)) < 1e-6 * max(1.0, abs(m.eigenvalue))
    res = simulate(paper, model=model, events=["t=0.05 load_scale=1.02"], t_end=1.5, dt=2e-3)
    ag = res.agreement()
    # the criterion: 5 % on frequency and decay rate of the critical mode
    assert abs(ag["fitted"]["im"] - ag["eigenvalue"]["im"]) < 0.05 * abs(ag["eigenvalue"]["im"])
    assert abs(ag["fitted"]["re"] - ag["eigenvalue"]["re"]) < 0.05 * abs(ag["eigenvalue"]["re"])
    op = res.equilibrium_after
    # the slowest mode has decayed by ~1e-9 by t_end (as in the simplified case): 1e-6 relative
    assert np.allclose(res.P[-1], op.P, rtol=1e-6) and np.allclose(res.w[-1], op.w_e, rtol=1e-9)


@pytest.mark.parametrize("model", ["network-static", "network-dynamic"])
def test_network_trip_settles_at_the_power_flow_of_the_remaining_dg(paper, model):
    """The online flag removes DG1's current: the final state is the power flow of a spec without DG1
    (built from the text, independently of the simulation's own equilibrium after the events)."""
    from lvmg_design.models import build_model
    from lvmg_design.spec import parse_spec

    res = simulate(paper, model=model, events=["t=0.05 trip=DG1"], t_end=1.0, dt=2e-3)
    assert res.status == "completed" and res.P[-1, 0] == 0.0 and res.Q[-1, 0] == 0.0
    text = PAPER.read_text()
    alone = parse_spec(text[:text.index("  - name: DG1")] + text[text.index("  - name: DG2"):])
    op = build_model(alone, model).operating_point(alone.scenarios[0])
    # one DG: only real modes (-32/s and faster) remain, decayed by e^-30 by t = 1 s; 1e-8 relative
    # leaves room for the shunt (1e-5 of the load power), equal in both specs to 1e-10
    assert res.P[-1, 1] == pytest.approx(float(op.P[0]), rel=1e-8)
    assert res.Q[-1, 1] == pytest.approx(float(op.Q[0]), rel=1e-8)
    assert res.w[-1, 1] == pytest.approx(op.w_e, rel=1e-10)
    # the tripped unit returns to its set-points (no power: (3)-(4) relax to w_s, E_s)
    assert res.w[-1, 0] == pytest.approx(paper.system.w_s, rel=1e-10)


def test_network_dynamic_unstable_case_grows_where_simplified_is_stable(paper):
    """Both droops m × 3.3: network-dynamic has a growing mode (+3.3 ± j151), the simplified model not."""
    from lvmg_design.analysis import analyze

    spec = paper.scale("dgs.*.m", 3.3)
    assert analyze(spec, model="simplified", participation=False).stable
    res = simulate(spec, model="network-dynamic", events=["t=0.05 load_scale=1.01"], t_end=0.8, dt=1e-3)
    lam = res.critical_after
    assert lam.real > 0 and res.status == "completed"

    def swing(a, b):
        sel = (res.t > a) & (res.t < b)
        return np.ptp(res.w[sel, 0])

    # growth e^{3.3·0.3} = 2.7 between the windows; 1.8 leaves room for the decaying modes
    assert swing(0.65, 0.75) > 1.8 * swing(0.35, 0.45)
    fit = res.fit.eigenvalue
    # the growing mode dominates the fit: the 5 % criterion of the stable case
    assert abs(fit.real - lam.real) < 0.05 * abs(lam.real)
    assert abs(fit.imag - lam.imag) < 0.05 * abs(lam.imag)


def test_line_event_changes_the_network_models(run_cli):
    """A line is a parameter of the network models (the simplified model rejects it)."""
    code, out, err = run_cli("simulate", PAPER, "--model", "network-dynamic", "--t-end", "0.3",
                             "--event", "t=0.05 lines.line12.R=0.1", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["model"] == "network-dynamic" and doc["status"] == "completed"
    assert any("shunt" in n for n in doc["notes"])          # bus1 has only inductive branches
    # the change excites the critical mode of network-dynamic after the event: the 5 % criterion
    ag = doc["agreement"]
    assert ag["relative_error"] < 0.05 and ag["small_disturbance"]
    # more line resistance, more losses: the power flow after the event delivers more power
    assert sum(d["P"] for d in doc["equilibrium_after"]["dgs"]) > sum(d["P"] for d in doc["equilibrium_before"]["dgs"])


@pytest.mark.parametrize("event", ["t=0.1 load_scale=0", "t=0.1 dgs.DG1.coupling.L=0"])
def test_event_that_breaks_the_network_dynamic_structure_exits_2(run_cli, event):
    """load2 is bus2's only resistive path (no shunt there); DG1's coupling current is a state (÷ L)."""
    code, out, err = run_cli("simulate", PAPER, "--model", "network-dynamic", "--t-end", "0.3", "--event", event)
    assert code == 2 and out == ""
    assert err.startswith("lvmg-design: --event:") and "undefined" in err
    assert len(err.strip().splitlines()) == 1
