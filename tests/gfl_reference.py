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
    """A GFL unit: SRF-PLL gains kp (rad/s per V), ki (rad/s² per V) and its current reference.

    Constant current (``w_v`` None): ``i_d + j·i_q`` (A peak) in the PLL frame. Power set-point
    (``w_v`` given): ``i_d = P/(p·V_m)``, ``i_q = −Q/(p·V_m)`` with ``V_m`` the PCC voltage's d component
    through a first-order low-pass ``dV_m/dt = w_v·(v_d − V_m)`` (the structure of a GFL's outer loop
    that divides its power set-point by a filtered voltage measurement).
    """

    kp: float
    ki: float
    i_d: float = 0.0
    i_q: float = 0.0
    P: float | None = None
    Q: float = 0.0
    w_v: float | None = None
    p: float = 1.5

    @property
    def power_mode(self) -> bool:
        return self.w_v is not None

    def current(self, V_m: float | None) -> complex:
        """The current reference in the PLL frame."""
        if not self.power_mode:
            return complex(self.i_d, self.i_q)
        return complex(self.P / (self.p * V_m), -self.Q / (self.p * V_m))

    def with_gains(self, kp: float | None = None, ki: float | None = None) -> PLLUnit:
        from dataclasses import replace

        return replace(self, kp=self.kp if kp is None else kp, ki=self.ki if ki is None else ki)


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

def _layout(grid: WeakGrid, unit: PLLUnit, quasi_static: bool) -> tuple[int, bool]:
    """(number of states, line current a state): ``x = [θ, ε, (V_m), (Re i_l, Im i_l)]``."""
    line = grid.G != 0.0 and not quasi_static
    return 2 + unit.power_mode + 2 * line, line


