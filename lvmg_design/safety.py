"""Guards that keep a wrong answer from leaving with exit 0, and the CLI's checks before any work.

Physics guards (library; raise the library's exceptions, print nothing):

- :func:`check_operating_point`: an equilibrium is accepted only if it is physical -- finite,
  every voltage positive and within :data:`VOLTAGE_BAND` of nominal (this refuses the trivial
  root ``V_L ≈ 0`` that Newton finds on a near short circuit), the load drawing power
  (``P_L ≥ 0``) and the DGs supplying at least what the load draws (``Σ P_i ≥ P_L``, couplings
  and lines only add losses);
- :func:`check_spectrum`: a spectrum that is not finite, or that does not add up to the trace of
  the state matrix (``Σ λ = tr A``, an identity of every square matrix), or that is zero where
  the trace is not, is a numerical failure, never a "stable" verdict.

CLI checks (:func:`check_report_target`, :func:`check_options`), called from thin hooks in
:mod:`lvmg_design.cli` before the computation, raise :class:`~lvmg_design.errors.SpecError`
naming the flag. Budgets on the size of the work live in :mod:`lvmg_design.limits`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError

#: accepted band of every voltage magnitude (DG internal voltages E, load-bus / node voltages) as a
#: fraction of the nominal voltage; an LV grid outside ±50 % is not an operating point to design for
#: (the network model's power flow refuses below half nominal already)
VOLTAGE_BAND = (0.5, 1.5)


# -- physics -------------------------------------------------------------------------------------


def check_operating_point(op: Any, V_n: float, counts: Any = None) -> None:
    """Refuse a non-physical equilibrium ``op`` (an ``OperatingPoint``) with the reason.

    ``counts``: units per entry of ``op.P`` where the entries are classes (fleet path).

    Raises
    ------
    InfeasibleOperatingPoint
        A non-finite quantity, a voltage outside :data:`VOLTAGE_BAND` × ``V_n`` (the trivial root
        ``V_L = 0`` of a near short circuit among them), a load that generates, or DGs that supply
        less than the load draws.
    """
    where = f"scenario {op.scenario!r}"
    values = {"w_e": op.w_e, "V_L": op.V_L, "P_L": op.P_L, "Q_L": op.Q_L}
    arrays = {"P": op.P, "Q": op.Q, "E": op.E}
    bad = [k for k, v in values.items() if not math.isfinite(float(v))]
    bad += [k for k, v in arrays.items() if not np.all(np.isfinite(np.asarray(v, float)))]
    if bad:
        raise InfeasibleOperatingPoint(f"{where}: the equilibrium is not finite ({', '.join(bad)}); "
                                       "the parameters are outside what the model can represent",
                                       scenario=op.scenario)
    lo, hi = VOLTAGE_BAND
    voltages = [("the load-bus voltage V_L", float(op.V_L))]
    voltages += [(f"the voltage E of {name}", float(e)) for name, e in zip(op.names, np.ravel(op.E), strict=False)]
    for node in (getattr(op, "extra", None) or {}).get("nodes", []) or []:
        if isinstance(node, dict) and "V" in node:
            voltages.append((f"the voltage of node {node.get('name', '?')}", float(node["V"])))
    for what, v in voltages:
        if not lo * V_n <= v <= hi * V_n:
            hint = (" -- the trivial low-voltage root: the load is (close to) a short circuit for these DGs"
                    if v < lo * V_n else "")
            raise InfeasibleOperatingPoint(
                f"{where}: {what} is {v:.4g} V, outside {lo:g} .. {hi:g} x nominal ({lo * V_n:.4g} .. "
                f"{hi * V_n:.4g} V){hint}; not a physical operating point", scenario=op.scenario)
    P = np.asarray(op.P, float)
    k = np.ones_like(P) if counts is None else np.asarray(counts, float)
    supplied = float(np.sum(P * k)) if k.shape == P.shape else float(np.sum(P))
    # grid-following units deliver their share too (rows of the whole unit or class: docs/gfl.md)
    gfls = (getattr(op, "extra", None) or {}).get("gfls", []) or []
    supplied += sum(float(g["P"]) * g.get("count", 1) for g in gfls)
    # the power scale: the larger of the flows, and never below 1e-6·V_n² W (a no-load point has
    # ~1e-10 W of Newton residual on both sides)
    scale = max(abs(supplied), abs(float(op.P_L)), float(np.sum(np.abs(P))), 1e-6 * V_n**2)
    if op.P_L < -1e-9 * scale:
        raise InfeasibleOperatingPoint(f"{where}: the load would generate {-op.P_L:.4g} W; not a physical "
                                       "operating point", scenario=op.scenario)
    # 1e-6 relative: the equilibria are solved to ~1e-9 relative residual, so a real balance
    # is far inside this and only a wrong root or a unit mix-up is refused
    if supplied < op.P_L - 1e-6 * scale:
        raise InfeasibleOperatingPoint(
            f"{where}: the DGs supply {supplied:.6g} W but the load draws {op.P_L:.6g} W; not a consistent "
            "operating point", scenario=op.scenario)


def in_voltage_band(V: Any, V_n: float, axis: int | None = None) -> Any:
    """Whether every voltage of ``V`` (along ``axis``) is finite and within :data:`VOLTAGE_BAND` × ``V_n``.

    The vectorised form of the voltage test of :func:`check_operating_point` (Monte Carlo batches).
    """
    V = np.asarray(V, float)
    lo, hi = VOLTAGE_BAND
    good = np.isfinite(V) & (V >= lo * V_n) & (V <= hi * V_n)
    return np.all(good, axis=axis)


def check_spectrum(eigenvalues: Any, A: Any = None, scenario: str = "") -> None:
    """Refuse a spectrum that cannot be trusted for a stability verdict.

    Parameters
    ----------
    eigenvalues
        The computed eigenvalues (complex), structural zero included or not.
    A
        The state matrix they belong to (optional; then ``Σ λ = tr A`` is checked).

    Raises
    ------
    SolverFailure
        Non-finite eigenvalues or state matrix, or a spectrum inconsistent with ``tr A``
        (a zero spectrum of a matrix with a non-zero trace among them).
    """
    lam = np.asarray(eigenvalues, complex).ravel()
    where = f"scenario {scenario!r}: " if scenario else ""
    if A is not None:
        A = np.asarray(A, float)
        if not np.all(np.isfinite(A)):
            raise SolverFailure(f"{where}the state matrix is not finite (overflow: parameters at the edge of "
                                "their ranges combine to numbers a float cannot hold)")
    if lam.size == 0 or not np.all(np.isfinite(lam)):
        raise SolverFailure(f"{where}the eigenvalues are not finite; no stability verdict is possible")
    if A is None or A.shape[0] != lam.size:
        if np.all(lam == 0) and lam.size > 1:
            raise SolverFailure(f"{where}the computed spectrum is zero; no stability verdict is possible")
        return
    tr = float(np.trace(A))
    total = complex(np.sum(lam))
    scale = float(np.sum(np.abs(lam))) + abs(tr)
    # a backward-stable eigensolver gives Σλ = tr A to ~n·eps·‖A‖; 1e-6 of the scale is far above
    # that and far below a lost spectrum (a zero spectrum of a matrix with trace -60 fails by 100 %)
    if scale > 0 and abs(total - tr) > 1e-6 * scale + 1e-300:
        raise SolverFailure(
            f"{where}the eigenvalues (sum {total.real:.4g}) do not add up to the trace of the state matrix "
            f"({tr:.4g}): the matrix is too badly scaled for a stability verdict")
    if tr != 0 and np.all(lam == 0):
        raise SolverFailure(f"{where}the computed spectrum is zero; no stability verdict is possible")


# -- CLI checks before work ----------------------------------------------------------------------


#: characters a report adds to the name it is given (``r.md`` -> ``r_time_response.png``)
_REPORT_ROOM = 24


def check_name_lengths(p: Path, option: str) -> None:
    """``SpecError`` naming ``option`` when a part of ``p`` is longer than the file system allows
    (``NAME_MAX``, 255 bytes on common file systems; with room for the names a report adds)."""
    probe = p.parent                          # os.path.exists: Path.exists raises on a name too long
    while not os.path.exists(probe) and probe != probe.parent:
        probe = probe.parent
    try:
        name_max = os.pathconf(probe, "PC_NAME_MAX")
        path_max = os.pathconf(probe, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):
        name_max, path_max = 255, 4096
    room = _REPORT_ROOM if option in ("--report", "path") else 0     # "path": the report layer's name of it
    for part in p.parts:
        size = len(os.fsencode(part))
        if size + room > name_max:
            raise SpecError([(option, f"the name {part[:40]}... has {size} bytes; the file system allows "
                                      f"{name_max}{f' (less {room} for the names a report adds)' if room else ''}")])
    if len(os.fsencode(os.path.abspath(p))) + room > path_max:
        raise SpecError([(option, f"the path has more than the {path_max} bytes the file system allows")])


def check_report_target(path: Path, option: str = "--report") -> None:
    """``SpecError`` naming ``option`` unless a report can be written at ``path`` (checked before work).

    The nearest existing ancestor of ``path`` must be a folder (not a file: ``x.txt/r.xlsx``) that
    this process may write into; an existing ``path`` itself must be writable.
    """
    p = Path(path)
    check_name_lengths(p, option)
    probe = p.parent
    while not probe.exists():
        if probe == probe.parent:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise SpecError([(option, f"{p} is under {probe}, which is a file, not a folder")])
    if not os.access(probe, os.W_OK | os.X_OK):
        raise SpecError([(option, f"cannot write in {probe} (permission denied)")])
    # os.access trusts the mode bits; a read-only mount, /proc or a full quota only show on a real
    # attempt: create and remove an empty folder there (the report's staging folder would go there)
    import tempfile

    try:
        os.rmdir(tempfile.mkdtemp(prefix=".lvmg-probe-", dir=probe))
    except OSError as exc:
        raise SpecError([(option, f"cannot write in {probe} ({exc.strerror or exc})")]) from None
    if p.exists() and not os.access(p, os.W_OK):
        raise SpecError([(option, f"{p} exists and is not writable")])


def _number(opt: str, value: Any, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False,
            what: str = "") -> None:
    if value is None:
        return
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb, rb = ("(" if lo_open else "["), (")" if hi_open else "]")
        raise SpecError([(opt, f"must be a finite number in {lb}{lo:g}, {hi:g}{rb}{what}, got {value!r}")])


#: flag -> (low, high, low open, high open, unit text): the ranges of the numeric options
OPTION_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "--min-damping": (0.0, 1.0, False, True, ""),
    "--min-decay": (0.0, 1e7, False, False, " 1/s"),
    "--t-end": (0.0, 1e6, True, False, " s"),
    "--dt": (0.0, 1e6, True, False, " s"),
    "--rtol": (0.0, 1.0, True, True, ""),
    "--atol": (0.0, 1e6, True, False, ""),
    "--m-pu": (0.0, 1.0, True, False, ""),
    "--n-pu": (0.0, 1.0, True, False, ""),
    "--from": (-1e300, 1e300, False, False, ""),
    "--to": (-1e300, 1e300, False, False, ""),
}


#: flags that override a spec field: the message names both (the flag first)
OVERRIDES = {"--min-damping": "constraints.min_damping_ratio", "--min-decay": "constraints.min_decay_rate"}


def check_options(params: dict[str, Any]) -> None:
    """``SpecError`` naming the flag for a numeric option outside its range (``params``: flag -> value).

    Floats must be finite (``--min-decay inf`` is refused here, not deep in a solver); ``--seed``
    must be a non-negative integer below 2**63 (numpy's generator refuses negatives).
    """
    for opt, value in params.items():
        if opt in OPTION_RANGES and value is not None:
            lo, hi, lo_open, hi_open, unit = OPTION_RANGES[opt]
            where = f" (the flag overrides {OVERRIDES[opt]})" if opt in OVERRIDES else ""
            for v in value if isinstance(value, tuple | list) else (value,):    # a repeated flag: each value
                _number(opt, v, lo, hi, lo_open, hi_open, unit + where)
    seed = params.get("--seed")
    if seed is not None and not 0 <= int(seed) < 2**63:
        raise SpecError([("--seed", f"must be an integer in [0, 2**63), got {seed}")])
