"""Leftovers of issue 10: per-DG max-droop never worse than proportional, ssa answers polished to ``solved``,
the damping rule in every formulation, the stiff-matrix certificates, ``check`` with explicit Rv/Lv.

Checked against independent things: the proportional answer by bracketing (brentq) on the same spec,
exact eigenvalues of the designed spec and of 1 % steps, finite differences of the droop-block
abscissa, eigenvalues of the selected invariant subspace.
"""

from __future__ import annotations

import numpy as np
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.certify import (
    certify_matrix,
    damped_subspace,
    decoupled_decay_certificate,
    lyapunov_certificate,
    worst_margin,
)
from lvmg_design.constraints import damping_modes
from lvmg_design.design import max_droop, min_z, problems, ssa, stages
from lvmg_design.spec import load_spec
from tests.conftest import PAPER, bus_fleet_spec, in_verify_model


def _fleet(N: int, proportional: bool = False, **extra) -> object:
    """N heterogeneous DGs on one bus (the spread of benchmarks/bench_design_scale.py), simplified model."""
    return bus_fleet_spec(N, design={"max_droop": {"proportional": proportional}, **extra}, name="bus")


def _least_damping(spec) -> float:
    res = analyze(spec, participation=False)
    return min(m.damping_ratio for s in res.scenarios for m in s.modal.modes if abs(m.im) > 1e-9)


def _mean_factor(r, spec) -> float:
    m0, _n0 = problems.droop_profile(spec)
    return float(np.mean([d["m"] / m0[i] for i, d in enumerate(r.dgs)]))


@pytest.fixture(scope="module")
def proportional_k():
    """The proportional max-droop factor of the 4-DG fleet, by bracketing (brentq on exact margins)."""
    spec = _fleet(4, proportional=True)
    r = max_droop(spec, sdp=False)
    assert in_verify_model(r) == "solved"
    # the outcome of a one-parameter design: feasible at its factor, infeasible 1 % above it (exact
    # eigenvalues of the spec with every droop scaled)
    assert worst_margin(r.spec, "simplified") >= 0
    m0, _n0 = problems.droop_profile(spec)
    above = r.spec
    for i, d in enumerate(spec.dgs):
        above = above.replace(f"dgs.{d.name}.m", 1.01 * r.scale * m0[i])
    assert worst_margin(above, "simplified") < 0
    return r.scale


def test_per_dg_max_droop_never_worse_than_proportional(proportional_k):
    spec = _fleet(4)
    r = max_droop(spec, sdp=False)
    assert in_verify_model(r) in ("solved", "feasible")
    cmp_ = r.optimality["proportional_comparison"]
    # the same bracketing answer (1e-9: two brentq runs on the same margin function)
    assert cmp_["proportional"] == pytest.approx(proportional_k, rel=1e-9)
    assert _mean_factor(r, spec) >= proportional_k * (1 - 1e-9)
    assert worst_margin(r.spec, "simplified") >= 0                     # exact eigenvalues meet the floors


def test_stopped_nlp_is_not_worse_than_proportional(proportional_k):
    spec = _fleet(4)
    r = max_droop(spec, sdp=False, ipopt={"ipopt.max_iter": 1})       # IPOPT cannot converge in 1 iteration
    assert in_verify_model(r) in ("solved", "feasible") and in_verify_model(r) == "feasible"
    assert _mean_factor(r, spec) >= proportional_k * (1 - 1e-9)
    assert worst_margin(r.spec, "simplified") >= 0


def test_no_per_dg_design_returns_the_proportional_one(monkeypatch, proportional_k):
    """The per-DG NLP ends with nothing verified (no feasible start, unstable iterate): never a dead end."""
    real = stages.nlp_stage

    def failing(p, model, *a, **k):
        st = real(p, model, *a, **{**k, "polish": False})
        spec, par = p.spec, p.par
        x_bad = par.ubx.copy()                         # the largest gains: far outside the constraints
        st.x, st.spec, st.verified, st.converged = x_bad, par.apply(spec, x_bad), False, False
        st.feasible_starts = []
        return st

    monkeypatch.setattr(stages, "nlp_stage", failing)
    spec = _fleet(4)
    r = max_droop(spec, sdp=False)
    assert in_verify_model(r) == "feasible" and in_verify_model(r) in ("solved", "feasible")
    assert any("returning the proportional design" in w for w in r.warnings)
    # the design is the proportional one: every factor k (1e-9: the bracketing answer, written back)
    m0, _n0 = problems.droop_profile(spec)
    assert [d["m"] / m0[i] for i, d in enumerate(r.dgs)] == pytest.approx([proportional_k] * 4, rel=1e-9)
    assert r.spec.design.max_droop.proportional is False               # the spec of the problem asked
    assert worst_margin(r.spec, "simplified") >= 0


