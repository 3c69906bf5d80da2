"""The ``modal`` formulation (issue 19): per-mode rows on the verification network model itself.

Independent references: central differences of the exact eigenvalues (gradients), brentq bracketing of the
exact margin (one-parameter answers), the verification of :func:`lvmg_design.certify.verify` and ``check``
in network-dynamic (designs), the 1 % single-DG steps, and the verified answer of the design path before
this formulation (``tests/data/fleet_current_path.json``, with its source).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from lvmg_design.certify import verify, worst_constraint
from lvmg_design.design import modal, problems
from lvmg_design.design.nlp import NlpOutcome
from lvmg_design.spec import _validate
from tests.conftest import assert_each_smaller_coupling_fails

DATA = Path(__file__).resolve().parent / "data" / "fleet_current_path.json"


def bus(N: int, identical: bool = False, design: dict | None = None) -> object:
    """N DGs each 35 m from one load node (the fleet of benchmarks/bench_design_scale.py), default config."""
    dgs, ln = [], []
    for i in range(N):
        f = 1.0 if identical else 1.0 + 0.37 * ((i * 7) % 5) / 4
        k3, k4 = (0, 0) if identical else (i % 3, i % 4)
        dgs.append({"name": f"DG{i + 1}", "node": f"n{i + 1}", "m": 0.005 / f, "n": 0.01 / f,
                    "coupling": {"R": 0.11 + 0.08 * k3 / 2, "L": 0.77e-3 * (1 + 0.5 * k4 / 3)}})
        ln.append({"name": f"l{i + 1}", "from": f"n{i + 1}", "to": "load", "R": 0.162 * 0.035, "X": 0.0832 * 0.035})
    data = {
        "name": f"bus-{N}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs, "lines": ln,
        "loads": [{"name": "load", "node": "load", "R": 47.0 / (N / 2), "X": 56.5 / (N / 2)}],
        "constraints": {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
        "design": design or {},
    }
    return _validate(data, None)


def _nearest(lam: np.ndarray, z: complex) -> complex:
    return complex(lam[np.argmin(np.abs(lam - z))])


def test_eigenvalue_gradients_match_central_differences():
    spec = bus(3)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    ev.window = math.inf
    x = np.array([1.3, 1.1, 0.9])
    s = ev.scenarios[0]
    res = ev._scenario(s, x, s.u, True)
    # relative step: the eigenvalues carry ~1e-6 1/s of round-off (the decoupling of the stiff matrix), so a
    # step of 1e-2·x keeps it below 1e-4 of the quotient, and the O(h²) truncation is ~1e-4 relative
    h = 1e-2
    checked = 0
    for cl, data in res["clusters"]:
        lam = complex(data.lam[0])
        if abs(lam) > 2e3:        # line modes: checked alike, but the floors bind on the slow ones
            continue
        for j in range(x.size):
            e = np.zeros(x.size)
            e[j] = h * x[j]
            lp = _nearest(ev._scenario(s, x + e, s.u, False)["lam"], lam)
            lm = _nearest(ev._scenario(s, x - e, s.u, False)["lam"], lam)
            fd = (lp - lm) / (2 * e[j])
            exact = complex(data.E[0, 0, j])
            # 2e-3 of the gradient's size plus 5e-4 (1/s per unit of x) is above truncation and round-off
            # (measured: at most 3e-4) and far below a wrong term (the operating point's sensitivity alone
            # changes these derivatives by 10-100 %)
            assert abs(fd - exact) <= 2e-3 * abs(exact) + 5e-4, (cl, j, fd, exact)
            checked += 1
    assert checked >= 6


def test_row_gradients_match_central_differences():
    """The rows SLSQP sees (relative decay and damping margins), against central differences of their values."""
    spec = bus(3)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    ev.window = math.inf
    x = np.array([1.2, 0.8, 1.0])
    pt = ev.point(x)
    V, G, _labels = modal._linear_rows(pt, spec.constraints)
    h = 1e-2             # as above: round-off of the eigenvalues ~1e-6, truncation O(h²)
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = h * x[j]
        Vp, _gp, _l = modal._linear_rows(ev.point(x + e), spec.constraints)
        Vm, _gm, _l = modal._linear_rows(ev.point(x - e), spec.constraints)
        # the rows come in the same mode order at three points this close (no mode crosses another here)
        fd = (Vp - Vm) / (2 * e[j])
        # the rows are relative margins (order one): 2e-3 relative plus 5e-4, as for the eigenvalues
        assert np.allclose(fd, G[:, j], rtol=2e-3, atol=5e-4), (j, fd, G[:, j])


def test_one_parameter_answer_equals_the_exact_bracketing():
    """A common scale on every coupling: the modal SQP on one variable against brentq on the exact margin."""
    spec = bus(3, design={"min_Z": {"common_scale": True}, "verify_model": "network-static"})
    par = problems.min_z_parametrisation(spec)
    out = NlpOutcome(**modal.solve(spec, par, par.starts[1][1], "network-static"))
    assert out.success
    name, lo, hi, _above = par.one_parameter
    b = problems.bracket_boundary(
        lambda v: problems._rel_margin(par.apply(spec, np.array([v])), "network-static", None),
        float(par.starts[0][1][0]), lo, hi, better_down=True)
    assert b.value is not None and not b.at_bound
    # both stop ~1e-6 relative inside the boundary (TARGET 2e-6 of the margin, TARGET_MARGIN 1e-6): 1e-5
    assert out.x[0] == pytest.approx(b.value, rel=1e-5)


def test_identical_dgs_with_coalescing_droop_modes_solve():
    """Eight identical DGs: their droop modes are multiple (every per-mode derivative is ill-defined there).
    The 20-DG case runs in benchmarks/bench_fleet_design.py ("identical min-Z 20"), too slow for make test."""
    spec = bus(8, identical=True)
    par = problems.min_z_parametrisation(spec)
    out = NlpOutcome(**modal.solve(spec, par, par.starts[1][1], "network-dynamic"))
    assert out.success, out.return_status
    assert verify(par.apply(spec, out.x), "network-dynamic", None, sdp=False).passed
    # below the upper bound by far (the start): the design moved onto the boundary
    assert out.objective < 0.5 * float(problems._objective(par)(par.starts[1][1]))


def test_route_takes_per_dg_designs_of_five_variables_on():
    spec = bus(5)
    par = problems.min_z_parametrisation(spec)
    assert modal.route(spec, par, "simplified", "network-dynamic", None) == ("network-dynamic", "modal")
    small = bus(3)            # below AUTO_MIN_VARIABLES auto keeps the continuation; modal on request
    sp = problems.min_z_parametrisation(small)
    assert modal.route(small, sp, "simplified", "network-dynamic", None) == ("simplified", None)
    assert modal.route(small, sp, "simplified", "network-dynamic", "modal") == ("network-dynamic", "modal")
    assert modal.route(spec, par, "simplified", "network-dynamic", "ssa") == ("simplified", "ssa")
    assert modal.route(spec, par, "simplified", "simplified", None) == ("simplified", "modal")   # simplified
    one = bus(3, design={"min_Z": {"common_scale": True}})
    assert modal.route(one, problems.min_z_parametrisation(one), "simplified", "network-dynamic", None) == \
        ("simplified", None)
    limited = _validate({**bus(5).model_dump(by_alias=True, exclude_none=True),
                         "constraints": {"min_damping_ratio": 0.1, "max_frequency_deviation": 5.0}}, None)
    assert modal.route(limited, problems.min_z_parametrisation(limited), "simplified", "network-dynamic",
                       None) == ("simplified", None)


@pytest.mark.parametrize("N", [5, 10, 20])
def test_default_config_design_is_verified_optimal_and_written(run_cli, tmp_path, N):
    """Per-DG min-Z of 5, 10 and 20 heterogeneous DGs in the default configuration (verification in
    network-dynamic): no worse than the verified answer of the design path before (tests/data, recorded at 5
    and 10 DGs), ``--write-spec`` passes ``check --model network-dynamic``, and a 1 % smaller coupling on any
    single DG breaks a constraint (19 s at 10 DGs, 62 s at 20 with its 21 checks). 20 identical DGs with
    coalescing droop modes: benchmarks/bench_fleet_design.py ("identical min-Z 20", 78 s with its checks)."""
    spec = bus(N)
    src = tmp_path / "fleet.yaml"
    src.write_text(yaml.safe_dump(spec.model_dump(by_alias=True, exclude_none=True)), encoding="utf-8")
    out = tmp_path / "designed.yaml"
    code, stdout, _err = run_cli("min-Z", src, "--json", "--write-spec", out)
    assert code == 0
    r = json.loads(stdout)
    assert r["status"] == "solved", r.get("warnings")
    Z0 = {d.name: abs(d.coupling.impedance(377.0)) for d in spec.dgs}
    obj = sum(d["Z"] for d in r["dgs"]) / sum(Z0.values())
    ref = json.loads(DATA.read_text()).get(f"bus_fleet_{N}_min_z_per_dg")
    if ref is not None:                 # the path before the modal formulation was recorded at 5 and 10 DGs
        assert obj <= ref["objective_sum_Z_over_sum_Z0"] * (1 + 1e-9)
    code, stdout, _ = run_cli("check", out, "--model", "network-dynamic", "--json")
    assert code == 0 and json.loads(stdout)["pass"] is True
    assert_each_smaller_coupling_fails(run_cli, tmp_path, yaml.safe_load(out.read_text(encoding="utf-8")),
                                       "network-dynamic")


def test_evaluator_measure_equals_analyze():
    """The driver's evidence on the evaluator's operating points (:meth:`ModalEvaluator.worst` / ``margin``)
    against ``certify.worst_constraint`` (a fresh ``analyze`` of the applied spec) at random designs of a 6-DG bus,
    feasible and violated, near and far from the boundary."""
    spec = bus(6)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    rng = np.random.default_rng(7)
    signs = set()
    for _ in range(8):
        x = np.clip(rng.uniform(0.4, 3.5, par.lbx.size), par.lbx, par.ubx)
        mine = ev.worst(x)
        w = worst_constraint(par.apply(spec, x), "network-dynamic", None)
        ref = (w.margin, w.field, w.scenario, w.reached)
        assert mine[1:3] == ref[1:3]             # the same binding constraint in the same scenario
        # the same dense eigen-decomposition of A_r built by a different sequence of operations (sparse LU of
        # g_z here, dense solve there): the stiff matrix's backward error ~1e-16·‖A_r‖ moves the droop modes
        # by ~1e-5 1/s (measured: relative margins apart by at most 1.4e-5 on a 10-DG bus), 1e-4 is above that
        # and far below the 1 % steps' margins (~1e-3) the evidence decides
        assert mine[0] == pytest.approx(ref[0], abs=1e-4)
        assert mine[3] == pytest.approx(ref[3], rel=1e-4, abs=1e-4)
        m = ev.margin(x)
        assert m == pytest.approx(ref[0], abs=1e-4)
        signs.add(ref[0] > 0)
    assert signs == {True, False}             # both sides of the boundary were compared


def test_infeasible_start_moves_onto_the_boundary_along_its_ray():
    """A start that violates a row: the best feasible point of its ray (the common scale), on the boundary."""
    spec = bus(3)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    x0 = np.clip(np.full(3, 0.3), par.lbx, par.ubx)
    assert ev.point(x0, gradients=False).worst > 0          # violated at the start
    xs = modal.feasible_start(ev, x0)
    s = xs / x0
    assert np.allclose(s, s[0], rtol=1e-12)                  # on the ray
    assert ev.point(xs, gradients=False).worst <= -0.5 * ev.target
    # bisected to 1e-3 in log s: 0.3 % further toward the better (smaller) couplings is past the boundary
    assert ev.point(xs / 1.003, gradients=False).worst > -0.5 * ev.target
    # the exact bracketing of the common scale (brentq on the verification's measure) lands within that 1e-3
    b = problems.bracket_boundary(lambda v: ev.worst(np.full(3, v))[0], 1.0, float(par.lbx.max()),
                                  float(par.ubx.min()), better_down=True)
    assert xs[0] == pytest.approx(b.value, rel=2e-3)


def test_lazy_gradients_equal_the_eager_ones():
    """The first-order data of a point computed when first asked for (SLSQP's jacobian) equals the data
    computed with the rows (``_scenario(..., True)``): the same eigenvectors and blocks of the same point."""
    spec = bus(4)
    par = problems.min_z_parametrisation(spec)
    evs = [modal.ModalEvaluator(spec, par, "network-dynamic") for _ in range(2)]
    for ev in evs:
        ev.window = math.inf
    x = np.array([1.2, 0.9, 1.1, 0.8])
    s = evs[0].scenarios[0]
    eager = evs[0]._scenario(s, x, s.u, True)["clusters"]
    pt = evs[1].point(x)                  # a fresh evaluator: the same warm starts as the eager one had
    assert len(pt.clusters) == len(eager) > 0
    for (_cl, a), b in zip(eager, pt.clusters, strict=True):
        # the same operations on the same matrices in the same order: identical
        assert np.array_equal(a.lam, b.lam) and np.array_equal(a.E, b.E)
    assert all(r.cluster >= 0 for r in pt.window) and len(pt.window) == len(pt.rows)
    assert evs[1].point(x, gradients=False).window == []


def test_measure_reached_and_decoupling_equal_the_direct_computation():
    """``worst_constraint``'s value reached where damping binds is ``min ζ`` over ``damping_modes`` of the
    same analysis, and the accuracy resolution's repeated decoupling (which reuses the decoupling its cut
    search accepted) equals the decoupling computed again from scratch."""
    from lvmg_design.accuracy import _decoupled, eigen_errors
    from lvmg_design.analysis import analyze
    from lvmg_design.constraints import damping_modes
    from lvmg_design.decouple import Qss, qss_states

    spec = bus(4)
    par = problems.min_z_parametrisation(spec)
    x = np.full(4, 1.0)                 # near the boundary, damping binds (violated: margin -0.08)
    sp = par.apply(spec, x)
    w = worst_constraint(sp, "network-dynamic", None)
    assert w.field == "constraints.min_damping_ratio"
    s = analyze(sp, model="network-dynamic", participation=False).scenarios[0]
    subject = damping_modes(s.modal, s.state_matrix, spec.constraints.damping_modes)[0]
    assert w.reached == min(m.damping_ratio for m in subject)      # the same minimum of the same modes
    A = np.asarray(s.state_matrix.A_r, float)
    lams, errs, block = [], [], A
    while (mask := qss_states(block)) is not None:                 # the loop before the reuse
        q = Qss(block, mask)
        lf, ef, _w = eigen_errors(q.F)
        lams.append(lf)
        errs.append(ef)
        block = q.A
    assert lams                                                    # one cut at least (the shunt states)
    ls, es, _w = eigen_errors(block)
    lam2, err2 = _decoupled(A)
    # the same operations on the same matrices, deterministic: identical
    assert np.array_equal(lam2, np.concatenate([*lams, ls])) and np.array_equal(err2, np.concatenate([*errs, es]))


def test_point_budget_stops_the_sqp_between_rounds_with_a_feasible_answer():
    """The modal SQP's default budget is a count of design points (not wall time): past it no round starts,
    and the answer is the best point with every row inside, checked here on the verification's measure."""
    from lvmg_design.design.modal.optimise import optimise_sqp

    spec = bus(3)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    x0 = np.asarray(par.ubx, float)
    out = optimise_sqp(ev, x0, max_points=1)
    assert out.status.startswith("point limit"), out.status
    assert ev.worst(out.x)[0] >= 0                    # inside the constraints (the exact measure)
    assert out.objective < float(problems._objective(par)(x0))      # one round ran, and gained


