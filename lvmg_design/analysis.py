"""analyze: equilibrium, eigenvalues, modes and critical mode of every scenario.

spec -> model -> operating point -> state matrix -> modal analysis -> result.
"""

from __future__ import annotations

from dataclasses import dataclass

from .linear import StateMatrix
from .modal import ModalResult, analyse
from .models import build_model
from .spec import Spec


@dataclass(frozen=True)
class ScenarioResult:
    """Analysis of one scenario: operating point, state matrix, modes."""

    op: object               # OperatingPoint of the model
    state_matrix: StateMatrix
    modal: ModalResult

    @property
    def name(self) -> str:
        return self.op.scenario

    @property
    def stable(self) -> bool:
        return self.modal.stable

    def to_dict(self, participation: bool = True) -> dict:
        op = self.op
        dgs = [
            {"name": name, "P": float(op.P[i]), "Q": float(op.Q[i]), "E": float(op.E[i]),
             "E_droop": float(op.E_droop[i]), "delta": float(op.delta[i])}
            for i, name in enumerate(op.names)
        ]
        equilibrium = {"frequency": op.w_e, "V_L": op.V_L, "P_L": op.P_L, "Q_L": op.Q_L, "dgs": dgs}
        equilibrium.update(getattr(op, "extra", {}) or {})
        if op.residual is not None:
            equilibrium["residual"] = op.residual
        eig = []
        for m in self.modal.eigenvalues:
            item = {"re": m.re, "im": m.im}
            if m.structural:
                item["structural"] = True
            if m.multiplicity != 1:
                item["multiplicity"] = m.multiplicity
            eig.append(item)
        c = self.modal.critical
        return {
            "name": self.name,
            "equilibrium_method": op.method,
            "equilibrium": equilibrium,
            "eigenvalues": eig,
            "modes": [m.to_dict(participation) for m in self.modal.modes],
            "critical": {"re": c.re, "im": c.im, "damping_ratio": c.damping_ratio},
            "least_damped": {"re": self.modal.least_damped.re, "im": self.modal.least_damped.im,
                             "damping_ratio": self.modal.least_damped.damping_ratio},
            "stable": self.stable,
            "warnings": list(op.warnings),
        }


@dataclass(frozen=True)
class AnalysisResult:
    name: str
    model: str
    scenarios: tuple[ScenarioResult, ...]

    @property
    def equilibrium_method(self) -> str:
        methods = {s.op.method for s in self.scenarios}
        return "exact" if "exact" in methods else methods.pop()

    @property
    def warnings(self) -> list[str]:
        return [f"{s.name}: {w}" for s in self.scenarios for w in s.op.warnings]

    @property
    def stable(self) -> bool:
        return all(s.stable for s in self.scenarios)

    def to_dict(self, participation: bool = True) -> dict:
        return {
            "name": self.name,
            "model": self.model,
            "equilibrium_method": self.equilibrium_method,
            "stable": self.stable,
            "warnings": self.warnings,
            "scenarios": [s.to_dict(participation) for s in self.scenarios],
        }

    def equilibrium_frame(self):
        """Equilibrium of every DG and scenario, units in the headers."""
        import pandas as pd

        from .report.network import v_l_definition

        rows = []
        for s in self.scenarios:
            op = s.op
            for i, name in enumerate(op.names):
                rows.append({
                    "scenario": s.name, "DG": name, "method": op.method,
                    "frequency (rad/s)": op.w_e, "V_L (V)": op.V_L,
                    "P (W)": float(op.P[i]), "Q (var)": float(op.Q[i]), "E (V)": float(op.E[i]),
                    "E droop (V)": float(op.E_droop[i]), "delta (rad)": float(op.delta[i]),
                    "V_L is": v_l_definition(op, self.model),
                })
        return pd.DataFrame(rows)

    def to_frame(self):
        """Modes of every scenario."""
        import pandas as pd

        frames = []
        for s in self.scenarios:
            f = s.modal.to_frame()
            f.insert(0, "scenario", s.name)
            frames.append(f)
        return pd.concat(frames, ignore_index=True)

    def participation_frame(self):
        """Participation factors of every scenario: one row per mode, one column per state."""
        import pandas as pd

        frames = []
        for s in self.scenarios:
            f = s.modal.participation_frame().rename_axis("mode").reset_index()
            f.insert(0, "scenario", s.name)
            frames.append(f)
        return pd.concat(frames, ignore_index=True)

    def tables(self) -> dict:
        """Report tables (sheet name -> DataFrame, units in the headers)."""
        from .report.network import network_tables

        return {"Equilibrium": self.equilibrium_frame(), **network_tables(self), "Modes": self.to_frame(),
                "Participation": self.participation_frame()}


def analyze_scenario(model, scenario, participation: bool = True) -> ScenarioResult:
    op = model.operating_point(scenario)
    sm = model.linearise(op)
    return ScenarioResult(op=op, state_matrix=sm, modal=analyse(sm, participation))


def analyze(spec: Spec, model: str | None = None, equilibrium: str | None = None,
            participation: bool = True) -> AnalysisResult:
    """Analyse every scenario of ``spec`` with the chosen model.

    The simplified model of a fleet with classes (``count > 1``) or many units takes the
    structured path of :mod:`lvmg_design.aggregate` (exact class aggregation).
    """
    from .aggregate import analyze_fleet_scenario, uses_fleet_path

    if uses_fleet_path(spec, model):
        results = tuple(analyze_fleet_scenario(spec, sc, equilibrium, participation) for sc in spec.scenarios)
        return AnalysisResult(name=spec.name, model="simplified", scenarios=results)
    mdl = build_model(spec, model, equilibrium)
    results = tuple(analyze_scenario(mdl, sc, participation) for sc in spec.scenarios)
    return AnalysisResult(name=spec.name, model=mdl.name, scenarios=results)
