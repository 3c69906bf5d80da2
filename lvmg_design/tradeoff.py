"""Pareto front between coupling impedance and droop gain (``lvmg-design tradeoff``, issue 15 point 3).

For every droop factor ``k`` of a grid (the droop gains of ``design.max_droop.vary`` times ``k``,
sharing kept) and every damping floor ``ζ_min`` asked for, the min-Z design: the common scale of
the couplings by bracketing the exact margin (:func:`lvmg_design.design.min_z` with
``design.min_Z.common_scale``), or per DG (``per_dg``). Every point is a full design result, so it is
verified (exact eigenvalues, Lyapunov certificates) in ``design.verify_model`` like ``min-Z`` itself.
The boundary answers "how much droop can I afford for this much virtual impedance": a design at
droop ``k`` needs at least ``Σ Z(k)`` of coupling; below the curve a constraint is violated.

Monotonicity (:func:`check_monotone`): where ``Σ Z`` falls from one droop factor to the next, the next
point's design is verified at this droop factor. If it meets the constraints there, this point was not
the minimum (a solver artefact): it is replaced by that verified, smaller design. If not, the fall is
physical (on the tolerance example in network-dynamic, where the decay floor binds, a network mode
decays faster with more droop) and the point says so (``monotone: false``, ``monotone_note``).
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
                   "verified (exact eigenvalues)": p["verified"], "binding": p["binding"],
                   "binds at": binding_where(p), "scenario of the binding limit":
                       (p.get("binding_limit") or {}).get("scenario"),
                   "monotone (-)": p.get("monotone"), "note": p.get("monotone_note") or p.get("repaired")}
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
                         f"{p['status']:<8} {p['binding'] or ''}"
                         + (f" ({binding_where(p)})" if binding_where(p) else "")
                         + ("  (sum Z falls with more droop: physical)" if p.get("monotone") is False else "")
                         + ("  (repaired: the next design holds here)" if p.get("repaired") else ""))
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
    for end, value in (("start", float(grid[0])), ("stop", float(grid[-1]))):
        # the grid's ends must give droop gains the spec accepts: the error names the option (--from /
        # --to from the CLI), not the DG field it would have broken, and comes before any design
        try:
            for g in which:
                spec.scale(f"dgs.*.{g}", value)
        except SpecError as exc:
            raise SpecError([(end, f"a droop factor of {value:g} makes " + "; ".join(
                f"{p}: {m}" if p else m for p, m in exc.problems))]) from None
    base = spec.model_copy(update={"design": spec.design.model_copy(update={
        "robust": False,
        "min_Z": spec.design.min_Z.model_copy(update={"common_scale": not per_dg})})})
    points = []
    designs = []
    from .design.crosscheck import unrejected
    from .design.fidelity import default_verify_model

    vm = default_verify_model(spec).model
    for z in zetas:
        sp_z = base.replace("constraints.min_damping_ratio", float(z))
        for k in grid:
            sp = sp_z
            for g in which:
                sp = sp.scale(f"dgs.*.{g}", float(k))
            res = min_z(sp, model=model, equilibrium=equilibrium, sdp=False)
            vm = res.verify_model or res.model
            varied = [d for d in res.dgs if d["varied"]]
            # the curve in the verification model; a point a more faithful model rejects keeps its values and
            # says so in its status (optimistic, issue 25)
            ok = unrejected(res).ok
            points.append({
                "droop_factor": float(k), "min_damping_ratio": float(z), "status": res.status.value,
                "status_in_verify_model": unrejected(res).status.value,
                "sum_Z": float(sum(d["Z"] for d in varied)) if ok else None,
                "scale": res.scale if ok else None, "m_first": float(sp.dgs[0].m),
                "verified": bool(ok and res.verification is not None and res.verification.eigenvalues),
                "binding": (res.critical or {}).get("binding") if ok else res.binding,
                "binding_limit": (res.critical or {}).get("binding_limit") if ok else None,
                "dgs": [{"name": d["name"], "Z": d["Z"]} for d in varied] if ok else [],
                "reason": res.reason,
                "warnings": _limit_warnings(res.warnings),
            })
            designs.append(res.spec if ok else None)
    points = check_monotone(points, designs, which, vm, equilibrium)
    return TradeoffResult(name=spec.name, model=vm, vary=spec.design.max_droop.vary, per_dg=per_dg,
                          points=tuple(points))


def _limit_warnings(warnings) -> list[str]:
    """The operating-limit warnings of a point's design (a rated DG overloaded, a node out of band)."""
    return [w for w in warnings if "no constraints.max_loading set" in w or "no constraints.node_voltage set" in w]