@pytest.mark.parametrize("topology", ["bus", "feeder"])
def test_slow_modes_select_and_vectorise_as_the_whole_matrix(topology):
    """The slow modes' droop shares (the slow block's own eigenvectors, the whole matrix's only near the
    threshold) select the same damping rows as the whole ``A_r``'s eigenvectors, and the eigenvectors built
    on demand for chosen modes are eigenvectors of the whole ``A_r``."""
    import sys

    from lvmg_design.constraints import DROOP_SHARE, damping_selection, droop_shares
    from lvmg_design.design.modal.evaluator import _slow_eig

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_design_scale import feeder

    spec = bus(6) if topology == "bus" else _validate(feeder(6, "min-Z per-DG"), None)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    s = ev.scenarios[0]
    for scale in (0.7, 1.0, 1.5):
        A = ev._linearise(s, np.full(par.x.numel(), scale), s.u).A_r
        modes = _slow_eig(s, A)
        assert modes.q is not None                         # the decoupled path is the one under test
        every = np.arange(modes.lam.size)
        vl, vr = modes.vectors(every)
        full = droop_shares(vl, vr, s.droop)
        # the fast states' participation: measured ≤ 4e-6 on the 10-DG feeder; 1e-4 leaves a factor 25
        assert np.max(np.abs(modes.share - full)) < 1e-4
        assert np.array_equal(damping_selection(modes.share), damping_selection(full))
        assert np.all(np.abs(full - DROOP_SHARE) > 1e-4)  # no mode on the threshold here: the test decides
        scale_A = np.linalg.norm(A, 1)
        # eigenpairs of the whole matrix: measured residuals ~1e-16·‖A‖ (a backward-stable eigensolver on the
        # decoupled blocks); 1e-12·‖A‖ leaves a factor 1e4 and still fails by ~1e9 where the left vectors'
        # fast part η is left out (measured 3e10 on the 6-DG bus, ‖A‖ 2.4e13)
        res_r = np.linalg.norm(A @ vr - vr * modes.lam, axis=0) / np.linalg.norm(vr, axis=0)
        res_l = np.linalg.norm(vl.conj().T @ A - modes.lam[:, None] * vl.conj().T, axis=1) / np.linalg.norm(vl, axis=0)
        assert np.max(res_r) < 1e-12 * scale_A and np.max(res_l) < 1e-12 * scale_A
        # columns built for a subset are those columns of the whole set
        sub = every[::3]
        vl3, vr3 = modes.vectors(sub)
        assert np.allclose(vl3, vl[:, sub], rtol=0, atol=1e-12 * np.max(np.abs(vl))) and np.array_equal(vr3, vr[:, sub])


