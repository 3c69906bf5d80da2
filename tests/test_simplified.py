"""The simplified model: each derivation checked against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import fsolve

from lvmg_design.analysis import analyze
from lvmg_design.errors import InfeasibleOperatingPoint
from lvmg_design.models.simplified import (
    CommonBus,
    SimplifiedModel,
    analytic_equilibrium,
    exact_equilibrium,
    k_coefficients,
    powers,
    state_matrix,
)
from lvmg_design.spec import parse_spec

THREE_DG = """
name: three-dg
system: {phases: PHASES, nominal_voltage: 230, nominal_frequency: 50 Hz, voltage_setpoint: 233,
         frequency_setpoint: 315.5, power_filter_cutoff: 30}
dgs:
  - {name: A, m: 0.0004, n: 0.002, coupling: {R: 0.3, L: 2 mH}}
  - {name: B, m: 0.0008, n: 0.004, coupling: {R: 0.5, X: 0.4}, power_filter_cutoff: 20}
  - {name: C, m: 0.0002, n: 0.001, coupling: {Z: 0.6, theta: 60 deg}}
loads:
  - {name: l1, P: 6 kW, Q: 2 kvar}
  - {name: l2, R: 40, L: 30 mH}
"""


def three_dg(phases: int = 3, **replace):
    spec = parse_spec(THREE_DG.replace("PHASES", str(phases)))
    for path, value in replace.items():
        spec = spec.replace(path.replace("__", "."), value)
    return spec


def _fd(f, x, h):
    """Central finite-difference Jacobian of f at x (columns = inputs)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i] if np.ndim(h) else h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * e[i]))
    return np.array(cols).T


def test_k_coefficients_equal_finite_differences_of_8_9():
    """(14) equals the partial derivatives (12) of (8)-(9) at an arbitrary point."""
    rng = np.random.default_rng(1)
    for p in (0.5, 1.5):
        Z, th = rng.uniform(0.1, 2.0), rng.uniform(0.0, 1.4)
        E, phi, V, phi_L = rng.uniform(200, 240), rng.uniform(-0.3, 0.3), rng.uniform(200, 240), 0.05
        P, Q = powers(E, phi, V, phi_L, Z, th, p)
        k = k_coefficients(P, Q, E, V, Z, th, p)

        def pq(v, Z=Z, th=th, p=p):
            return np.array(powers(v[0], v[1], v[2], v[3], Z, th, p))

        J = _fd(pq, [E, phi, V, phi_L], [1e-4, 1e-7, 1e-4, 1e-7])
        expected = [J[0, 0], J[0, 1], J[0, 2], J[0, 3], J[1, 0], J[1, 1], J[1, 2], J[1, 3]]
        # central differences with these steps are accurate to ~1e-7 relative for powers of ~1e5 W
        np.testing.assert_allclose(k, expected, rtol=1e-6, atol=1e-6 * np.max(np.abs(expected)))


def test_symbolic_and_numeric_state_matrix_agree():
    """The CasADi path (same code, xp = CA) gives the numpy A to round-off."""
    import casadi as ca

    from lvmg_design.ops import CA

    spec = three_dg()
    bus = CommonBus.from_spec(spec)
    eq = analytic_equilibrium(bus)
    A_num = state_matrix(eq["P"], eq["Q"], eq["E"], eq["V_L"], bus)
    N = bus.N
    sym = {k: ca.SX.sym(k, N) for k in ("Z", "theta", "m", "n", "P", "Q", "E")}
    V = ca.SX.sym("V")
    sbus = bus.with_(Z=sym["Z"], theta=sym["theta"], m=sym["m"], n=sym["n"], w_f=ca.DM(bus.w_f))
    A_sym = state_matrix(sym["P"], sym["Q"], sym["E"], V, sbus, CA)
    f = ca.Function("A", [*sym.values(), V], [A_sym])
    A_ca = np.array(f(bus.Z, bus.theta, bus.m, bus.n, eq["P"], eq["Q"], eq["E"], eq["V_L"]))
    # same floating-point operations in another order: agreement to ~1e-13 relative
    np.testing.assert_allclose(A_ca, A_num, rtol=1e-11, atol=1e-11 * np.max(np.abs(A_num)))


