"""An independent reference for the PLL stability limit of a grid-following unit on a weak grid.

Written from scratch with numpy/scipy only: nothing here imports ``lvmg_design``, so it can anchor the
product's grid-following (GFL) models (issue 23). The circuit is the textbook one of the weak-grid PLL
studies (Dong, Wen, Boroyevich, Mattavelli, Xue, "Analysis of phase-locked loop low-frequency stability
in three-phase grid-connected power converters considering impedance interactions", IEEE Trans. Ind.
Electron. 62(1), 2015; Dong et al., "On the impact of phase-locked loop on the stability of grid-connected
VSC", and Göksu, Teodorescu, Bak, Iov, Kjær, "Instability of wind turbine converters during current
injection to low voltage grid faults and PLL frequency based stability solution", IEEE Trans. Power
Syst. 29(4), 2014):

    stiff source Vg∠0 ── R + jωL ──┬── PCC (voltage v, measured by the PLL)
                                   ├── shunt conductance G (a resistive load; G = 0: none)
                                   └── the GFL unit: a current source i_s set in the PLL frame

Coordinates: the frame of the stiff source (rotating at its frequency ω, Vg on the real axis); complex
numbers for the dq pairs. The product works in the frame of the grid-forming units at the equilibrium
frequency with one node as the angle reference, with real states, so the two share no code.

Equations (peak phase-neutral phasors; p = 3/2 three-phase):

- line (from the PCC to the source):  L·di_l/dt = v − Vg − (R + jωL)·i_l
- PCC:  G·v = i_s − i_l  (G > 0);  with G = 0 the line current is the source current and
  v = Vg + (R + jωL)·i_s + L·di_s/dt
- SRF-PLL: v_pll = v·e^{−jθ},  dθ/dt = kp·Im v_pll + ki·ε,  dε/dt = Im v_pll  (ω_pll = ω + dθ/dt)
- current source: i_s = I·e^{jθ} with I = i_d + j·i_q fixed in the PLL frame (an ideal current loop)

Closed form (G = 0; the quasi-static network drops L·di/dt): linearising
``v_q = −Vg·sin θ + R·i_q + ωL·i_d + L·i_d·dθ/dt`` at ``Vg·sin δ = R·i_q + ωL·i_d`` gives, with
``K = Vg·cos δ``,

    quasi-static:       s² + kp·K·s + ki·K = 0
    with L·di/dt:       (1 − kp·L·i_d)·s² + (kp·K − ki·L·i_d)·s + ki·K = 0

so the equilibrium needs ``ωL·i_d ≤ Vg`` (R = 0, i_q = 0: a current short-circuit ratio
``SCR_I = Vg/(ωL·i_d) ≥ 1``), the loop gain falls as ``Vg·cos δ``, and with the inductor's EMF the PLL is
stable only while ``kp·K > ki·L·i_d`` and ``kp·L·i_d < 1``: the critical SCR is
``SCR_I* = sqrt(1 + (ki/(ω·kp))²)`` and the critical integral gain ``ki* = kp·K/(L·i_d)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq


@dataclass(frozen=True)
class WeakGrid:
    """A stiff source Vg (V peak phase-neutral) at ω (rad/s) behind R (Ω) + L (H); PCC shunt G (S)."""

    Vg: float
    w: float
    R: float
    L: float
    G: float = 0.0


@dataclass(frozen=True)
class PLLUnit:
    """A GFL unit: SRF-PLL gains kp (rad/s per V), ki (rad/s² per V), current i_d + j·i_q (A peak)."""

    kp: float
    ki: float
    i_d: float
    i_q: float = 0.0


def delta_quasi_static(grid: WeakGrid, unit: PLLUnit) -> float:
    """The PLL angle δ at equilibrium (G = 0): ``Vg·sin δ = R·i_q + ωL·i_d``; ValueError if none."""
    s = (grid.R * unit.i_q + grid.w * grid.L * unit.i_d) / grid.Vg
    if abs(s) > 1.0:
        raise ValueError(f"no equilibrium: the unit cannot inject i_d = {unit.i_d} A through X = {grid.w * grid.L} ohm")
    return math.asin(s)


def closed_form_poles(grid: WeakGrid, unit: PLLUnit, line_dynamics: bool = True) -> np.ndarray:
    """The two PLL poles of the G = 0 circuit (module docstring): with or without the inductor's EMF."""
    K = grid.Vg * math.cos(delta_quasi_static(grid, unit))
    a = grid.L * unit.i_d if line_dynamics else 0.0
    return np.roots([1.0 - unit.kp * a, unit.kp * K - unit.ki * a, unit.ki * K])