def binding_where(p: dict) -> str:
    """Where the point's binding limit binds, in words (``node Bus R16 voltage 0.9 pu (limit 0.9 pu)``)."""
    bl = p.get("binding_limit") or {}
    if bl.get("kind") == "design bound":
        bl = bl.get("nearest_constraint") or {}
        return f"at the design bound; nearest {bl.get('constraint', '?')}: {bl.get('text', '')}".rstrip(": ")
    return bl.get("text", "")


#: a fall of ``Σ Z`` with more droop smaller than this (relative) is round-off of the boundary search
#: (brentq to 1e-9, the answer 1e-6 of the natural margin inside the boundary), not a fall
MONOTONE_RTOL = 1e-6


def check_monotone(points: list[dict], designs: list, which: list[str], model: str,
                   equilibrium: str | None) -> list[dict]:
    """Every curve non-decreasing in the droop factor, or each fall shown to be physical.

    For consecutive points ``a`` (droop ``k_a``) and ``b`` (``k_b > k_a``) of one damping floor with
    ``Σ Z_b < Σ Z_a``: ``b``'s couplings at droop ``k_a`` are verified (:func:`lvmg_design.certify.verify`:
    exact eigenvalues, Lyapunov certificate, in ``model``). Passing, ``a`` was no minimum: it takes that
    design (``repaired``), and the check runs again from the start; failing, ``a`` gets ``monotone: false``
    and the reason. Every other point with a design gets ``monotone: true``.
    """
    import math

    from .certify import verify
    from .design.evidence import critical
    from .design.outcome import Evidence, Status, decide_status
    from .design.parametrisation import replace_many, resolve_equilibrium

    points = [dict(p) for p in points]
    for p in points:
        p.setdefault("monotone", True if p["sum_Z"] is not None else None)
    order: dict[float, list[int]] = {}
    for j, p in enumerate(points):
        order.setdefault(p["min_damping_ratio"], []).append(j)
    for idx in order.values():
        idx = sorted(idx, key=lambda j: points[j]["droop_factor"])
        changed = True
        while changed:
            changed = False
            for a, b in zip(idx, idx[1:], strict=False):
                pa, pb = points[a], points[b]
                if pa["sum_Z"] is None or pb["sum_Z"] is None or designs[a] is None or designs[b] is None:
                    continue
                if pb["sum_Z"] >= pa["sum_Z"] * (1 - MONOTONE_RTOL):
                    continue
                w_n = designs[b].system.nominal_frequency
                zs = [(d.name, d.coupling.impedance(w_n)) for d in designs[b].dgs]
                # b's couplings, a's droop gains (and everything else)
                trial = replace_many(designs[a], [item for nm, z in zs for item in (
                    (f"dgs.{nm}.coupling.Z", abs(z)), (f"dgs.{nm}.coupling.theta", math.atan2(z.imag, z.real)))])
                method = resolve_equilibrium(trial, model, equilibrium)
                ver = verify(trial, model, method, sdp=False)
                if ver.passed:                # a solver artefact: the smaller design holds at a's droop
                    designs[a] = trial
                    crit = critical(ver, trial.constraints, trial)
                    pa.update({"sum_Z": pb["sum_Z"], "scale": pb["scale"], "dgs": [dict(d) for d in pb["dgs"]],
                               "binding": crit.get("binding"), "binding_limit": crit.get("binding_limit"),
                               "verified": bool(ver.eigenvalues), "monotone": True,
                               "repaired": f"the design at droop factor {pb['droop_factor']:g} meets the "
                                           f"constraints here too (smaller sum Z): taken"})
                    for key in ("status", "status_in_verify_model"):   # a taken design: verified, no optimum
                        if pa.get(key) == Status.SOLVED:
                            pa[key] = decide_status(Evidence(verified=True)).value
                    changed = True
                    break
                pa["monotone"] = False
                pa["monotone_note"] = (f"sum Z falls to {pb['sum_Z']:.6g} at droop factor {pb['droop_factor']:g}, "
                                       f"whose design violates the constraints at this droop factor ({model}, "
                                       "exact eigenvalues): physical, not a solver artefact")
    return points