def test_corner_step_takes_the_box_corner_only_where_every_row_is_inside():
    """The trust box's corner toward the better objective becomes the best point only where every row there is
    inside (−target/2, the SQP's own acceptance); a violating corner leaves the best point as it was."""
    from lvmg_design.design.modal import optimise as op

    spec = bus(4)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    ub = np.asarray(par.ubx, float)
    sr = op._SortedRows(ev, ub)
    pb = op._Problem(ev, sr, ub)
    assert op._corner_step(pb, ub / 2, ub)          # far inside: the corner ub/2 meets every row
    assert np.array_equal(pb.best.x, ub / 2) and pb.best.worst <= -0.5 * ev.target
    lo = np.asarray(par.lbx, float)
    assert ev.point(lo, gradients=False) is None or ev.point(lo, gradients=False).worst > 0
    assert not op._corner_step(pb, lo, ub / 2)       # the lower bounds violate a row: not taken
    assert np.array_equal(pb.best.x, ub / 2)


def _true_eigenvalue(A: np.ndarray, lam: complex, v: np.ndarray, digits: int = 40) -> complex:
    """The eigenvalue of ``A`` (its double entries taken as exact) next to ``lam``: inverse iteration from ``v``
    in ``digits``-digit arithmetic (mpmath), shifted 1e-9 off ``lam``: three steps reduce the other modes by
    (1e-9/gap)³ < 1e-27, and the Rayleigh quotient of the converged vector is the eigenvalue to ~1e-30."""
    import mpmath as mp

    with mp.workdps(digits):
        M = mp.matrix(A.tolist())
        mu = mp.mpc(lam.real, lam.imag) + mp.mpf("1e-9")
        x = mp.matrix([mp.mpc(z.real, z.imag) for z in v])
        B = M - mu * mp.eye(A.shape[0])
        for _ in range(3):
            x = mp.lu_solve(B, x)
            x = x / mp.norm(x)
        return complex((x.H * (M * x))[0] / (x.H * x)[0])


