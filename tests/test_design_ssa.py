"""Smoothed spectral abscissa (design.formulation: ssa) and classes in the design NLP.

Checked against independent things: exact eigenvalues (the abscissa it bounds), central finite
differences (its gradient, also through the fast-mode projection), the expanded fleet (classes),
and exact eigenvalues of the designed spec and of a 1 % smaller one (a verified, binding design).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from lvmg_design.analysis import analyze
from lvmg_design.constraints import evaluate
from lvmg_design.design import min_z, ssa
from lvmg_design.design.problems import choose_formulation
from lvmg_design.spec import _validate
from tests.conftest import bus_network_spec, in_verify_model


def _worst(sp) -> float:
    """Smallest margin (decay 1/s, damping -) over every scenario, exact eigenvalues of the model."""
    res = analyze(sp, participation=False)
    return min(min(evaluate(s, sp.constraints, sp.system.E_s, sp.system.w_s).margins.values())
               for s in res.scenarios)


def _spec(dgs: list[dict], units: int) -> object:
    return _validate({
        "name": "fleet",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs,
        "loads": [{"name": "load", "R": 47.0 / (units / 2), "X": 56.5 / (units / 2)}],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
        # the formulation is tested here, in the model it is built on (the continuation to network-dynamic
        # of design.verify_model is tested in tests/test_design_continuation.py)
        "design": {"verify_model": "simplified"},
    }, None)


def _matrix(n: int = 10, seed: int = 0) -> np.ndarray:
    """A stable, mildly non-normal real matrix with complex pairs (balanced design matrices are alike)."""
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, n)) / np.sqrt(n) - 1.5 * np.eye(n)


def test_upper_bound_of_the_abscissa_and_its_limit():
    A = _matrix()
    alpha = float(np.max(np.linalg.eigvals(A).real))
    gaps = [ssa.abscissa(A, eps) - alpha for eps in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5)]
    assert all(g > 0 for g in gaps)                               # an upper bound at every ε
    assert all(b < a for a, b in zip(gaps, gaps[1:], strict=False))   # decreasing as ε falls
    # → α: at ε = 1e-5 the bound is within 1e-3 of |α| ~ 1 (measured 2e-5; the approach is ~ε/2 per
    # dominant mode times its eigenvector condition, so 1e-3 leaves a factor ~50 for the non-normality)
    assert gaps[-1] < 1e-3
    # a normal matrix with one isolated slowest mode: α_ε − α ≈ ε/2 (the other modes add ≈ ε²·Σ 1/(2d))
    D = np.diag([-1.0, -3.0, -4.0])
    assert ssa.abscissa(D, 1e-4) + 1.0 == pytest.approx(0.5e-4, rel=1e-3)


def test_smooth_where_identical_blocks_coalesce():
    # two identical oscillatory blocks: a double pair, where per-mode eigenvalue rows are not smooth
    B = np.array([[-1.0, 5.0], [-5.0, -1.0]])
    A = np.kron(np.eye(2), B)
    v, G = ssa.abscissa_gradient(A, 1e-2)
    E = np.random.default_rng(1).standard_normal(A.shape)
    h = 1e-6
    fd = (ssa.abscissa(A + h * E, 1e-2) - ssa.abscissa(A - h * E, 1e-2)) / (2 * h)
    # central differences of a smooth function: error ~h²·f''' plus the root tolerance 1e-10/h ~ 1e-4·|G|
    assert np.sum(G * E) == pytest.approx(fd, rel=1e-5, abs=1e-6)
    assert v > -1.0


def test_gradient_equals_finite_differences():
    A = _matrix(8, seed=2)
    for w in (1.0, complex(np.sqrt(1 - 0.1**2), 0.1)):
        Tc_fun = lambda M, w=w: ssa.abscissa(w * M, 1e-3)       # noqa: E731
        _v, G = ssa.abscissa_gradient(A, 1e-3)
        if w != 1.0:
            import scipy.linalg as sla

            Tc, U = sla.schur(np.asarray(w * A, complex), output="complex")
            s, P, Q = ssa.abscissa_triangular(Tc, 1e-3, tol=1e-14)
            PQ = U @ (P @ Q) @ U.conj().T
            G = (w * PQ.T).real / np.real(np.trace(PQ))
        h = 1e-6
        fd = np.zeros_like(A)
        for i in range(A.shape[0]):
            for j in range(A.shape[1]):
                E = np.zeros_like(A)
                E[i, j] = h
                fd[i, j] = (Tc_fun(A + E) - Tc_fun(A - E)) / (2 * h)
        # h = 1e-6 central differences: truncation ~h²·|f'''| and the root tolerance (1e-10 relative,
        # divided by h) give ~1e-6 absolute against entries of size ~0.1-1
        assert np.max(np.abs(G - fd)) < 1e-5 * max(1.0, np.max(np.abs(G)))


def test_fast_mode_projection_keeps_the_slow_abscissa_and_its_gradient():
    rng = np.random.default_rng(3)
    slow = _matrix(6, seed=4)
    fast = -1e6 * (np.eye(4) + 0.1 * rng.standard_normal((4, 4)))      # well-damped modes near −1e6
    A = np.block([[slow, rng.standard_normal((6, 4))], [1e3 * rng.standard_normal((4, 6)), fast]])
    lam = np.linalg.eigvals(A)
    cut = ssa.fast_cut(lam)
    assert cut is not None and np.sum(-lam.real > cut) == 4
    sp = ssa.split(A, cut)
    assert sp.k == 6
    slow_lam = np.sort_complex(np.linalg.eigvals(sp.T11))
    assert np.allclose(slow_lam, np.sort_complex(lam[-lam.real <= cut]), rtol=1e-8)   # the same slow modes

    def f(M):
        s = ssa.split(M, cut)
        return ssa.abscissa_triangular(s.Tc, 1e-3 / s.k, tol=1e-14)[0]

    s_, P, Q = ssa.abscissa_triangular(sp.Tc, 1e-3 / sp.k, tol=1e-14)
    PQ = sp.U @ (P @ Q) @ sp.U.conj().T
    G = ssa.lift(sp, PQ.T.real / np.real(np.trace(PQ)))
    h = 1e-4
    for rows, cols in ((slice(0, 6), slice(0, 6)), (slice(6, 10), slice(0, 6))):
        E = np.zeros_like(A)
        E[rows, cols] = rng.standard_normal(E[rows, cols].shape)
        fd = (f(A + h * E) - f(A - h * E)) / (2 * h)
        # h = 1e-4 on entries of size 1-1e6: truncation (h² times the third derivative) and round-off of
        # the Schur forms of a matrix of norm 1e6 (~1e-16·1e6/h) are both ~1e-8 (measured 2e-7 at worst)
        assert np.sum(G * E) == pytest.approx(fd, abs=1e-6)
    # in the fast-to-slow coupling block the Sylvester term of the lift is the whole answer: without it
    # the gradient is off by ~1e-3 (measured), more than 100 times the tolerance above
    G_naive = sp.Zs @ (PQ.T.real / np.real(np.trace(PQ))) @ sp.Zs.T
    assert abs(np.sum(G_naive * E) - fd) > 1e-4
    assert ssa.fast_cut(np.linalg.eigvals(slow)) is None            # nothing to split in a droop model


def test_coalescing_fleet_of_twenty_nearly_identical_dgs_solves():
    # 20 DGs equal up to 1e-4 in m: their droop modes sit on the damping floor together (the per-mode
    # rows of design.formulation spectral stall here, see the table)
    dgs = [{"name": f"DG{i + 1}", "m": 0.005 * (1 + 1e-4 * i), "n": 0.01,
            "coupling": {"R": 0.11, "L": 0.77e-3}} for i in range(20)]
    sp = _spec(dgs, 20)
    r = min_z(sp, formulation="ssa")
    first = r.continuation[0]
    assert first["verified"]                                      # its exact eigenvalues meet the floors
    # the returned design (the NLP answer or, when better, the verified line start on the exact boundary)
    assert in_verify_model(r) in ("solved", "feasible") and r.verification.eigenvalues
    assert _worst(r.spec) >= 0                                    # exact eigenvalues meet the floors
    assert _worst(r.spec.scale("dgs.*.coupling.Z", 0.99)) < 0     # and 1 % smaller does not: binding
    # the returned design is the best verified one: never above the first stage's ΣZ (1e-9: round trip)
    z_first, z_best = sum(d["Z"] for d in first["dgs"]), sum(d["Z"] for d in r.dgs)
    assert z_best <= z_first * (1 + 1e-9)
    # and within 1 % of the common-scale brentq root of the exact margins, an independent reference that
    # no design with ΣZ below it on the ray can beat: per-DG freedom gains little on near-identical DGs
    # (measured 0.9 % for the smoothed abscissa's conservatism); 2 % bounds it from below as well
    Z0 = np.array(sp.get("dgs.*.coupling.Z"))
    k = brentq(lambda s: _worst(sp.scale("dgs.*.coupling.Z", s)), 0.05, 20.0, xtol=1e-10)
    assert z_best <= 1.01 * k * Z0.sum() and z_best >= 0.98 * k * Z0.sum()


def _classes(counts: list[int]) -> list[dict]:
    return [{"name": f"C{i}", "count": k, "m": 0.005 / (1 + 0.3 * i), "n": 0.01 / (1 + 0.3 * i),
             "coupling": {"R": 0.11 + 0.02 * i, "L": 0.77e-3 * (1 + 0.2 * i)}} for i, k in enumerate(counts)]


def _expand(dgs: list[dict]) -> list[dict]:
    return [{**d, "count": 1, "name": f"{d['name']}_{j}"} for d in dgs for j in range(d["count"])]


@pytest.mark.parametrize("form", ["ssa", "spectral"])
def test_classes_against_the_expanded_fleet(form):
    dgs = _classes([3, 3])
    sp = _spec(dgs, 6)
    r = min_z(sp, formulation=form)
    assert in_verify_model(r) == "solved"
    assert r.solver["states"] == 5 and r.solver["variables"] == 2       # 3 states and 1 variable per class
    Z = {d["name"]: d["Z"] for d in r.dgs}
    # the design's values on the expanded fleet (6 distinct DGs, dense eigenvalues, no aggregation)
    w = 377.0

    def expanded(scale: float):
        out = []
        for d in _expand(dgs):
            z = complex(d["coupling"]["R"], w * d["coupling"]["L"])
            f = scale * Z[d["name"].split("_")[0]] / abs(z)
            out.append({**d, "coupling": {"R": f * z.real, "L": f * z.imag / w}})
        return _spec(out, 6)

    assert _worst(expanded(1.0)) >= 0                 # every one of the 17 modes meets the floors
    assert _worst(expanded(0.99)) < 0                 # 1 % smaller breaks one: the class answer binds
    # and it is the expanded per-DG optimum: 6 free couplings do not beat 2 class couplings by more
    # than the smoothing of ssa (≲ 0.5 % in ΣZ, measured 0.3 %) or the spectral rows' 1e-7 margin
    free = min_z(_spec(_expand(dgs), 6), formulation=form)
    total = 3 * sum(Z.values())
    assert sum(d["Z"] for d in free.dgs) == pytest.approx(total, rel=5e-3)


def test_auto_chooses_by_measurement():
    assert choose_formulation("auto", 5) == "lmi"
    assert choose_formulation("auto", 29) == "spectral"                  # with ssa as the fallback
    assert choose_formulation("auto", 14, "network-dynamic") == "spectral"   # with ssa as the fallback
    assert choose_formulation("auto", 59, variables=20) == "ssa"             # per-DG from 20 DGs on
    assert choose_formulation("auto", 59, variables=1) == "spectral"         # one parameter: per-mode rows
    assert choose_formulation("ssa", 5) == "ssa"


def test_modal_root_search_equals_the_exact_one():
    # the modal trace only proposes the root; the exact triangular solves accept it: both paths end on
    # the same root to the solve tolerance (1e-13 relative to s − α here, so 1e-12 absolute on |s| ~ 1)
    import scipy.linalg as sla

    for seed in (0, 5):
        Tc, _U = sla.schur(_matrix(30, seed).astype(complex), output="complex")
        m = ssa.ModalTrace(Tc)
        for w in (1.0 + 0j, complex(np.sqrt(1 - 0.1**2), 0.1)):
            s_ex = ssa.abscissa_triangular(w * Tc, 1e-2 / 30, tol=1e-13)[0]
            s_mo = ssa.abscissa_triangular(w * Tc, 1e-2 / 30, tol=1e-13, modal=(m, w))[0]
            assert s_mo == pytest.approx(s_ex, abs=1e-12)
            # the modal trace itself equals the exact trace P(s) (cond(X) ~ 10 here: round-off ~1e-14)
            lam = w * m.lam
            d = 2 * (s_ex + 0.1) - (lam[:, None] + lam.conj()[None, :])
            assert float(np.real(np.sum(m.M / d))) == pytest.approx(ssa._trace_p(w * Tc, s_ex + 0.1)[0], rel=1e-10)
    # a nearly defective block (a 2 × 2 Jordan-like pair, cond(X) ~ 1e8): the modal search is skipped and
    # the exact Newton alone gives the root
    J = np.array([[-1.0, 1.0], [0.0, -1.0 - 1e-8]], complex)
    m = ssa.ModalTrace(J)
    assert m.cond > ssa.MODAL_MAX_COND
    assert ssa.abscissa_triangular(J, 0.1, tol=1e-13, modal=(m, 1.0 + 0j))[0] == pytest.approx(
        ssa.abscissa_triangular(J, 0.1, tol=1e-13)[0], abs=1e-12)


def _bus_network_matrix() -> np.ndarray:
    """The balanced network-dynamic state matrix of 3 DGs on one bus, 35 m of cable each (light load)."""
    from lvmg_design.certify import balance
    from lvmg_design.models import build_model

    sp = bus_network_spec(3)
    mdl = build_model(sp, "network-dynamic")
    A = np.asarray(mdl.linearise(mdl.operating_point(sp.scenarios[0])).A, float)
    return balance(A)[0]


def test_fast_state_elimination_keeps_every_slow_mode_and_its_gradient():
    A = _bus_network_matrix()
    lam = np.linalg.eigvals(A)
    fast = ssa.qss_states(A)
    assert fast is not None
    q = ssa.Qss(A, fast)
    ls = np.linalg.eigvals(q.A)
    # every mode that a floor could bind (|λ| below 1e6 1/s: droop, line and coupling modes near ±jω) is
    # kept, to the backward error of the eigenvalues of the whole stiff matrix (~1e-16·max|λ| ~ 1e-4 1/s;
    # the quasi-steady elimination alone moved the line modes by 2 1/s, measured)
    slow = lam[np.abs(lam) < 1e6]
    assert ls.size >= slow.size
    assert max(np.min(np.abs(ls - z)) for z in slow) < 1e-3
    # what is eliminated is faster than all that is kept (the decoupled fast block F), and nothing is lost
    assert ls.size + int(fast.sum()) == A.shape[0]
    assert np.min(np.abs(np.linalg.eigvals(q.F))) > np.max(np.abs(ls))
    # the modes of 100-400 1/s near ±jω (series inductances) are among them: the diagonal criterion lost them
    assert np.any((np.abs(slow.imag) > 300) & (np.abs(slow.imag) < 450) & (slow.real > -400))
    # the adjoint gradient of a smooth function of A_s equals central differences (h = 1e-7 relative on
    # each entry: truncation ~1e-14, round-off of the Riccati fixed point ~1e-16/1e-7 relative: 1e-6 is safe)
    rng = np.random.default_rng(2)
    Wt = rng.standard_normal(q.A.shape)
    E = rng.standard_normal(A.shape) * np.abs(A)
    h = 1e-7
    fd = (np.sum(Wt * ssa.Qss(A + h * E, fast).A) - np.sum(Wt * ssa.Qss(A - h * E, fast).A)) / (2 * h)
    assert np.sum(q.lift(Wt) * E) == pytest.approx(fd, rel=1e-6)


def test_replace_many_equals_chained_replace():
    # the design's apply writes every varied field in one validation: the same spec as one replace per field
    from lvmg_design.design.problems import replace_many

    sp = _spec([{"name": f"DG{i}", "m": 0.005, "n": 0.01, "coupling": {"R": 0.11, "L": 0.77e-3}} for i in range(4)], 4)
    items = []
    for i, d in enumerate(sp.dgs):
        items += [(f"dgs.{d.name}.coupling.Z", 0.1 + 0.01 * i), (f"dgs.{d.name}.coupling.theta", 0.9 + 0.02 * i)]
    items.append(("dgs.DG0.m", 0.004))
    chained = sp
    for path, v in items:
        chained = chained.replace(path, v)
    assert replace_many(sp, items).model_dump() == chained.model_dump()
    assert replace_many(sp, []) is sp


def test_class_fleet_beyond_the_network_nlp_budget_is_verified_in_network_dynamic(monkeypatch):
    # above NETWORK_NLP_MAX_UNITS expanded units a class fleet used to be only moved along its ray in
    # network-dynamic; the network models aggregate classes exactly now (models/network_fleet.py), so the NLP
    # is re-run there per class at any count and the answer must hold in network-dynamic
    from lvmg_design.analysis import analyze
    from lvmg_design.constraints import evaluate
    from lvmg_design.design import continuation

    monkeypatch.setattr(continuation, "NETWORK_NLP_MAX_UNITS", 4)
    dgs = _classes([3, 3])
    base = _spec(dgs, 6)
    sp = base.model_copy(update={"design": base.design.model_copy(update={"verify_model": "network-dynamic"})})
    r = min_z(sp)
    assert in_verify_model(r) == "solved" and r.verify_model == "network-dynamic" and r.model == "network-dynamic"
    assert not any("no class aggregation" in w for w in r.warnings)
    assert [s["model"] for s in r.continuation][0] == "simplified"
    assert r.continuation[-1]["model"] == "network-dynamic"
    # independent check: exact eigenvalues of the designed fleet in network-dynamic meet the floors
    res = analyze(r.spec, model="network-dynamic", participation=False)
    s = r.spec.system
    assert all(evaluate(sc, r.spec.constraints, s.E_s, s.w_s).passed for sc in res.scenarios)
    # and it is the boundary along the ray: 1 % smaller couplings fail there
    res = analyze(r.spec.scale("dgs.*.coupling.Z", 0.99), model="network-dynamic", participation=False)
    assert not all(evaluate(sc, r.spec.constraints, s.E_s, s.w_s).passed for sc in res.scenarios)


def test_per_dg_max_droop_with_every_variable_log_mapped_is_verified():
    # per-DG max-droop has gains only: every design variable is log-mapped in the ssa stages (a CasADi
    # vertcat of an empty tail used to raise here); the answer must meet the floors in the exact eigenvalues
    # of its own model and give no worse a worst margin than zero (exact, no tolerance needed: a sign)
    from lvmg_design.design import max_droop
    from tests.conftest import bus_fleet_spec

    sp = bus_fleet_spec(3)
    r = max_droop(sp, formulation="ssa")
    # the status in the model it was designed and verified in (network-dynamic may still call it optimistic)
    assert in_verify_model(r) in ("solved", "feasible"), r.reason
    assert r.verification.eigenvalues
    assert _worst(r.spec) >= 0


@pytest.mark.parametrize("cut", [None, 50.0])
def test_split_complex_schur_form_reproduces_the_block(cut):
    """The complex Schur form of the slow block from the real one (Givens rotations, ``ssa.complex_schur``):
    unitary, upper triangular, reproducing the block, with the eigenvalues of ``numpy.linalg.eigvals``."""
    rng = np.random.default_rng(3)
    slow = np.kron(np.eye(4), np.array([[-8.0, 80.0], [-80.0, -8.0]])) + 0.5 * rng.standard_normal((8, 8))
    A = np.block([[slow, rng.standard_normal((8, 3))], [rng.standard_normal((3, 8)), -np.diag([300.0, 500.0, 900.0])]])
    sp = ssa.split(A, cut)
    U, Tc = sp.U, sp.Tc
    block = A if cut is None else sp.T11
    # 1e-12: backward-stable orthogonal transformations of a matrix of norm ~1e3 (round-off ~1e-16·‖A‖·n)
    assert np.allclose(U.conj().T @ U, np.eye(U.shape[0]), atol=1e-12)
    assert np.allclose(np.tril(Tc, -1), 0.0, atol=1e-12 * np.abs(A).max())
    assert np.allclose(U @ Tc @ U.conj().T, block, atol=1e-12 * np.abs(A).max())
    want = np.linalg.eigvals(A)
    want = want[want.real > -cut] if cut is not None else want
    got = np.diag(Tc)
    assert got.size == want.size
    # each eigenvalue of the block found by an independent eigen-solver (1e-9 relative: simple, well-separated)
    assert all(np.min(np.abs(want - z)) <= 1e-9 * np.abs(want).max() for z in got)
