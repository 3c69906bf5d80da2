"""The independent anchor of the grid-following (PLL) models (issue 23): the PLL stability limit of a GFL
unit on a weak grid against short-circuit ratio.

Part 1 checks the reference (``tests/gfl_reference.py``, numpy/scipy only) against itself three ways: the
closed-form PLL poles, the state-space model with the line current as a state, and a time-domain simulation
in the stationary αβ frame. Part 2 (below) runs the same circuit in lvmg_design.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests import gfl_reference as ref

VG = 325.0                      # V peak phase-neutral (230 V rms)
W = 2 * math.pi * 50            # rad/s
P_UNIT = 10e3                   # W
I_D = P_UNIT / (1.5 * VG)       # A peak, unity power factor at the source voltage
UNIT = ref.PLLUnit(kp=0.5, ki=400.0, i_d=I_D)   # a fast SRF-PLL: ω_n ≈ 360 rad/s, ζ ≈ 0.22 at SCR 10


def L_of_scr(scr: float) -> float:
    """The Thevenin inductance of a current short-circuit ratio ``SCR_I = Vg/(ωL·i_d)``."""
    return VG / (W * I_D * scr)


def test_closed_form_poles_match_the_state_space_reference():
    # G = 0: the implicit dθ/dt of the reference's right-hand side, linearised by central differences
    for scr in (1.5, 2.0, 3.0, 5.0):
        grid = ref.WeakGrid(VG, W, 0.0, L_of_scr(scr))
        for dyn in (True, False):
            closed = np.sort_complex(ref.closed_form_poles(grid, UNIT, line_dynamics=dyn))
            num = np.sort_complex(ref.eigenvalues(grid, UNIT, quasi_static=not dyn))
            # 1e-6 relative: central differences with a 1e-6 step on a smooth right-hand side
            np.testing.assert_allclose(num, closed, rtol=1e-6)


def test_critical_scr_closed_form_and_the_shunted_circuit_converge():
    scr_star = ref.critical_scr_closed_form(UNIT, W)
    assert scr_star == pytest.approx(2.7358, abs=1e-4)      # sqrt(1 + (400/(0.5·314.16))²)
    L_star = L_of_scr(scr_star)
    # the closed-form boundary is where the PLL pair crosses: abscissa changes sign across it
    assert ref.abscissa(ref.WeakGrid(VG, W, 0.0, 0.98 * L_star), UNIT) < 0.0
    assert ref.abscissa(ref.WeakGrid(VG, W, 0.0, 1.02 * L_star), UNIT) > 0.0
    # with a PCC shunt G the line current is a state; the critical inductance tends to the closed form
    # as G -> 0 (0.03 % at 10 kΩ, 0.3 % at 1 kΩ: the deviation is first order in G)
    for G, tol in ((1e-4, 5e-4), (1e-3, 5e-3)):
        Lc = ref.critical_inductance(ref.WeakGrid(VG, W, 0.0, L_star, G), UNIT, 0.5 * L_star, 1.5 * L_star)
        assert Lc == pytest.approx(L_star, rel=tol)
        assert Lc < L_star                  # the shunt (a load at the PCC) makes the PLL a little weaker


def test_quasi_static_network_hides_the_limit():
    # without the inductor's EMF the PLL pair stays in the left half-plane down to SCR_I -> 1
    for scr in (1.05, 1.5, 2.0, 2.7):
        lam = ref.closed_form_poles(ref.WeakGrid(VG, W, 0.0, L_of_scr(scr)), UNIT, line_dynamics=False)
        assert lam.real.max() < 0.0
    with pytest.raises(ValueError, match="no equilibrium"):
        ref.equilibrium(ref.WeakGrid(VG, W, 0.0, L_of_scr(0.95)), UNIT)


def test_alpha_beta_time_domain_matches_the_dq_eigenvalue():
    grid = ref.WeakGrid(VG, W, 0.0, L_of_scr(2.5), 1e-3)     # past the limit: a growing PLL oscillation
    lam = ref.pll_pair(grid, UNIT)
    assert lam.real > 0.0
    t, y = ref.simulate_alpha_beta(grid, UNIT, t_end=0.15, dtheta0=0.01)
    fit = ref.fit_damped_sine(t[200:], y[200:])     # after 7.5 ms: the line mode (−1/(L·G)) has decayed
    # 2 % of |λ| on the frequency, 5 % of the small real part: a 0.01 rad kick grows e^{1.6}-fold in
    # 0.15 s, so the response carries second-order terms of that size besides the linear mode
    assert fit.imag == pytest.approx(lam.imag, rel=0.02)
    assert fit.real == pytest.approx(lam.real, rel=0.05)


def test_power_set_point_with_a_slow_voltage_filter_is_the_constant_current_closed_form():
    # the product's GFL divides its power set-point by a filtered voltage (docs/gfl.md, G3/G5); with the
    # filter very slow the current is constant over the PLL's time scale, i_d = P/(p·V_m) at rest
    L = L_of_scr(3.0)
    unit = ref.PLLUnit(kp=UNIT.kp, ki=UNIT.ki, P=P_UNIT, w_v=1e-3)
    grid = ref.WeakGrid(VG, W, 0.0, L)
    V_m = ref.equilibrium(grid, unit)[2]
    closed = ref.closed_form_poles(grid, ref.PLLUnit(UNIT.kp, UNIT.ki, i_d=P_UNIT / (1.5 * V_m)))
    lam = ref.eigenvalues(grid, unit)
    pll = lam[np.abs(lam.imag) > 1.0]
    # 1e-4 relative: the filter pole at −w_v·(…) ≈ −1e−3 couples to the PLL pair at order w_v/|λ| ≈ 3e−6,
    # plus the central differences' 1e−6
    np.testing.assert_allclose(np.sort_complex(pll), np.sort_complex(closed), rtol=1e-4)


# -- part 2: the same circuit in lvmg_design ------------------------------------------------------------
#
# problems/gfl_weak_grid.yaml: the stiff source is a droop unit with m = n = 1e-9 (its E and ω move by
# ~1e-9 relative: the reference's Vg∠0 at ω), its coupling R + jωL the Thevenin impedance, the PCC load
# 1 kΩ the shunt G, the PV unit 10 kW with kp = 162.5, ki = 130000 per unit of v_q/V_n (0.5 rad/s per V,
# 400 rad/s² per V) and the default voltage filter 500 rad/s.

WEAK = "problems/gfl_weak_grid.yaml"


def _weak_spec():
    from lvmg_design.spec import load_spec

    from .conftest import ROOT

    return load_spec(ROOT / WEAK)


def _reference_of(spec, w_e: float):
    """The reference circuit and unit of the product spec (the source at the power flow's ω_e)."""
    dg, gfl, load = spec.dgs[0], spec.gfls[0], spec.loads[0]
    V_n = spec.system.nominal_voltage
    grid = ref.WeakGrid(spec.system.E_s, w_e, dg.coupling.R, dg.coupling.L, 1.0 / load.R)
    unit = ref.PLLUnit(kp=gfl.pll.kp / V_n, ki=gfl.pll.ki / V_n, P=gfl.P, Q=gfl.Q, w_v=gfl.voltage_filter_cutoff)
    return grid, unit


def _product_eigenvalues(spec, model: str):
    from lvmg_design.models import build_model

    mdl = build_model(spec, model)
    op = mdl.operating_point(spec.scenarios[0])
    return np.linalg.eigvals(mdl.linearise(op).A_r), op


@pytest.mark.parametrize("model,quasi_static", [("network-dynamic", False), ("network-static", True)])
def test_product_eigenvalues_equal_the_reference(model, quasi_static):
    spec = _weak_spec()
    lam, op = _product_eigenvalues(spec, model)
    grid, unit = _reference_of(spec, op.w_e)
    expected = ref.eigenvalues(grid, unit, quasi_static=quasi_static)
    # every reference eigenvalue (PLL pair, voltage filter, the two line-current modes of network-dynamic)
    # is one of the product's; the product has besides them the stiff droop unit's two power-filter
    # poles at −w_f. 1e-6 relative: the droops of 1e-9 move the source by ~1e-9, the reference's
    # central differences carry ~1e-8, the fast line modes (~1e5 1/s) the conditioning of their block
    for z in expected:
        assert np.min(np.abs(lam - z)) < 1e-6 * abs(z), (z, np.sort_complex(lam))
    w_f = spec.system.power_filter_cutoff
    rest = [z for z in lam if np.min(np.abs(expected - z)) > 1e-6 * abs(z)]
    np.testing.assert_allclose(np.sort(np.real(rest)), [-w_f, -w_f], rtol=1e-6)


def test_critical_pll_gain_against_the_reference():
    from lvmg_design.sweep import sweep

    spec = _weak_spec()
    _, op = _product_eigenvalues(spec, "network-dynamic")
    grid, unit = _reference_of(spec, op.w_e)
    V_n = spec.system.nominal_voltage
    ki_ref = ref.critical_ki(grid, unit, 0.5 * unit.ki, 2.0 * unit.ki) * V_n     # per unit of v_q/V_n
    res = sweep(spec, "gfls.PV.pll.ki", 120000, 180000, 4)
    (cross,) = [c for c in res.crossings if c.to == "unstable"]
    # 1e-5 relative: the sweep locates the crossing to 1e-6 (CONTRACT), the reference to 1e-10; the
    # stiff source's 1e-9 droops and the central differences add ~1e-8
    assert cross.value == pytest.approx(ki_ref, rel=1e-5)
    # the network-static model has the line at its phasor: no crossing on the same range (the limit is
    # the inductor's EMF, module docstring of tests/gfl_reference.py)
    static = sweep(spec, "gfls.PV.pll.ki", 120000, 180000, 4, model="network-static")
    assert not static.crossings and all(p.stable for p in static.points)


def test_critical_scr_against_the_reference():
    from lvmg_design.sweep import sweep

    spec = _weak_spec()
    L0 = spec.dgs[0].coupling.L
    grid, unit = _reference_of(spec, spec.system.w_s)
    L_ref = ref.critical_inductance(grid, unit, L0, 1.25 * L0)
    res = sweep(spec, "dgs.GRID.coupling.L", L0, 1.25 * L0, 3)
    (cross,) = [c for c in res.crossings if c.to == "unstable"]
    # 1e-5 relative: as for the gain (the sweep's 1e-6 location, the 1e-9 droops)
    assert cross.value == pytest.approx(L_ref, rel=1e-5)
    scr = VG / (W * I_D * L_ref)        # S_sc/P of the 10 kW unit
    assert 2.6 < scr < 2.7              # recorded in docs/gfl_anchor.md


def test_simulated_pll_oscillation_against_the_critical_mode():
    from lvmg_design.simulate import simulate

    spec = _weak_spec().replace("gfls.PV.pll.ki", 145000.0)     # 2.5 % below the critical gain
    lam, op = _product_eigenvalues(spec, "network-dynamic")
    grid, unit = _reference_of(spec, op.w_e)
    # the reference's PLL eigenvalue after the event (the load at the PCC stepped from 1 kΩ to 800 Ω)
    grid_after = ref.WeakGrid(grid.Vg, grid.w, grid.R, grid.L, 1.0 / 800.0)
    lam_ref = ref.pll_pair(grid_after, unit)
    sim = simulate(spec, events=["t=0.01 loads.pcc-load.R=800"], t_end=0.4)
    fit = complex(sim.fit.eigenvalue.real, abs(sim.fit.eigenvalue.imag))
    # the lightly damped PLL mode (ζ ≈ 0.006, −2.47 ± j388.9) dominates the response to a 2 % load
    # step; the fit differs from the linear mode by the step's second-order terms (~0.02² relative):
    # 1e-3 of the frequency and 2 % (0.05 1/s) of the decay rate
    assert fit.imag == pytest.approx(lam_ref.imag, rel=1e-3)
    assert abs(fit.real - lam_ref.real) < 0.05