def test_slow_eigenvalue_bounds_hold_against_extended_precision():
    """The a posteriori error bounds of the decoupled slow eigenvalues (``eig_bounds``, which let a violated row
    inside the exact band decide "breaks" alone) contain the eigenvalue of the whole stiff ``A_r`` computed in
    40 digits, for the least damped modes of a 4-DG bus at two designs, and are small enough to decide the
    evidence's 1 % steps (~1e-4 relative and more); a cluster of equal modes (identical DGs) is not decided."""
    from lvmg_design.design.modal.bounds import eig_bounds
    from lvmg_design.design.modal.evaluator import _slow_eig

    for spec, scales in ((bus(4), (0.8, 1.3)), (bus(4, identical=True), (1.0,))):
        par = problems.min_z_parametrisation(spec)
        ev = modal.ModalEvaluator(spec, par, "network-dynamic")
        s = ev.scenarios[0]
        for scale in scales:
            A = ev._linearise(s, np.full(par.x.numel(), scale), s.u).A_r
            modes = _slow_eig(s, A)
            assert modes.q is not None
            order = np.argsort(-modes.lam.real)
            if spec.dgs[0].m == spec.dgs[1].m:        # identical: the droop modes come in equal groups
                lam = modes.lam
                # equal to round-off (~1e-9 1/s apart: measured), among the slow droop modes (|λ| < 1e3 1/s)
                multiple = [k for k in order if abs(lam[k]) < 1e3 and np.sum(np.abs(lam - lam[k]) < 1e-6) > 1]
                assert multiple and np.all(np.isinf(eig_bounds(A, modes, multiple)))
                continue
            ks = [k for k in order if modes.lam[k].imag >= 0][:4]
            bounds = eig_bounds(A, modes, ks)
            _vl, vr = modes.vectors(ks)
            for j, k in enumerate(ks):
                err = abs(_true_eigenvalue(A, modes.lam[k], vr[:, j]) - modes.lam[k])
                # the bound is the first-order error (measured: the true error is 0.1-1.0 of it here, 0.2-0.8 on
                # the 8-DG bus) plus its rounding and a second-order term; the first-order estimate is itself exact
                # only to (κ‖E‖/gap) ≤ GAP_SHARE = 0.1 relative, hence 1.1 (the decision adds SUPPORT = 10). And
                # below 1e-6 relative (measured ~1e-8), far under the 1e-4 relative margins of the 1 % steps
                assert err <= 1.1 * bounds[j], (modes.lam[k], err, bounds[j])
                assert bounds[j] < 1e-6 * abs(modes.lam[k])


