"""The ``detailed`` fidelity: Pogaku 2007 inverters (inner loops, LC filter, virtual impedance).

Cross-fidelity evidence (issue 14, point 4): the equilibrium is network-dynamic's power flow, the
AD state matrix equals finite differences, stiff inner loops give network-dynamic's droop modes,
and a time-domain run agrees with the critical eigenvalue.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.errors import SpecError
from lvmg_design.models import build_model
from lvmg_design.models.detailed import INNER_STATES, stiffened
from lvmg_design.spec import load_spec, parse_spec
from tests.conftest import central_jacobian

PROBLEMS = Path(__file__).parent.parent / "problems"
PAPER = PROBLEMS / "paper_detailed.yaml"
POGAKU = PROBLEMS / "pogaku2007_microgrid.yaml"


@pytest.fixture(scope="module")
def paper():
    return load_spec(PAPER)


@pytest.fixture(scope="module")
def virtual(paper):
    """The paper microgrid with the couplings realised as Pogaku's inductor + a virtual impedance."""
    return _virtual(paper)


def _virtual(spec):
    data = spec.model_dump(by_alias=True, exclude_none=True)
    for d in data["dgs"]:
        d["inner"]["coupling"] = "virtual"
    from lvmg_design.spec import Spec

    return Spec.model_validate(data)


def _slow_modes(res, limit=200.0):
    return [m.eigenvalue for m in res.modal.modes if abs(m.eigenvalue) < limit]


def _nearest(res, lam):
    ev = np.array([m.eigenvalue for m in res.modal.modes])
    return ev[np.argmin(np.abs(ev - lam))]


# -- spec -----------------------------------------------------------------------------------------


def test_published_defaults_and_preset():
    spec = load_spec(PAPER)
    inner = spec.dgs[0].inner
    # Pogaku 2007, Table I
    assert (inner.Lf, inner.rLf, inner.Cf) == (1.35e-3, 0.1, 50e-6)
    assert (inner.Kpv, inner.Kiv, inner.Kpc, inner.Kic, inner.F) == (0.05, 390.0, 10.5, 16000.0, 0.75)
    assert inner.physical(spec.dgs[0].coupling, spec.system.nominal_frequency)[2:] == (0.0, 0.0)
    v = _virtual(spec).dgs[0]
    rLc, Lc, Rv, Lv = v.inner.physical(v.coupling, spec.system.nominal_frequency)
    assert (rLc, Lc) == (0.03, 0.35e-3)
    assert Rv == pytest.approx(0.11 - 0.03, rel=1e-12) and Lv == pytest.approx(0.77e-3 - 0.35e-3, rel=1e-12)


def _text_without_inner():
    return PAPER.read_text().replace("    inner: pogaku2007\n", "", 1)


def test_missing_inner_is_named_exit_2(tmp_path, run_cli):
    spec = parse_spec(_text_without_inner())
    with pytest.raises(SpecError) as err:
        build_model(spec, "detailed")
    assert err.value.problems[0][0] == "dgs[0].inner"
    path = tmp_path / "s.yaml"
    path.write_text(_text_without_inner())
    code, out, err = run_cli("analyze", path)
    assert code == 2 and out == ""
    assert "dgs[0].inner" in err and "Traceback" not in err
    assert err.strip().count("\n") == 0          # one line
    # the other fidelities ignore inner:, and do not need it
    assert run_cli("analyze", path, "--model", "network-dynamic")[0] == 0


@pytest.mark.parametrize("inner, field", [
    ("{preset: other}", "dgs[0].inner.preset"),
    ("{Lc: 0.3 mH}", "dgs[0].inner.Lc"),                       # physical coupling: Lc is the coupling
    ("{coupling: virtual, Lv: 1 mH}", "dgs[0].inner.Lv"),      # contradicts coupling - physical
    ("{Cf: -1 uF}", "dgs[0].inner.Cf"),
    ("{Kiv: 0}", "dgs[0].inner.Kiv"),
    ("{Kpz: 1}", "dgs[0].inner.Kpz"),
])
def test_bad_inner_names_the_field(inner, field):
    text = PAPER.read_text().replace("    inner: pogaku2007\n", f"    inner: {inner}\n", 1)
    with pytest.raises(SpecError) as err:
        parse_spec(text)
    assert field in [p for p, _ in err.value.problems]


# -- point 4: cross-fidelity evidence ---------------------------------------------------------------


@pytest.mark.parametrize("which", ["physical", "virtual"])
def test_equilibrium_is_the_network_dynamic_power_flow(paper, which):
    spec = paper if which == "physical" else _virtual(paper)
    sc = spec.scenarios[0]
    det = build_model(spec, "detailed")
    op = det.operating_point(sc)
    ref = build_model(spec, "network-dynamic").operating_point(sc)
    # 1e-6 relative (issue 14): both solve the same power flow, so it agrees to Newton's tolerance
    for k in ("P", "Q", "E"):
        np.testing.assert_allclose(getattr(op, k), getattr(ref, k), rtol=1e-6)
    assert op.w_e == pytest.approx(ref.w_e, rel=1e-6)
    np.testing.assert_allclose(op.power_flow["v"], ref.power_flow["v"], rtol=1e-6)
    # and it is a rest point of the detailed equations (inner states included): every row of
    # f is zero to 1e-9 of its largest Jacobian entry times the state scale (round-off of x0)
    f, g = det.residual(op)
    sm = det.linearise(op)
    scale = np.maximum(np.max(np.abs(sm.A), axis=1), 1.0) * max(1.0, float(np.max(np.abs(op.E))))
    assert np.max(np.abs(f) / scale) < 1e-9
    assert np.max(np.abs(g)) < 1e-9


