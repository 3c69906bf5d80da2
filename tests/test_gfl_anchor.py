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