@pytest.fixture(scope="module")
def designed8():
    """``(spec, par, outcome)``: the modal per-DG min-Z design of the 8-DG bus (default config)."""
    spec = bus(8)
    par = problems.min_z_parametrisation(spec)
    out = NlpOutcome(**modal.solve(spec, par, par.starts[1][1], "network-dynamic"))
    assert out.success, out.return_status
    return spec, par, out


def test_evidence_steps_decided_by_the_rows_agree_with_the_exact_measure(designed8):
    """The 1 % steps of a designed 8-DG bus (default config): the margin the driver's evidence reads
    (:meth:`ModalEvaluator.margin`, the rows where the arithmetic supports their sign) has the sign of the
    exact measure of the verification on every step, and its value within 1e-4 (the measures' agreement,
    test_evaluator_measure_equals_analyze), steps inside the exact band included."""
    from lvmg_design.design.evidence import optimality_steps
    from lvmg_design.design.modal.evaluator import EXACT_BAND

    spec, par, out = designed8
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    near = 0
    for _dg, xs in optimality_steps(par, out.x):
        if xs is None:
            continue
        m = ev.margin(xs)
        exact = ev.worst(xs)[0]
        assert (m < 0) == (exact < 0) and m == pytest.approx(exact, abs=1e-4)
        near += abs(exact) < EXACT_BAND
    assert near >= 1                               # the band the rows' error bounds decide was exercised