def _nonlinear_rhs(bus: CommonBus, w_e: float):
    """Independent nonlinear common-bus droop model (3)-(9) in complex phasors.

    x = [E, phi, w] (angles in a frame rotating at w_e); V_L and phi_L solve the load-bus power
    balance with the constant-impedance load, found by fsolve for every x.
    """
    N = bus.N
    z = bus.Z * np.exp(1j * bus.theta)
    Y_L = bus.G_L - 1j * bus.B_L
    state = {"guess": np.array([bus.V_n, 0.0])}

    def bus_powers(E, phi, V, phi_L):
        vL = V * np.exp(1j * phi_L)
        current = (E * np.exp(1j * phi) - vL) / z
        return bus.p * vL * np.conj(current)          # delivered to the load bus, (8)-(9)

    def rhs(x):
        E, phi, w = x[:N], x[N:2 * N], x[2 * N:]

        def balance(y):
            S = bus_powers(E, phi, y[0], y[1])
            S_load = bus.p * y[0] ** 2 * np.conj(Y_L)
            mismatch = S.sum() - S_load
            return [mismatch.real, mismatch.imag]

        y = fsolve(balance, state["guess"], xtol=1e-13)
        S = bus_powers(E, phi, y[0], y[1])
        P, Q = S.real, S.imag
        return np.concatenate([
            bus.w_f * (bus.E_s - E - bus.n * Q),        # (4) with the low-pass filter (6)
            w - w_e,                                    # (7)
            bus.w_f * (bus.w_s - w - bus.m * P),        # (3) with the low-pass filter (5)
        ])

    return rhs


@pytest.mark.parametrize("phases", [1, 3])
def test_state_matrix_equals_fd_jacobian_of_nonlinear_model(phases):
    """A of (29)-(30) at the exact equilibrium = finite-difference Jacobian of (3)-(9)."""
    spec = three_dg(phases)
    bus = CommonBus.from_spec(spec)
    eq = exact_equilibrium(bus)
    rhs = _nonlinear_rhs(bus, eq["w_e"][0])
    x0 = np.concatenate([eq["E"], eq["phi"], eq["w_e"]])
    # the exact equilibrium is an equilibrium of the independent model (fsolve tolerance)
    assert np.max(np.abs(rhs(x0))) < 1e-7
    J = _fd(rhs, x0, np.concatenate([np.full(bus.N, 1e-4), np.full(bus.N, 1e-6), np.full(bus.N, 1e-4)]))
    A = state_matrix(eq["P"], eq["Q"], eq["E"], eq["V_L"], bus)
    # central FD with fsolve inside: ~1e-7 relative to the largest entry
    np.testing.assert_allclose(A, J, rtol=1e-5, atol=1e-6 * np.max(np.abs(A)))


def test_exact_equilibrium_satisfies_droop_and_power_balance():
    spec = three_dg()
    bus = CommonBus.from_spec(spec)
    eq = exact_equilibrium(bus)
    # independent complex-phasor evaluation
    z = bus.Z * np.exp(1j * bus.theta)
    vL = eq["V_L"]
    S = bus.p * vL * np.conj((eq["E"] * np.exp(1j * eq["phi"]) - vL) / z)
    w = bus.w_s - bus.m * S.real
    # Newton converges to 1e-12 relative residual: checks at 1e-9 leave room for round-off
    assert np.ptp(w) < 1e-9 * bus.w_s
    np.testing.assert_allclose(eq["E"], bus.E_s - bus.n * S.imag, rtol=1e-9)
    S_load = bus.p * vL**2 * (bus.G_L + 1j * bus.B_L)
    assert abs(S.sum() - S_load) < 1e-8 * abs(S_load)


def test_analytic_equilibrium_is_close_to_exact():
    """The analytic point (15)-(20) approximates A4: same P sharing, totals within a few %.

    Reactive sharing between DGs is where (16) is weakest: 1 V of droop-voltage difference
    across a 0.6 ohm coupling moves p·V·ΔE/Z ≈ 600 var, so per-DG Q is not compared here.
    """
    spec = three_dg()
    bus = CommonBus.from_spec(spec)
    a, e = analytic_equilibrium(bus), exact_equilibrium(bus)
    # (15) holds exactly in both: m_i P_i is common
    assert np.ptp(bus.m * a["P"]) < 1e-9 * np.max(bus.m * a["P"])
    assert np.ptp(bus.m * e["P"]) < 1e-9 * np.max(bus.m * e["P"])
    # E = V = V_n in (16) against droop voltages 1-2 % off: the powers differ by a few %
    np.testing.assert_allclose(a["P"], e["P"], rtol=0.05)
    assert abs(a["Q"].sum() - e["Q"].sum()) < 0.05 * e["Q"].sum()