@pytest.mark.parametrize("which", ["physical", "virtual"])
def test_ad_jacobian_equals_finite_differences(paper, which):
    spec = paper if which == "physical" else _virtual(paper)
    mdl = build_model(spec, "detailed")
    sc = spec.scenarios[0]
    nl = mdl.nonlinear(sc)
    A = mdl.linearise(mdl.operating_point(sc)).A
    np.testing.assert_allclose(nl.jacobian(), A, rtol=0, atol=1e-12 * np.max(np.abs(A)))
    fd = central_jacobian(nl)
    # 1e-6 of each row's largest entry: central differences with a 1e-6 relative step carry a
    # truncation error ~1e-12 relative and a round-off ~eps/h ~ 1e-10 of the row scale (measured
    # 3e-8); rows span 1 to 1e10 1/s (the shunt), so each is compared at its own scale
    row = np.max(np.abs(A), axis=1, keepdims=True)
    assert np.max(np.abs(fd - A) / row) < 1e-6


def test_state_names_and_participation(paper):
    res = analyze(paper, model="detailed").scenarios[0]
    names = res.state_matrix.states
    for k in INNER_STATES:
        assert f"DG1.{k}" in names and f"DG2.{k}" in names
    assert "coupling.DG1.i_d" in names and len(names) == 11 * 2 + 2 * 4      # 2 couplings, line, load1
    # every mode's participation names states of the model; the fast modes are the inner loops
    fast = [m for m in res.modal.modes if abs(m.eigenvalue) > 1000 and abs(m.eigenvalue) < 1e4]
    assert fast and all(any(s.split(".")[-1] in INNER_STATES for s in m.dominant(2)) for m in fast)


@pytest.mark.parametrize("time_scale", [False, True])
def test_stiff_inner_loops_converge_to_network_dynamic(paper, time_scale):
    """×10, ×100, ×1000 on the inner loops: the droop modes tend to network-dynamic's."""
    ref = analyze(paper, model="network-dynamic", participation=False).scenarios[0]
    slow = _slow_modes(ref)
    assert len(slow) >= 4           # the droop modes (one entry per complex pair)
    gaps = []
    for k in (1, 10, 100, 1000):
        res = analyze(stiffened(paper, k, time_scale=time_scale), model="detailed", participation=False)
        r = res.scenarios[0]
        assert r.stable
        gaps.append(max(abs(_nearest(r, lam) - lam) / abs(lam) for lam in slow))
    assert all(b < a for a, b in zip(gaps, gaps[1:], strict=False)), gaps      # monotone
    # 0.5 % at ×1000 (issue 14); measured 3e-5: the gap falls as 1/k (3.4 %, 0.29 %, 0.029 %)
    assert gaps[-1] < 5e-3
    assert gaps[1] / gaps[2] == pytest.approx(10, rel=0.2)       # first order in 1/k


def test_integral_gains_alone_destabilise_the_inner_loops(paper):
    """Why the limit scales proportional and integral gains together (stiffened's docstring)."""
    s = paper.scale("dgs.*.inner.Kiv", 10).scale("dgs.*.inner.Kic", 10)
    r = analyze(s, model="detailed").scenarios[0]
    assert not r.stable
    c = r.modal.critical
    assert abs(c.im) > 1000                                  # a fast mode, not a droop mode
    m = min(r.modal.modes, key=lambda m: abs(m.eigenvalue - complex(c.re, abs(c.im))))
    assert any(s.split(".")[-1] in INNER_STATES for s in m.dominant(3))


def test_simulation_agrees_with_the_critical_eigenvalue():
    """The published inner loops on the paper microgrid: fitted mode vs. critical eigenvalue."""
    from lvmg_design.simulate import simulate

    spec = load_spec(PAPER)
    res = simulate(spec, model="detailed", events=["t=0.2 load_scale=1.05"], t_end=1.2, dt=1e-3)
    assert res.status == "completed"
    lam = res.critical_after
    fit = res.fit
    # 1 %: a 5 % load step keeps the response linear (measured 0.01 % with a 20 % step)
    assert abs(fit.eigenvalue - lam) / abs(lam) < 1e-2


def test_design_interface_matches_linearise(virtual):
    """symbolic() (the min-Z / max-droop NLP) gives linearise()'s reduced matrix at the spec."""
    import casadi as ca

    mdl = build_model(virtual, "detailed")
    sc = virtual.scenarios[0]
    sym = mdl.symbolic(sc, {})
    A_r, r = ca.Function("A", [sym.unknowns], [sym.A_r, sym.residual])(sym.guess)
    ref = mdl.linearise(mdl.operating_point(sc)).A_r
    # same expressions, so round-off only
    assert np.max(np.abs(np.array(A_r) - ref)) < 1e-9 * np.max(np.abs(ref))
    assert np.max(np.abs(np.array(r))) < 1e-9