def test_proportional_design_on_the_modal_evaluator_equals_the_exact_bracketing():
    """Per-DG max-droop of a 6-DG bus in the default config brackets its proportional design on the modal
    evaluator the per-DG design then uses (``proportional_margin``): the margin of a factor ``k`` there equals the
    exact measure of the proportional spec (a fresh ``analyze``), and the proportional answer equals the one
    bracketed on fresh ``analyze`` calls."""
    from lvmg_design.design.comparison import proportional_max_droop
    from lvmg_design.design.parametrisation import max_droop_parametrisation

    spec = bus(6, design={"max_droop": {"proportional": False}})
    par = max_droop_parametrisation(spec)
    measure = modal.proportional_margin(spec, par, spec.analysis.model, None)
    assert measure is not None and measure[0] == "network-dynamic"
    assert modal.evaluator_for(spec, "network-dynamic", par) is not None      # kept for the per-DG design
    with_measure = proportional_max_droop(spec, None, None, True, measure)
    exact = proportional_max_droop(spec, None, None, True)
    assert with_measure.status == exact.status == "solved"
    # both brackets stop within TARGET_MARGIN (1e-6) of the boundary on measures that agree to ~1e-5 (below):
    # the answers within 1e-5 relative
    assert with_measure.scale == pytest.approx(exact.scale, rel=1e-5)
    pspec = spec.edited(lambda d: d["design"]["max_droop"].update(proportional=True))
    ppar = max_droop_parametrisation(pspec)
    for k in (0.5 * exact.scale, 0.999 * exact.scale, 1.001 * exact.scale, 1.5 * exact.scale):
        ref = worst_constraint(ppar.apply(pspec, np.array([k])), "network-dynamic", None).margin
        # the measures' agreement of test_evaluator_measure_equals_analyze
        assert measure[1]([k]) == pytest.approx(ref, abs=1e-4)