def test_ssa_answer_polished_to_solved():
    spec = _fleet(6)
    r = min_z(spec, formulation="ssa", sdp=False)
    assert in_verify_model(r) == "solved" and r.optimality["holds"]
    # the worst damping sits on the floor: above it (feasible) by at most 1e-5 (the polish stops at a
    # relative margin 1e-5 of the natural size 0.1, i.e. ζ − 0.1 ≈ 1e-6; 1e-5 leaves round-off headroom),
    # where the smoothed abscissa alone leaves 2e-4 to 2e-3
    zeta = _least_damping(r.spec)
    assert 0.1 <= zeta <= 0.1 + 1e-5
    # and a 1 % smaller coupling on one varied DG alone breaks a constraint (exact eigenvalues)
    name = next(s["dg"] for s in r.optimality["steps"] if not s["at_bound"])
    z = next(d["Z"] for d in r.dgs if d["name"] == name)
    assert worst_margin(r.spec.replace(f"dgs.{name}.coupling.Z", 0.99 * z), "simplified") < 0
    # never worse than the common scale on the same spec
    cmp_ = r.optimality["common_scale_comparison"]
    assert cmp_["per_dg"] <= cmp_["common_scale"] * (1 + 1e-9)


def _network_matrix():
    """The paper microgrid's reduced network-dynamic matrix, its droop mask and damping-rule split."""
    spec = load_spec(PAPER)
    res = analyze(spec, model="network-dynamic")
    s = res.scenarios[0]
    mask = np.array([st.rsplit(".", 1)[-1] in ("E", "phi", "w") for st in s.state_matrix.reduced_states])
    return spec, s, np.asarray(s.state_matrix.A_r, float), mask


def test_ssa_damping_row_covers_the_droop_modes_of_the_rule():
    spec, s, A, mask = _network_matrix()
    fast = ssa.qss_states(A)
    S = ssa.Qss(A, fast).A if fast is not None else A
    mk = mask[~fast] if fast is not None else mask
    sp = ssa.droop_split(S, mk, None)
    got = np.sort_complex(np.linalg.eigvals(sp.T11))
    # the modes the numeric rule puts the floor on with droop share >= 1/2 (constraints.damping_modes)
    subject, exempt = damping_modes(s.modal, s.state_matrix, spec.constraints.damping_modes)
    from lvmg_design.constraints import DROOP_SHARE, mode_droop_share

    want = [m.eigenvalue for m in s.modal.modes if mode_droop_share(A, m.eigenvalue, mask) >= DROOP_SHARE]
    want = np.sort_complex(np.concatenate([want, np.conj([w for w in want if w.imag != 0])]))
    assert got.size == want.size
    # eigenvalues of the invariant block and of the whole matrix: two factorisations (1e-6 relative)
    assert np.allclose(got, want, rtol=1e-6, atol=1e-6)
    # and the gradient of the droop row (through the Schur split and the decoupling) by central differences
    row = ssa.SsaRow("damping", complex(np.sqrt(1 - 0.01), 0.1), 0.0, droop_mask=tuple(bool(v) for v in mask))
    blk = ssa.Block(A_fun=lambda X: X, vjp_fun=None, n=A.shape[0], rows=[row], cut=None, fast_states=fast)
    scale = float(np.median(np.abs(np.linalg.eigvals(S))))
    An = A / scale
    vals, grads = blk.evaluate(An.ravel(order="F"), 1e-2)
    rng = np.random.default_rng(1)
    D = rng.standard_normal(A.shape) * (np.abs(A) > 0) * np.abs(An).clip(max=1.0)
    h = 1e-6

    def value(M):
        b = ssa.Block(A_fun=lambda X: X, vjp_fun=None, n=A.shape[0], rows=[row], cut=None, fast_states=fast)
        return b.evaluate(M.ravel(order="F"), 1e-2)[0][0]

    fd = (value(An + h * D) - value(An - h * D)) / (2 * h)
    # 1e-3 relative: central differences of a Schur-based value of a matrix with entries over 12 decades
    assert fd == pytest.approx(float(np.sum(grads[0] * D)), rel=1e-3)


