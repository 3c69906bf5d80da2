"""Pareto front between coupling impedance and droop gain (``lvmg-design tradeoff``, issue 15 point 3).

For every droop factor ``k`` of a grid (the droop gains of ``design.max_droop.vary`` times ``k``,
sharing kept) and every damping floor ``ζ_min`` asked for, the min-Z design: the common scale of
the couplings by bracketing the exact margin (:func:`lvmg_design.design.min_z` with
``design.min_Z.common_scale``), or per DG (``per_dg``). Every point is a full design result, so it is
verified (exact eigenvalues, Lyapunov certificates) in ``design.verify_model`` like ``min-Z`` itself.
The boundary answers "how much droop can I afford for this much virtual impedance": a design at
droop ``k`` needs at least ``Σ Z(k)`` of coupling; below the curve a constraint is violated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .core import Result
from .errors import SpecError
from .spec import Spec


@dataclass(frozen=True, repr=False)
class TradeoffResult(Result):
    """The min-Z boundary over a grid of droop factors (one curve per damping floor)."""

    main_table = "Trade-off"

    name: str
    model: str                       # the verification model of the designs
    vary: str                        # droop gains scaled: m | n | both
    per_dg: bool
    points: tuple[dict, ...]         # droop_factor, min_damping_ratio, status, sum_Z, scale, dgs, critical

    def brief(self) -> dict:
        return {"name": self.name, "points": len(self.points), "model": self.model}

    def curves(self) -> dict[float, list[dict]]:
        """The points grouped by damping floor, in droop order."""
        out: dict[float, list[dict]] = {}
        for p in self.points:
            out.setdefault(p["min_damping_ratio"], []).append(p)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"command": "tradeoff", "name": self.name, "model": self.model, "vary": self.vary,
                "per_dg": self.per_dg, "points": [dict(p) for p in self.points]}

    def tables(self) -> dict:
        import pandas as pd

        rows = []
        for p in self.points:
            row = {"droop factor (-)": p["droop_factor"], "min damping ratio ζ_min (-)": p["min_damping_ratio"],
                   "status": p["status"], "sum Z of the varied DGs (ohm)": p["sum_Z"],
                   "coupling scale (-)": p["scale"], "m of the first DG (rad/s/W)": p["m_first"],
                   "verified (exact eigenvalues)": p["verified"], "binding": p["binding"]}
            for d in p["dgs"]:
                row[f"{d['name']} Z (ohm)"] = d["Z"]
            rows.append(row)
        return {"Trade-off": pd.DataFrame(rows)}

    def text(self) -> str:
        head = (f"tradeoff: {self.name}, min-Z ({'per DG' if self.per_dg else 'common scale'}) against the "
                f"droop factor on {self.vary}, verified with {self.model}")
        lines = [head, f"  {'droop factor':>12} {'zeta_min':>9} {'sum Z (ohm)':>12} {'scale':>10}  status   binding"]
        for p in self.points:
            z = f"{p['sum_Z']:.6g}" if p["sum_Z"] is not None else "-"
            s = f"{p['scale']:.5g}" if p["scale"] is not None else "-"
            lines.append(f"  {p['droop_factor']:>12.5g} {p['min_damping_ratio']:>9.3g} {z:>12} {s:>10}  "
                         f"{p['status']:<8} {p['binding'] or ''}")
        return "\n".join(lines)


def droop_grid(start: float, stop: float, steps: int, log: bool = False) -> np.ndarray:
    """The droop factors (``steps`` points from ``start`` to ``stop``; geometric with ``log``)."""
    if not (start > 0 and stop > 0):
        raise SpecError([("start", "droop factors must be positive (`start` and `stop`)")])
    if steps < 2:
        raise SpecError([("steps", "give at least 2 steps")])
    return np.geomspace(start, stop, steps) if log else np.linspace(start, stop, steps)


def tradeoff(spec: Spec, start: float = 0.5, stop: float = 2.0, steps: int = 7,
             min_damping: list[float] | None = None, per_dg: bool = False, model: str | None = None,
             equilibrium: str | None = None, log: bool = False) -> TradeoffResult:
    """The min-Z design at every droop factor of the grid (and every damping floor of ``min_damping``).

    Parameters
    ----------
    spec
        The fleet; the droop gains of ``design.max_droop.vary`` are multiplied by each factor.
    start, stop, steps, log
        The droop-factor grid (:func:`droop_grid`).
    min_damping
        Damping floors ``ζ_min`` (one curve each); default ``constraints.min_damping_ratio``.
    per_dg
        Per-DG min-Z (IPOPT) instead of the common coupling scale (bracketing).
    model, equilibrium
        As for :func:`lvmg_design.design.min_z`.
    """
    from .design import min_z

    grid = droop_grid(start, stop, steps, log)
    zetas = list(min_damping) if min_damping else [spec.constraints.min_damping_ratio]
    for z in zetas:
        if not 0 <= z < 1:
            raise SpecError([("min_damping", f"damping floors lie in [0, 1), not {z:g}")])
    which = {"m": ["m"], "n": ["n"], "both": ["m", "n"]}[spec.design.max_droop.vary]
    base = spec.model_copy(update={"design": spec.design.model_copy(update={
        "robust": False,
        "min_Z": spec.design.min_Z.model_copy(update={"common_scale": not per_dg})})})
    points = []
    vm = spec.design.verify_model
    for z in zetas:
        sp_z = base.replace("constraints.min_damping_ratio", float(z))
        for k in grid:
            sp = sp_z
            for g in which:
                sp = sp.scale(f"dgs.*.{g}", float(k))
            res = min_z(sp, model=model, equilibrium=equilibrium, sdp=False)
            vm = res.verify_model or res.model
            varied = [d for d in res.dgs if d["varied"]]
            ok = res.ok
            points.append({
                "droop_factor": float(k), "min_damping_ratio": float(z), "status": res.status,
                "sum_Z": float(sum(d["Z"] for d in varied)) if ok else None,
                "scale": res.scale if ok else None, "m_first": float(sp.dgs[0].m),
                "verified": bool(ok and res.verification is not None and res.verification.eigenvalues),
                "binding": (res.critical or {}).get("binding") if ok else res.binding,
                "dgs": [{"name": d["name"], "Z": d["Z"]} for d in varied] if ok else [],
                "reason": res.reason,
            })
    return TradeoffResult(name=spec.name, model=vm, vary=spec.design.max_droop.vary, per_dg=per_dg,
                          points=tuple(points))