def test_points_the_rows_call_inside_are_inside_for_the_verification(designed8):
    """Points near a designed 8-DG bus (default config), the answer and small moves off it, many inside the
    exact band: where the rows' error bounds support "every constraint met" (``Point.supported_meets``, which
    lets the evidence and the polish skip the exact measure), the verification's measure (a fresh ``analyze``
    in network-dynamic, its accuracy resolution included) gives a verdict -- not refused as ill-conditioned --
    and meets them too, with the same margin within 1e-4; where the rows are violated, it is violated."""
    from lvmg_design.design.modal.evaluator import EXACT_BAND

    spec, par, out = designed8
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    decided = 0
    for d in (0.0, 1e-4, 1e-3, 3e-3):
        for j in (None, 0, 3):
            x = out.x * (1 + d) if j is None else out.x.copy()
            if j is not None:
                x[j] *= 1 + d
            pt = ev.point(x, gradients=False)
            ref = worst_constraint(par.apply(spec, x), "network-dynamic")
            assert not ref.undecided
            if pt.supported_meets():
                # the measures' agreement (test_evaluator_measure_equals_analyze) bounds the difference
                assert ref.margin >= 0 and -pt.worst == pytest.approx(ref.margin, abs=1e-4)
                decided += abs(pt.worst) < EXACT_BAND
            elif pt.worst > 0:
                assert ref.margin < 0
    assert decided >= 3                       # the band the bounds decide was exercised


def test_a_verdict_on_the_floor_is_given_with_the_eigenvalue_to_its_a_posteriori_accuracy():
    """An 8-DG bus scaled until its least damped droop mode sits ~1e-5 1/s inside the damping floor: the whole
    matrix's eigenvalues there are known a priori to ~1.5e-2 1/s and move by ~3e-3 under backward perturbations
    (measured), so neither supports a verdict; ``analyze`` (the verification's measure) still gives one, with
    the binding eigenvalue equal to the one computed in 40 digits to 1e-6 1/s and the verdict that number gives
    (the decoupled slow block's a posteriori bound, ``accuracy.posterior_errors``, 2e-7-6e-7 1/s here)."""
    from scipy.optimize import brentq

    from lvmg_design.analysis import analyze
    from lvmg_design.constraints import evaluate
    from lvmg_design.design.modal.evaluator import _slow_eig

    spec = bus(8)
    par = problems.min_z_parametrisation(spec)
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    zeta = spec.constraints.min_damping_ratio
    # the rows' worst value is the damping of that mode (relative, units of ζ_n = 0.1): -1e-6 puts it 1e-7 above
    # the floor in ζ, ~1e-5 1/s from the sector's edge
    v = brentq(lambda k: ev.point(np.full(8, k), gradients=False).worst + 1e-6, 1.5, 2.0, xtol=1e-14)
    x = np.full(8, v)
    s = ev.scenarios[0]
    A = ev._linearise(s, x, s.u).A_r
    modes = _slow_eig(s, A)
    k = int(np.argmin(np.where(modes.lam.imag > 0, -modes.lam.real / np.abs(modes.lam), np.inf)))
    _vl, vr = modes.vectors([k])
    true = _true_eigenvalue(A, modes.lam[k], vr[:, 0])
    res = analyze(par.apply(spec, x), model="network-dynamic", participation=False).scenarios[0]
    got = [m.eigenvalue for m in res.modal.eigenvalues if not m.structural]
    near = got[int(np.argmin(np.abs(np.array(got) - true)))]
    # the a posteriori bound (≤ 6e-7) plus the 40-digit reference's own error (~1e-30)
    assert abs(near - true) < 1e-6, (near, true)
    chk = evaluate(res, spec.constraints, spec.system.E_s, spec.system.w_s)
    true_zeta = -true.real / abs(true)
    assert true_zeta - zeta > 5e-8                       # the mode is truly inside, by about 1e-7 in ζ
    assert chk.margins["damping (-)"] == pytest.approx(true_zeta - zeta, abs=1e-8)