# -- commands -----------------------------------------------------------------------------------


def test_check_fails_a_slow_voltage_loop_naming_its_states(tmp_path, run_cli):
    """A voltage loop 100x slower in its integral gain: the binding mode is a voltage-loop mode."""
    text = PAPER.read_text().replace("inner: pogaku2007", "inner: {preset: pogaku2007, Kiv: 3}")
    path = tmp_path / "slow.yaml"
    path.write_text(text)
    code, out, _ = run_cli("check", path, "--json")
    assert code == 1
    doc = json.loads(out)
    sc = doc["scenarios"][0]
    assert sc["pass"] is False and sc["critical"]["re"] > 0
    states = sc["binding_states"]
    inner = [s for s in states if s.split(".")[-1] in ("phi_d", "phi_q")]
    assert len(inner) >= 2, states                        # named by the voltage-loop integrators
    text_out = run_cli("check", path)[1]
    assert "dominant states" in text_out and "phi_d" in text_out


def test_sweep_of_the_voltage_loop_gain_finds_both_limits():
    """Kiv: too slow (droop/voltage-loop interaction) and too fast (the loop itself) are unstable."""
    from lvmg_design.sweep import sweep

    spec = load_spec(PAPER)
    res = sweep(spec, "dgs.*.inner.Kiv", 30.0, 3000.0, 5, log=True, model="detailed")
    values = sorted(c.value for c in res.crossings)
    assert len(values) == 2
    lo, hi = values
    assert 30 < lo < 390 < hi < 3000                      # the published 390 lies inside the window
    # independent of the sweep's bracketing: the verdict flips across each located value
    for v in (lo, hi):
        a = analyze(spec.replace("dgs.*.inner.Kiv", v * 0.99), model="detailed", participation=False).stable
        b = analyze(spec.replace("dgs.*.inner.Kiv", v * 1.01), model="detailed", participation=False).stable
        assert a != b


def test_pogaku_microgrid_every_fidelity():
    spec = load_spec(POGAKU)
    crit = {m: analyze(spec, model=m, participation=False).scenarios[0].modal.critical.eigenvalue
            for m in ("simplified", "network-dynamic", "detailed")}
    assert all(c.real < 0 for c in crit.values())
    # the inner loops move the critical mode, but by less than the network does (measured 6 %)
    assert abs(crit["detailed"] - crit["network-dynamic"]) < 0.1 * abs(crit["network-dynamic"])


def test_design_cross_check_with_the_inner_loops(run_cli, tmp_path):
    """A simplified min-Z design of the paper microgrid (ζ >= 0.1) is unstable with its inner loops."""
    # the published method alone (design.verify_model: simplified), then re-checked with the other models
    simplified_only = tmp_path / "simplified_only.yaml"
    text = Path(PAPER).read_text()
    text = text.replace("\ndesign:", "\ndesign:\n  verify_model: simplified", 1) if "\ndesign:" in text else \
        text + "\ndesign:\n  verify_model: simplified\n"
    simplified_only.write_text(text)
    code, out, _ = run_cli("min-Z", simplified_only, "--model", "simplified", "--min-damping", "0.1", "--json")
    # a more faithful model rejects it: optimistic (exit 1) naming that model, never solved beside a warning
    assert code == 1
    doc = json.loads(out)
    assert doc["status"] == "optimistic" and "detailed" in doc["reason"]
    det = doc["cross_fidelity"]["detailed"]
    assert det["model"] == "detailed" and det["applicable"]
    assert det["stable"] is False and det["critical"]["re"] > 0          # measured +33.3 ± j153
    assert any("detailed" in w for w in doc["warnings"])
    # the same design with the detailed model in the NLP meets the floor with its inner loops
    code, out, _ = run_cli("min-Z", PAPER, "--model", "detailed", "--min-damping", "0.1", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["status"] == "solved" and doc["critical"]["damping_ratio"] == pytest.approx(0.1, abs=1e-4)
    assert "detailed" not in (doc.get("cross_fidelity") or {})


def test_an_event_may_change_a_loop_gain():
    """``t=0.3 dgs.*.inner.Kiv=60``: the voltage loop made too slow while running; the response grows."""
    from lvmg_design.simulate import simulate

    spec = load_spec(PAPER)
    res = simulate(spec, model="detailed", events=["t=0.3 dgs.*.inner.Kiv=60"], t_end=0.6, dt=1e-3)
    assert res.critical_after.real > 0                        # measured +23.8 ± j82.8
    before = res.t < 0.3
    dev = np.max(np.abs(res.w - res.w_e), axis=1)
    assert np.max(dev[before]) < 1e-6                        # at rest before the event
    assert dev[-1] > 100 * np.max(dev[(res.t > 0.3) & (res.t < 0.35)])     # grows after it
