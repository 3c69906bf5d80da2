"""Result of a design command (min-Z, max-droop): JSON (``to_dict``) and tables (``tables``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..core import Result
from .outcome import Status


@dataclass(frozen=True, repr=False)
class DesignResult(Result):
    """A verified design, or the reason why there is none.

    ``status``:

    - ``solved``: verified in the verification model (``verify_model``) by the independent
      verification (:mod:`lvmg_design.certify`), optimal (IPOPT converged, or the boundary of a
      one-parameter problem bracketed) and a 1 % step of each varied DG toward a better objective
      breaks a constraint (``optimality``);
    - ``feasible``: verified in the verification model, not proven optimal (a warning says why);
    - ``optimistic``: meets the constraints only in a lower-fidelity model: the design model (the
      verification model found none), or the verification model itself where the cross-fidelity
      re-check in a more faithful one rejects the design (``reason`` names it;
      ``status_in_verify_model`` keeps the verification model's own verdict);
    - ``infeasible``: no design found meets them, with ``reason`` naming the constraint, the
      scenario and, where a bound decides, the bound (``binding``);
    - ``not-robust`` (``design.robust``): the worst-case search or the Monte Carlo certificate still
      finds a violated point of the tolerances box (``robust``, ``reason``);
    - ``failed``: no design at all (the solver failed or no operating point exists; the command line
      builds it from the error).

    The status is decided in one place, :func:`lvmg_design.design.outcome.decide_status`.
    """

    main_table = "Design"

    command: str                       # "min-Z" | "max-droop"
    status: Status                     # solved | feasible | optimistic | not-robust | infeasible | failed
    model: str
    equilibrium_method: str
    dgs: tuple[dict, ...]              # per spec DG: name, Z, theta, R, L, m, n, varied
    scale: float | None
    critical: dict | None              # binding mode of the verification {re, im, damping_ratio, scenario}
    verification: Any | None           # certify.Verification
    reason: str | None = None
    solver: dict = field(default_factory=dict)
    constraints: dict = field(default_factory=dict)
    spec: Any = None                   # the designed spec (solved) or the best point (infeasible)
    warnings: tuple[str, ...] = ()
    cross_check: dict | None = None    # network-dynamic re-check of a simplified design (crosscheck.py)
    design_model: str | None = None    # the model of the first stage (--model / analysis.model)
    verify_model: str | None = None    # the model the design is verified in (design.verify_model)
    verify_model_reason: str | None = None   # why that model (design/fidelity.py: the spec's key, or the data)
    continuation: tuple[dict, ...] = ()   # every stage: model, answer, verdict in the verification model
    optimality: dict | None = None     # multipliers, 1 % steps per DG, common-scale comparison
    binding: str | None = None         # infeasible: the constraint (or bound) that decides
    robust: dict | None = None         # design.robust: worst case, cost, certificate (design/robust.py)
    #: the status in the verification model alone, where a more faithful re-check changed it (issue 25)
    status_in_verify_model: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))       # one type, whoever built the result

    @property
    def ok(self) -> bool:
        """A design that meets the constraints in the verification model (exit 0)."""
        return self.status.ok

    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from ..text import design_text

        return design_text(self)

    def brief(self) -> dict:
        return {"command": self.command, "status": self.status.value, "model": self.model, "scale": self.scale}

    @property
    def solved(self) -> bool:
        return self.status is Status.SOLVED

    def to_dict(self) -> dict:
        out: dict = {
            "command": self.command,
            "status": self.status.value,
            "model": self.model,
            "equilibrium_method": self.equilibrium_method,
            "dgs": [dict(d) for d in self.dgs],
            "scale": self.scale,
            "critical": self.critical,
            "verification": (self.verification.to_dict() if self.verification is not None
                             else {"eigenvalues": False, "certificate": False}),
            "constraints": dict(self.constraints),
            "solver": dict(self.solver),
            "warnings": list(self.warnings),
            "design_model": self.design_model or self.model,
            "verify_model": self.verify_model or self.model,
            "verify_model_reason": self.verify_model_reason or "design.verify_model",
            "status_in_verify_model": str(self.status_in_verify_model or self.status),
            "continuation": [dict(s) for s in self.continuation],
        }
        out["verification"]["model"] = self.verify_model or self.model
        if self.optimality is not None:
            out["optimality"] = dict(self.optimality)
        if self.binding is not None:
            out["binding"] = self.binding
        if self.cross_check is not None:
            cc = self.cross_check
            out["cross_fidelity"] = dict(cc)
            out["verification"]["network_dynamic"] = (bool(cc.get("stable") and cc.get("meets_constraints"))
                                                      if cc.get("applicable") else None)
        if self.reason is not None:
            out["reason"] = self.reason
        if self.robust is not None:
            out["robust"] = dict(self.robust)
        if self.spec is not None:
            from ..perunit import voltage_basis

            out["voltage_basis"] = voltage_basis(self.spec.system.phases, self.spec.system.nominal_voltage)
        return out

    # -- tables for the report layer ----------------------------------------------------------
    def tables(self) -> dict:
        """``Design``, ``Verification``, ``Equilibrium``, ``Modes``, ``Participation`` (of the designed
        system, from the verification's analysis), ``Cross-check``, ``Continuation``, ``Optimality``,
        ``Robust``, ``Summary``: DataFrames with units in the headers."""
        import pandas as pd

        out = {"Design": pd.DataFrame([_dg_row(d) for d in self.dgs]),
               "Verification": pd.DataFrame(_verification_rows(self.verification, self.solver.get("formulation")))}
        out.update(_analysis_tables(self.verification))
        if self.cross_check is not None and self.cross_check.get("applicable"):
            out["Cross-check"] = _cross_check_table(self.cross_check)
        if self.continuation:
            vm = self.verify_model or self.model
            out["Continuation"] = pd.DataFrame([_stage_row(s, self.dgs, vm) for s in self.continuation])
        if self.optimality is not None:
            out["Optimality"] = _optimality_table(self.optimality)
        if self.robust is not None:
            out["Robust"] = _robust_table(self.robust)
        out["Summary"] = pd.DataFrame([{"field": k, "value": v} for k, v in self._summary().items()])
        return out

    def _summary(self) -> dict:
        summary = {"status": self.status.value, "design model": self.design_model, "verification model":
                   self.verify_model, "scale (-)": self.scale, "reason": self.reason,
                   **{f"solver {k}": v for k, v in self.solver.items()}}
        if self.verification is not None and self.verification.bracket is not None:
            b = self.verification.bracket
            summary.update({"bracketing root (-)": b.root, "bracketing relative difference (-)":
                            b.relative_difference, "bracketing agrees": b.agrees})
        if self.critical is not None:
            bl = self.critical.get("binding_limit") or {}
            summary["binding constraint"] = self.critical.get("binding")
            summary["binding limit (where)"] = bl.get("text") or (bl.get("nearest_constraint") or {}).get("text")
            summary["binding limit scenario"] = bl.get("scenario")
            summary["critical mode scenario"] = self.critical.get("scenario")
        if self.cross_check is not None:
            summary["cross-check (network-dynamic)"] = self.cross_check.get("message", "")
        return summary


def _dg_row(d: dict) -> dict:
    """One designed DG as a ``Design`` row (per unit of its rating where it has one, lvmg_design.perunit)."""
    return {"DG": d["name"], "varied": d["varied"], "Z (ohm)": d["Z"], "theta (rad)": d["theta"],
            "theta (deg)": math.degrees(d["theta"]), "R (ohm)": d["R"], "L (H)": d["L"],
            "m (rad/s/W)": d["m"], "n (V/var)": d["n"],
            **({"m (pu)": d["m_pu"], "n (pu)": d["n_pu"], "R (pu)": d["R_pu"], "X (pu)": d["X_pu"]}
               if "m_pu" in d else {})}


def _verification_rows(ver, formulation) -> list[dict]:
    """Per scenario: verdict, margins, limits, loading, the certificates."""
    rows = []
    for s in (ver.scenarios if ver is not None else ()):
        row = {"scenario": s.scenario, "formulation": formulation, "pass": s.check.passed,
               "binding": s.check.binding}
        for k, v in s.check.margins.items():
            row[f"margin {k}"] = v
        for k, lm in getattr(s.check, "limits", {}).items():
            row[f"{k.split(' (')[0]} binds at"] = lm.text()
        for r in getattr(s.check, "observed", {}).get("loading", []):
            row[f"{r['dg']} loading |S|/rating (-)"] = r["loading"]
        cert = s.certificate
        row["Lyapunov decay"] = cert.decay.passed
        row["Lyapunov damping"] = None if cert.damping is None else cert.damping.passed
        row["SDP"] = cert.sdp_passed
        row["SDP status"] = "; ".join(c.status for c in (cert.sdp_decay, cert.sdp_damping) if c is not None)
        rows.append(row)
    return rows


def _analysis_tables(ver) -> dict:
    """``Equilibrium``, ``Modes``, ``Participation`` of the designed system (the verification's analysis)."""
    import pandas as pd

    if ver is None or not ver.analysis.scenarios:
        return {}
    modes = []
    for sr in ver.analysis.scenarios:
        f = sr.modal.to_frame()
        f.insert(0, "scenario", sr.name)
        modes.append(f)
    out = {"Equilibrium": ver.analysis.equilibrium_frame(), "Modes": pd.concat(modes, ignore_index=True)}
    if any(m.participation for s in ver.analysis.scenarios for m in s.modal.modes):
        out["Participation"] = ver.analysis.participation_frame()
    return out


def _cross_check_table(cc: dict):
    import pandas as pd

    return pd.DataFrame([
        {"model": cc["model"], "scenario": r["name"], "stable": r["stable"],
         "meets constraints": r["meets_constraints"], "critical Re λ (1/s)": r["critical"]["re"],
         "critical Im λ (rad/s)": r["critical"]["im"], "critical damping ratio ζ (-)": r["critical"]["damping_ratio"],
         **{f"margin {k}": v for k, v in r["margins"].items()}}
        for r in cc.get("scenarios", [])
    ] or [{"model": cc["model"], "scenario": "-", "stable": False, "meets constraints": False}])


def _optimality_table(op: dict):
    """The 1 % steps per DG, the multipliers, the common-scale comparison."""
    import pandas as pd

    rows = [{"DG": s["dg"], "at bound": s["at_bound"], f"{100 * op['step']:g} % step breaks a constraint": s["breaks"],
             "relative margin after the step (-)": s["margin"]} for s in op.get("steps", [])]
    rows += [{"DG": f"multiplier: {k}", "relative margin after the step (-)": v}
             for k, v in op.get("multipliers", {}).items()]
    if "common_scale_comparison" in op:
        cmp_ = op["common_scale_comparison"]
        label = "common scale vs per DG (Σ Z/Σ Z⁰)"
        if cmp_.get("common_scale_verified") is False:
            label += ", the common scale bracketed, not verified"
        rows.append({"DG": label, "relative margin after the step (-)":
                     cmp_.get("common_scale"), "at bound": cmp_.get("per_dg")})
    return pd.DataFrame(rows)


def _robust_table(block: dict):
    """The ``Robust`` sheet: nominal vs robust design, the worst point, the certificates."""
    import pandas as pd

    nom = block["nominal"]
    rows = [{"item": "robust", "nominal design": None, "robust design": "yes" if block["robust"] else "no"},
            {"item": "objective (sum Z of the varied DGs, ohm, or mean m)", "nominal design": nom["objective"],
             "robust design": block.get("objective")},
            {"item": "cost of robustness (robust / nominal)", "nominal design": 1.0,
             "robust design": block.get("cost")},
            {"item": "design factor along the ray (-)", "nominal design": 1.0, "robust design": block["factor"]}]
    for label, key in (("probability (certificate)", "probability"), ("samples", "samples"),
                       ("failed samples", "failed"), ("model", "model")):
        rows.append({"item": label, "nominal design": (nom.get("certificate") or {}).get(key),
                     "robust design": (block.get("certificate") or {}).get(key)})
    for which, c in (("nominal design", nom.get("certificate")), ("robust design", block.get("certificate"))):
        if c:
            rows.append({"item": f"95 % interval ({which})",
                         which: f"{c['interval'][0]:.4f} .. {c['interval'][1]:.4f}"})
    w = block["worst"]
    rows.append({"item": "worst point found: relative margin (-)", "robust design": w["margin"]})
    rows += [{"item": f"worst point: factor of {p}", "robust design": f} for p, f in w["factors"].items()]
    rows += [{"item": f"iteration {h['iteration']}: factor, worst margin", "robust design":
              f"{h['k']}, {h['worst_margin']}"} for h in block["history"]]
    nlp = block.get("nlp")
    if nlp:
        rows += [{"item": "per-DG robust NLP taken", "robust design": "yes" if nlp["accepted"] else "no"},
                 {"item": "per-DG robust NLP: why not" if not nlp["accepted"] else "per-DG robust NLP: status",
                  "robust design": nlp["reason"] or nlp["status"]},
                 {"item": "per-DG robust NLP: parameter scenarios", "robust design": nlp.get("scenario_count")},
                 {"item": "objective of the ray answer (same unit)", "robust design": nlp.get("ray_objective_value")}]
        rows += [{"item": f"NLP {h['iteration']}: objective, worst margin", "robust design":
                  f"{h['objective']}, {h['worst_margin']}"} for h in nlp.get("history", [])]
    return pd.DataFrame(rows)


def _stage_row(stage: dict, dgs, vm: str) -> dict:
    """One continuation stage as a report row (design values side by side); ``vm``: the verification model,
    whose check the row carries under the CONTRACT keys of :func:`lvmg_design.design.evidence.vm_fields`."""
    row = {"model": stage["model"], "source": stage.get("source"), "converged": stage.get("converged"),
           "verified in own model": stage.get("verified"), "objective (-)": stage.get("objective")}
    if f"meets_constraints_in_{vm}" in stage:
        row[f"meets constraints in {vm}"] = bool(stage[f"meets_constraints_in_{vm}"])
    if f"worst_margin_in_{vm}" in stage:
        row[f"worst relative margin in {vm} (-)"] = stage[f"worst_margin_in_{vm}"]
    varied = {d["name"] for d in dgs if d.get("varied")}
    for d in stage.get("dgs", []):
        if d["name"] in varied:
            row[f"{d['name']} Z (ohm)"] = d["Z"]
            row[f"{d['name']} m (rad/s/W)"] = d["m"]
    cr = stage.get("critical")
    if cr:
        row["binding"] = cr.get("binding")
        row["binds at"] = (cr.get("binding_limit") or {}).get("text")
        row["critical ζ (-)"] = cr.get("damping_ratio")
    return row