def test_lmi_says_it_cannot_apply_the_rule():
    assert stages.damping_rule_of(_fleet(2), "simplified", "lmi") == "every mode"
    spec = load_spec(PAPER.parent / "paper_min_z.yaml")             # ζ ≥ 0.1, damping_modes: droop (default)
    assert stages.damping_rule_of(spec, "network-dynamic", "lmi").startswith("every mode: the lmi")
    assert stages.damping_rule_of(spec, "network-dynamic", "ssa").startswith("droop modes")


def test_damped_subspace_keeps_an_exempt_mode_out_of_a_stiff_matrix():
    # slow pairs at −57 ± j370 (subject) and −28 ± j374 (exempt) next to a stiff block at −1e12:
    # an absolute tolerance of 1e-12·‖A‖ (> 30 here) took both pairs
    def pair(a, b):
        return np.array([[a, b], [-b, a]])

    A = np.zeros((6, 6))
    A[:2, :2], A[2:4, 2:4] = pair(-57.0, 370.0), pair(-28.0, 374.0)
    A[4:, 4:] = np.diag([-1e12, -3e13])
    A[:4, 4:] = 1e3                                            # coupling to the stiff states
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((6, 6)))[0]
    A = Q @ A @ Q.T
    T11 = damped_subspace(A, [complex(-57.0, 370.0)])
    ev = np.linalg.eigvals(T11)
    assert T11.shape == (2, 2)
    # the subject pair alone (1e-6 relative: eigenvalues of a stiff matrix from two factorisations)
    assert np.allclose(np.sort(np.abs(ev.imag)), [370.0, 370.0], rtol=1e-6)


def test_decay_certificate_of_a_stiff_matrix_on_its_decoupled_blocks():
    # droop-like slow pairs near −8 (floor 5) and shunt-like modes at −1e10 .. −1e11, coupled both ways
    rng = np.random.default_rng(2)
    slow = np.kron(np.eye(3), np.array([[-8.0, 80.0], [-80.0, -8.0]]))
    fast = -np.diag([1e10, 3e10, 1e11])
    A = np.block([[slow, rng.standard_normal((6, 3)) * 1e2], [rng.standard_normal((3, 6)) * 1e7, fast]])
    slowest = float(np.max(np.linalg.eigvals(A).real))
    assert -9.0 < slowest < -5.0                                       # meets the decay floor 5
    c = decoupled_decay_certificate(A, 5.0)
    assert c is not None and c.passed
    assert certify_matrix(A, 5.0, 0.0, sdp=False).decay.passed
    # and it is a certificate: with the floor 0.5 1/s beyond the slowest mode's decay it fails
    assert decoupled_decay_certificate(A, -slowest + 0.5).passed is False
    assert lyapunov_certificate(A + (-slowest + 0.5) * np.eye(9)).passed is False


def test_check_with_explicit_virtual_impedance_gives_a_verdict(run_cli, tmp_path):
    text = (PAPER.parent / "paper_detailed.yaml").read_text()
    first, second = text.split("    inner: pogaku2007\n", 2)[:2], text.split("    inner: pogaku2007\n", 2)[2]
    # Rv = R − rLc and Lv = L − Lc of each DG's coupling (0.11 ohm, 0.77 mH; 0.19 ohm, 1.57 mH)
    inner1 = "    inner: {coupling: virtual, Lc: 0.35 mH, rLc: 0.03, Rv: 0.08, Lv: 0.42 mH}\n"
    inner2 = "    inner: {coupling: virtual, Lc: 0.35 mH, rLc: 0.03, Rv: 0.16, Lv: 1.22 mH}\n"
    path = tmp_path / "rvlv.yaml"
    path.write_text(first[0] + inner1 + first[1] + inner2 + second)
    code, out, err = run_cli("check", path, "--json")
    assert code in (0, 1), err                                         # a verdict, not a spec error (2)
    import json

    doc = json.loads(out)
    z = doc["scenarios"][0]["factors"]["Z factor (-)"]
    assert z["factor"] is not None and "follow the scaled coupling" in z["note"]