@pytest.mark.parametrize("command", ["min-Z", "max-droop"])
def test_a_round_ending_just_outside_is_brought_inside_along_its_ray(command):
    """A round's end a hair outside the rows (SLSQP at its iteration limit on coalescing modes) is moved along
    its ray onto a point with every row inside and nearly the same objective, for max-droop (negative
    objective: the gains down) as for min-Z (the couplings up). Measured on the 50-DG max-droop bus: a round
    ending 8.8 % better and 9e-6 outside was dropped before, the answer 1.0009 instead of 1.0905."""
    import lvmg_design.design.modal.optimise as op

    spec = bus(4, design={"max_droop": {"proportional": False}} if command == "max-droop" else None)
    par = (problems.min_z_parametrisation(spec) if command == "min-Z"
           else problems.max_droop_parametrisation(spec))
    ev = modal.ModalEvaluator(spec, par, "network-dynamic")
    lbx, ubx = np.asarray(par.lbx, float), np.asarray(par.ubx, float)
    # the common factor where the worst row is 1e-6 outside (the ray's boundary, brentq on the rows)
    from scipy.optimize import brentq

    def worst(k):
        return ev.point(np.full(4, k), gradients=False).worst - 1e-6

    k = brentq(worst, *((0.8, 3.0) if command == "min-Z" else (0.3, 3.0)), xtol=1e-14)
    x = np.full(4, k)
    pt = ev.point(x, gradients=False)
    assert 0 < pt.worst < 2e-6
    seen = []

    def at(xv):
        p = ev.point(xv, gradients=False)
        seen.append(p)
        return p

    op._restore(ev, at, x, pt, lbx, ubx, par.better_down)
    inside = [p for p in seen if p is not None and p.worst <= -0.5 * ev.target]
    assert inside, [p.worst for p in seen]
    # the first move that brings it inside costs at most 10 t of the objective, t ≤ 1e-3 here (the row moves by
    # ~1e-3 per 1e-3 of the ray)
    assert abs(inside[0].f - pt.f) <= 1e-2 * abs(pt.f)


def test_common_scale_the_per_dg_answer_beats_is_reported_unverified_and_feasible():
    """Per-DG min-Z of a 6-DG bus (default config) beats the common scale: the comparison reports the bracketed
    common scale without its verification (it could not replace the answer), flagged as such, and that value is
    feasible for a fresh ``analyze`` while 1 % below it is not (the bracket's boundary), and it verifies after at
    most the retreat's largest step (1e-3)."""
    from lvmg_design.design import min_z

    spec = bus(6)
    r = min_z(spec, sdp=False)
    assert r.status == "solved", r.warnings
    cmp_ = r.optimality["common_scale_comparison"]
    assert cmp_["per_dg"] < cmp_["common_scale"] and cmp_["common_scale_verified"] is False
    from lvmg_design.text import design_text

    assert "vs common scale" in design_text(r) and "not verified" in design_text(r)   # the output says so
    cspec = spec.edited(lambda d: d["design"]["min_Z"].update(common_scale=True))
    cpar = problems.min_z_parametrisation(cspec)
    s = cmp_["common_scale"]
    assert worst_constraint(cpar.apply(cspec, np.array([s])), "network-dynamic").margin >= 0
    assert worst_constraint(cpar.apply(cspec, np.array([0.99 * s])), "network-dynamic").margin < 0
    assert verify(cpar.apply(cspec, np.array([s * (1 + 1e-3)])), "network-dynamic", sdp=False).passed
