"""Per-unit droops and couplings, and the voltage basis they rest on: one conversion for the spec
(``m_pu``, ``n_pu``, ``coupling: {R_pu, X_pu}``) and the pandapower importer (``--m-pu``, ``--n-pu``,
``--coupling-pu``).

The basis (METHOD.md, conventions): every voltage is a **peak phase-neutral** amplitude and a
three-phase power is ``p·(v_d·i_d + v_q·i_q)`` with ``p = 3/2`` (single-phase: ``p = 1/2``), the
phase factor of eqs. (8)-(9). A DG of rating ``S`` (VA) on a system of nominal voltage ``V_n``
(peak phase-neutral) and nominal angular frequency ``ω_n`` has, in per unit of its rating:

- ``m = m_pu·ω_n/S``: the frequency drops by ``m_pu·ω_n`` at rated active power (eq. (3));
- ``n = n_pu·V_n/S``: the voltage drops by ``n_pu·V_n`` at rated reactive power (eq. (4));
- ``Z_base = p·V_n²/S``, ``R = R_pu·Z_base``, ``X = X_pu·Z_base`` (X at ``ω_n``). With
  ``V_n = √2·V_LL,rms/√3`` this is the usual ``V_LL,rms²/S`` (three-phase) or ``V_rms²/S``
  (single-phase), so a per-unit coupling means the same on every basis.

An SI droop ``n`` depends on the voltage basis (``m``, in rad/s per W, and impedances in ohm per
phase do not): from a power-invariant dq frame (``P = v_d·i_d + v_q·i_q``, ``|v|`` = line-line rms)
or a line-line rms source, ``n = n_source·√(2/3)``; from a phase rms source, ``n = n_source·√2``.
"""

from __future__ import annotations

import math

#: the factor on an SI ``n`` (V/var) given on another voltage basis, to this tool's peak phase-neutral one
N_FROM_POWER_INVARIANT = math.sqrt(2.0 / 3.0)     # also from line-line rms (three-phase)
N_FROM_PHASE_RMS = math.sqrt(2.0)


def phase_factor(phases: int) -> float:
    """``p`` of eqs. (8)-(9): 3/2 for three-phase, 1/2 for single-phase."""
    return 1.5 if phases == 3 else 0.5


def z_base(V_n: float, S: float, phases: int = 3) -> float:
    """Base impedance ``p·V_n²/S`` (ohm) of a DG of rating ``S`` (VA); ``V_n`` peak phase-neutral."""
    return phase_factor(phases) * V_n**2 / S


def droop_si(m_pu: float | None, n_pu: float | None, S: float, w_n: float, V_n: float
             ) -> tuple[float | None, float | None]:
    """``(m, n)`` in rad/s per W and V per var from per-unit droops on the rating ``S`` (None stays None)."""
    return (None if m_pu is None else m_pu * w_n / S, None if n_pu is None else n_pu * V_n / S)


def droop_pu(m: float, n: float, S: float, w_n: float, V_n: float) -> tuple[float, float]:
    """The inverse of :func:`droop_si`: ``(m_pu, n_pu)`` of SI droops on the rating ``S``."""
    return m * S / w_n, n * S / V_n


def coupling_si(R_pu: float, X_pu: float, S: float, V_n: float, phases: int = 3) -> tuple[float, float]:
    """``(R, X)`` in ohm (X at ``ω_n``) of a per-unit coupling on the rating ``S``."""
    zb = z_base(V_n, S, phases)
    return R_pu * zb, X_pu * zb


def coupling_pu(R: float, X: float, S: float, V_n: float, phases: int = 3) -> tuple[float, float]:
    """The inverse of :func:`coupling_si`: ``(R_pu, X_pu)``."""
    zb = z_base(V_n, S, phases)
    return R / zb, X / zb


def voltage_basis(phases: int, V_n: float) -> dict:
    """The voltage basis of every number the tool reads and prints (``voltage_basis`` in JSON)."""
    out = {
        "voltage": "peak phase-neutral",
        "phases": phases,
        "p": phase_factor(phases),
        "power": f"p·(v_d·i_d + v_q·i_q) with p = {'3/2' if phases == 3 else '1/2'}, total over the phases",
        "nominal_voltage": V_n,
        "nominal_voltage_phase_rms": V_n / math.sqrt(2.0),
        "n_from_phase_rms": "n = n_rms·√2",
        "m": "basis-free (rad/s per W); impedances in ohm per phase",
    }
    if phases == 3:
        out["nominal_voltage_line_rms"] = V_n * math.sqrt(1.5)
        out["n_from_power_invariant"] = "n = n_pi·√(2/3) (power-invariant dq frame or line-line rms)"
    return out


def basis_line(phases: int, V_n: float) -> str:
    """One line stating the basis and the conversions (text output, report Meta and headers)."""
    if phases == 3:
        return (f"voltages peak phase-neutral, P = 3/2·(v_d·i_d + v_q·i_q); V_n = {V_n:.6g} V "
                f"({V_n * math.sqrt(1.5):.6g} V line-line rms). A droop n from a power-invariant or "
                "line-line rms source: × √(2/3); from phase rms: × √2; m is basis-free")
    return (f"voltages peak, P = 1/2·(v_d·i_d + v_q·i_q); V_n = {V_n:.6g} V ({V_n / math.sqrt(2):.6g} V rms). "
            "A droop n from an rms source: × √2; m is basis-free")


def dg_per_unit(m: float, n: float, R: float, X: float, S: float | None, w_n: float, V_n: float,
                phases: int = 3) -> dict:
    """``{m_pu, n_pu, R_pu, X_pu}`` of a DG's designed values on its rating (empty without one)."""
    if S is None:
        return {}
    m_pu, n_pu = droop_pu(m, n, S, w_n, V_n)
    R_pu, X_pu = coupling_pu(R, X, S, V_n, phases)
    return {"m_pu": m_pu, "n_pu": n_pu, "R_pu": R_pu, "X_pu": X_pu}