def rhs(x: np.ndarray, grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    """dx/dt of ``x = [θ, ε, (V_m: power set-point), (Re i_l, Im i_l: G > 0)]``, frame of the source.

    ``quasi_static``: the line at its phasor (``L·di/dt`` dropped), so no line-current states.
    """
    n, line = _layout(grid, unit, quasi_static)
    theta, eps = x[0], x[1]
    V_m = x[2] if unit.power_mode else None
    I = unit.current(V_m)
    i_s = I * np.exp(1j * theta)
    Zs = grid.R + 1j * grid.w * grid.L
    rot = np.exp(-1j * theta)
    if line:
        i_l = complex(x[-2], x[-1])
        v = (i_s - i_l) / grid.G
        v_pll = v * rot
        dtheta = unit.kp * v_pll.imag + unit.ki * eps
    elif grid.G != 0.0 or quasi_static:
        # the line at its phasor: with the shunt a divider of G and the line; G = 0 the source's drop
        v = (i_s + grid.Vg / Zs) / (grid.G + 1.0 / Zs) if grid.G != 0.0 else grid.Vg + Zs * i_s
        v_pll = v * rot
        dtheta = unit.kp * v_pll.imag + unit.ki * eps
    else:
        # G = 0 with the EMF: v = Vg + Zs·i_s + L·di_s/dt, and with I fixed over an instant
        # di_s/dt = j·(dθ/dt)·i_s + (dI/dt)·e^{jθ}; dθ/dt = kp·v_q + ki·ε is implicit, linear in dθ/dt
        v0 = (grid.Vg + Zs * i_s) * rot                # the PCC voltage without L·di/dt, PLL frame
        b = grid.L * 1j * I                            # ∂v_pll/∂(dθ/dt)
        if unit.power_mode:
            # dI/dt = −I·(dV_m/dt)/V_m, so v_pll = v0 + b·ω + c·dV with c = −L·I/V_m; the unknowns
            # ω = dθ/dt = kp·Im v_pll + ki·ε and dV = dV_m/dt = w_v·(Re v_pll − V_m): a 2 × 2 linear system
            c = -grid.L * I / V_m
            M = np.array([[1.0 - unit.kp * b.imag, -unit.kp * c.imag],
                          [-unit.w_v * b.real, 1.0 - unit.w_v * c.real]])
            rhs_ = np.array([unit.kp * v0.imag + unit.ki * eps, unit.w_v * (v0.real - V_m)])
            dtheta, dV = np.linalg.solve(M, rhs_)
            v_pll = v0 + b * dtheta + c * dV
            return np.array([dtheta, v_pll.imag, dV])
        dtheta = (unit.kp * v0.imag + unit.ki * eps) / (1.0 - unit.kp * b.imag)
        v_pll = v0 + b * dtheta
        return np.array([dtheta, v_pll.imag])
    out = [dtheta, v_pll.imag]
    if unit.power_mode:
        out.append(unit.w_v * (v_pll.real - V_m))
    if line:
        di = (v - grid.Vg - Zs * i_l) / grid.L
        out += [di.real, di.imag]
    assert len(out) == n
    return np.array(out)


def _static(theta: float, grid: WeakGrid, unit: PLLUnit) -> tuple[float, float | None]:
    """The PCC voltage's q component in the PLL frame with the line at its phasor, and V_m (power mode).

    The PCC voltage is affine in the injected current: ``v = a + Zp·i_s`` with the divider
    ``Zp = 1/(G + 1/Zs)`` and ``a = Zp·Vg/Zs``. Constant current: ``v_q`` at once. Power set-point:
    ``I = (P − jQ)/(p·V_m)`` and ``V_m = v_d`` give ``V_m² − Re(A)·V_m − Re(B) = 0`` with ``A = a·e^{−jθ}``,
    ``B = Zp·(P − jQ)/p``; the high-voltage root (NaN where there is none at this θ).
    """
    Zs = grid.R + 1j * grid.w * grid.L
    Zp = 1.0 / (grid.G + 1.0 / Zs)
    A = Zp * grid.Vg / Zs * np.exp(-1j * theta)
    if not unit.power_mode:
        return float((A + Zp * complex(unit.i_d, unit.i_q)).imag), None
    B = Zp * complex(unit.P, -unit.Q) / unit.p
    disc = A.real ** 2 + 4.0 * B.real
    if disc < 0.0:
        return math.nan, None
    V_m = 0.5 * (A.real + math.sqrt(disc))
    if V_m <= 0.0:
        return math.nan, None
    return float(A.imag + B.imag / V_m), V_m


def equilibrium(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> np.ndarray:
    """The equilibrium state; ValueError if there is none.

    At rest dθ/dt = 0 and dε/dt = v_q = 0, so ε = 0, ``V_m = v_d``, and θ solves the scalar
    ``v_q(θ) = 0`` with the line at its phasor (:func:`_static`; ``brentq`` between sign changes on a
    grid of θ); of the roots, the one where ``∂v_q/∂θ < 0`` (the PLL's restoring branch, cos δ > 0 at
    G = 0) nearest to 0.
    """
    def q(t):
        return _static(t, grid, unit)[0]

    grid_th = np.linspace(-math.pi, math.pi, 721)
    qs = np.array([q(t) for t in grid_th])
    roots = [brentq(q, grid_th[k], grid_th[k + 1], xtol=1e-15)
             for k in range(len(grid_th) - 1) if qs[k] > 0.0 >= qs[k + 1]]
    if not roots:
        raise ValueError("no equilibrium: the unit cannot inject its current into this grid")
    theta = min(roots, key=abs)
    V_m = _static(theta, grid, unit)[1]
    n, line = _layout(grid, unit, quasi_static)
    x = [theta, 0.0] + ([V_m] if unit.power_mode else [])
    if line:
        i_s = unit.current(V_m) * np.exp(1j * theta)
        Zs = grid.R + 1j * grid.w * grid.L
        v = (i_s + grid.Vg / Zs) / (grid.G + 1.0 / Zs)
        i_l = i_s - grid.G * v
        x += [i_l.real, i_l.imag]
    return np.array(x)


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
    """The PLL eigenvalue (Im ≥ 0): the right-most of the oscillatory eigenvalues."""
    lam = eigenvalues(grid, unit, quasi_static)
    lam = lam[np.abs(lam.imag) > 1e-9 * np.abs(lam)]
    z = lam[np.argmax(lam.real)]
    return complex(z.real, abs(z.imag))


def abscissa(grid: WeakGrid, unit: PLLUnit, quasi_static: bool = False) -> float:
    return float(np.max(eigenvalues(grid, unit, quasi_static).real))


def critical_ki(grid: WeakGrid, unit: PLLUnit, lo: float, hi: float, quasi_static: bool = False) -> float:
    """The integral gain in [lo, hi] where the spectral abscissa crosses zero (brentq on the reference)."""
    def g(ki):
        return abscissa(grid, unit.with_gains(ki=ki), quasi_static)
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
    pm = unit.power_mode

    def f(t, y):
        th_abs, eps = y[0], y[1]                      # θ_pll absolute angle, integrator
        V_m = y[2] if pm else None
        i_l = complex(y[-2], y[-1])                   # αβ line current
        i_s = unit.current(V_m) * np.exp(1j * th_abs)
        v = (i_s - i_l) / grid.G
        vg = grid.Vg * np.exp(1j * grid.w * t)
        v_pll = v * np.exp(-1j * th_abs)
        di = (v - vg - grid.R * i_l) / grid.L         # stationary frame: no jωL term, the current is AC
        out = [grid.w + unit.kp * v_pll.imag + unit.ki * eps, v_pll.imag]
        if pm:
            out.append(unit.w_v * (v_pll.real - V_m))
        return out + [di.real, di.imag]

    y0 = list(x_e)
    y0[0] += dtheta0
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