def test_reduced_model_has_full_eigenvalues_minus_one_zero():
    for spec in (three_dg(), three_dg(1)):
        res = analyze(spec).scenarios[0]
        full = np.linalg.eigvals(res.state_matrix.A)
        red = np.linalg.eigvals(res.state_matrix.A_r)
        assert red.size == full.size - 1
        # remove the eigenvalue of the full model nearest to the reduced spectrum's complement
        remaining = list(full)
        for lam in red:
            j = int(np.argmin(np.abs(np.array(remaining) - lam)))
            # eigenvalues of a 9x9 matrix agree to ~1e-10 relative to the spectral radius
            assert abs(remaining[j] - lam) < 1e-8 * np.max(np.abs(full))
            remaining.pop(j)
        assert len(remaining) == 1 and abs(remaining[0]) < 1e-8 * np.max(np.abs(full))


def test_eigenvalues_do_not_depend_on_dg_order():
    spec = three_dg()
    reordered = spec.model_copy(update={"dgs": list(reversed(spec.dgs))})
    a = np.sort_complex(np.linalg.eigvals(analyze(spec).scenarios[0].state_matrix.A_r))
    b = np.sort_complex(np.linalg.eigvals(analyze(reordered).scenarios[0].state_matrix.A_r))
    # a permutation similarity of the full model: equal to round-off (the reference DG differs)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(a)))


def test_single_phase_factor():
    """p = 1/2: powers through the same impedances are a third of the three-phase ones."""
    def impedance_loads_only(spec):
        return spec.model_copy(update={"loads": [ld for ld in spec.loads if ld.P is None]})

    op3 = analyze(impedance_loads_only(three_dg(3)), equilibrium="exact").scenarios[0].op
    # droop gains act on total power: three times the gain gives the same m·P with a third of P
    single = three_dg(1).scale("dgs.*.m", 3.0).scale("dgs.*.n", 3.0)
    op1 = analyze(impedance_loads_only(single), equilibrium="exact").scenarios[0].op
    # constant-impedance loads draw p·V²·G too, so the same voltages give P_1 = P_3 / 3
    # (Newton converges to 1e-12 relative: 1e-9 leaves room for round-off)
    np.testing.assert_allclose(op1.P, op3.P / 3, rtol=1e-9)
    np.testing.assert_allclose(op1.E, op3.E, rtol=1e-9)


def test_analytic_infeasible_names_the_dg():
    # a purely resistive coupling cannot deliver power with E = V (17): cos δ > 1
    spec = three_dg(**{"dgs__B__coupling__L": 0.0})
    with pytest.raises(InfeasibleOperatingPoint, match=r"B cannot deliver") as info:
        SimplifiedModel(spec, "analytic").operating_point(spec.scenarios[0])
    assert info.value.dg == "B"
    op = SimplifiedModel(spec, "auto").operating_point(spec.scenarios[0])
    assert op.method == "exact" and op.warnings


def test_resistive_couplings_use_the_exact_equilibrium():
    spec = three_dg()
    for name in ("A", "B", "C"):
        spec = spec.replace(f"dgs.{name}.coupling.theta", 0.0)
    res = analyze(spec)
    assert res.equilibrium_method == "exact"
    op = res.scenarios[0].op
    assert np.all(op.E > op.V_L)   # resistive: power flows from the higher voltage
    assert op.residual < 1e-9       # Newton converged (relative residual)


def test_load_scale_zero_is_no_load():
    spec = three_dg().model_copy(update={"scenarios": []})
    from lvmg_design.spec import Scenario

    spec = spec.model_copy(update={"scenarios": [Scenario(name="none", load_scale=0.0)]})
    op = analyze(spec, equilibrium="exact").scenarios[0].op
    # no load: no active power, frequency at the set-point (Newton tolerance)
    assert np.max(np.abs(op.P)) < 1e-6
    assert abs(op.w_e - spec.system.w_s) < 1e-9