def critical_scr_closed_form(unit: PLLUnit, w: float) -> float:
    """``SCR_I* = sqrt(1 + (ki/(ω·kp))²)`` (R = 0, i_q = 0, G = 0, with the inductor's EMF)."""
    return math.sqrt(1.0 + (unit.ki / (w * unit.kp)) ** 2)


def critical_ki_closed_form(grid: WeakGrid, unit: PLLUnit) -> float:
    """``ki* = kp·Vg·cos δ / (L·i_d)``: the integral gain where the PLL pair crosses the imaginary axis."""
    K = grid.Vg * math.cos(delta_quasi_static(grid, unit))
    return unit.kp * K / (grid.L * unit.i_d)


# -- the state-space model (G > 0: the line current is a state) -------------------------------------------

def rhs(x: np.ndarray, grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    """dx/dt of ``x = [θ, ε, Re i_l, Im i_l]`` (G > 0) or ``[θ, ε]`` (G = 0), frame of the source.

    ``quasi_static``: the line current follows its phasor (L·di/dt dropped); the state is then [θ, ε].
    """
    theta, eps = x[0], x[1]
    I = complex(unit.i_d, unit.i_q)
    i_s = I * np.exp(1j * theta)
    Zs = grid.R + 1j * grid.w * grid.L
    if grid.G == 0.0 or quasi_static:
        if grid.G == 0.0:
            v0 = grid.Vg + Zs * i_s          # the voltage without the EMF term
        else:                                # quasi-static with the shunt: divider of G and the line
            v0 = (i_s + grid.Vg / Zs) / (grid.G + 1.0 / Zs)
        if quasi_static or grid.G != 0.0:
            vq = (v0 * np.exp(-1j * theta)).imag
            return np.array([unit.kp * vq + unit.ki * eps, vq])
        # G = 0 with the EMF: v = v0 + L·j·dθ/dt·i_s; dθ/dt = kp·v_q + ki·ε is implicit and linear in dθ/dt
        a = (v0 * np.exp(-1j * theta)).imag
        b = (grid.L * 1j * I).imag           # ∂v_q/∂(dθ/dt)
        dtheta = (unit.kp * a + unit.ki * eps) / (1.0 - unit.kp * b)
        return np.array([dtheta, a + b * dtheta])
    i_l = complex(x[2], x[3])
    v = (i_s - i_l) / grid.G
    vq = (v * np.exp(-1j * theta)).imag
    di = (v - grid.Vg - Zs * i_l) / grid.L
    return np.array([unit.kp * vq + unit.ki * eps, vq, di.real, di.imag])


def _vq_static(theta: float, grid: WeakGrid, unit: PLLUnit) -> float:
    """Im of the PCC voltage in the PLL frame with the line at its phasor (the equilibrium condition)."""
    i_s = complex(unit.i_d, unit.i_q) * np.exp(1j * theta)
    Zs = grid.R + 1j * grid.w * grid.L
    v = (i_s + grid.Vg / Zs) / (grid.G + 1.0 / Zs)
    return float((v * np.exp(-1j * theta)).imag)


def equilibrium(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    """The equilibrium state; ValueError if there is none.

    At rest dθ/dt = 0 and dε/dt = v_q = 0, so ε = 0 and θ solves the scalar ``v_q(θ) = 0`` with the
    line at its phasor (``brentq`` between sign changes on a grid of θ); of the roots, the one where
    ``∂v_q/∂θ < 0`` (the PLL's restoring branch, cos δ > 0 at G = 0).
    """
    grid_th = np.linspace(-math.pi, math.pi, 721)
    q = np.array([_vq_static(t, grid, unit) for t in grid_th])
    roots = [brentq(_vq_static, grid_th[k], grid_th[k + 1], args=(grid, unit), xtol=1e-15)
             for k in range(len(grid_th) - 1) if q[k] > 0.0 >= q[k + 1]]
    if not roots:
        raise ValueError(f"no equilibrium: the unit cannot inject i_d = {unit.i_d} A into this grid")
    theta = min(roots, key=abs)
    if grid.G == 0.0 or quasi_static:
        return np.array([theta, 0.0])
    i_s = complex(unit.i_d, unit.i_q) * np.exp(1j * theta)
    Zs = grid.R + 1j * grid.w * grid.L
    v = (i_s + grid.Vg / Zs) / (grid.G + 1.0 / Zs)
    i_l = i_s - grid.G * v
    return np.array([theta, 0.0, i_l.real, i_l.imag])


def jacobian(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    """A = ∂f/∂x at the equilibrium by central differences (step scaled per state)."""
    x = equilibrium(grid, unit, quasi_static)
    n = x.size
    A = np.empty((n, n))
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(n)
        e[j] = h
        A[:, j] = (rhs(x + e, grid, unit, quasi_static) - rhs(x - e, grid, unit, quasi_static)) / (2 * h)
    return A


def eigenvalues(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    return np.linalg.eigvals(jacobian(grid, unit, quasi_static))


def pll_pair(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> complex:
    """The PLL eigenvalue: of the two slowest, the one with Im ≥ 0 (or the right-most if both are real)."""
    lam = eigenvalues(grid, unit, quasi_static)
    lam = lam[np.argsort(np.abs(lam))][:2]
    return complex(max(lam, key=lambda z: (z.real, z.imag)))


def abscissa(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> float:
    return float(np.max(eigenvalues(grid, unit, quasi_static).real))


def critical_ki(grid: WeakGrid, unit: PLLUnit, lo: float, hi: float, quasi_static: bool = False) -> float:
    """The integral gain in [lo, hi] where the spectral abscissa crosses zero (brentq on the reference)."""
    def g(ki):
        return abscissa(grid, PLLUnit(unit.kp, ki, unit.i_d, unit.i_q), quasi_static)
    return brentq(g, lo, hi, xtol=1e-10 * hi, rtol=1e-12)


def critical_inductance(grid: WeakGrid, unit: PLLUnit, lo: float, hi: float) -> float:
    """The Thevenin inductance in [lo, hi] where the spectral abscissa crosses zero (brentq)."""
    def g(L):
        return abscissa(WeakGrid(grid.Vg, grid.w, grid.R, L, grid.G), unit)
    return brentq(g, lo, hi, xtol=1e-12 * hi, rtol=1e-12)


# -- a time-domain check in the stationary frame ------------------------------------------------------------

def simulate_alpha_beta(grid: WeakGrid, unit: PLLUnit, t_end: float, dtheta0: float = 0.02,
                        n_out: int = 4000):
    """The G > 0 circuit in the stationary αβ frame (sinusoidal source), from the equilibrium with the
    PLL angle kicked by ``dtheta0`` rad: returns (t, θ_pll − ω·t). Independent of the dq linearisation."""
    from scipy.integrate import solve_ivp

    if grid.G == 0.0:
        raise ValueError("the αβ simulation needs G > 0 (the line current is a state)")
    x_e = equilibrium(grid, unit)
    I = complex(unit.i_d, unit.i_q)
    Zr = grid.R

    def f(t, y):
        th_abs, eps, ia, ib = y                       # θ_pll absolute angle, integrator, αβ line current
        i_l = complex(ia, ib)
        i_s = I * np.exp(1j * th_abs)
        v = (i_s - i_l) / grid.G
        vg = grid.Vg * np.exp(1j * grid.w * t)
        vq = (v * np.exp(-1j * th_abs)).imag
        di = (v - vg - Zr * i_l) / grid.L             # stationary frame: no jωL term, the current is AC
        return [grid.w + unit.kp * vq + unit.ki * eps, vq, di.real, di.imag]

    i0 = complex(x_e[2], x_e[3])
    y0 = [x_e[0] + dtheta0, x_e[1], i0.real, i0.imag]
    t = np.linspace(0.0, t_end, n_out)
    sol = solve_ivp(f, (0.0, t_end), y0, method="Radau", t_eval=t, rtol=1e-9, atol=1e-9)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.t, sol.y[0] - grid.w * sol.t - x_e[0]


def fit_damped_sine(t: np.ndarray, y: np.ndarray) -> complex:
    """σ + jω of ``y ≈ Re(c·e^{(σ+jω)t})`` by a two-pole linear prediction (Prony) on a uniform grid."""
    h = t[1] - t[0]
    Y = np.column_stack([y[1:-1], y[:-2]])
    a = np.linalg.lstsq(Y, y[2:], rcond=None)[0]
    z = np.roots([1.0, -a[0], -a[1]])
    lam = np.log(z.astype(complex)) / h
    return complex(max(lam, key=lambda s: s.imag))
