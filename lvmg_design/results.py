"""Result records of the analysis: one scenario, every scenario, a fleet scenario (per class).

Computation only; the records print themselves (:meth:`AnalysisResult.summary`), convert to JSON
(``to_dict``) and to report tables (``tables``, ``to_frame``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .core import OperatingPoint, Result
from .linear import StateMatrix
from .modal import ModalResult


@dataclass(frozen=True, repr=False)
class ScenarioResult(Result):
    """Analysis of one scenario: operating point, state matrix, modes."""

    main_table = "Modes"

    op: OperatingPoint
    state_matrix: StateMatrix
    modal: ModalResult

    def brief(self) -> dict:
        return {"name": self.name, "method": self.op.method, "stable": self.stable,
                "critical": complex(round(self.modal.critical.re, 6), round(self.modal.critical.im, 6)),
                "modes": len(self.modal.modes)}

    @classmethod
    def of(cls, op: OperatingPoint, sm: StateMatrix, modal: ModalResult) -> ScenarioResult:
        """The result of one scenario from the three steps of the model protocol."""
        return cls(op=op, state_matrix=sm, modal=modal)

    @property
    def name(self) -> str:
        return self.op.scenario

    @property
    def stable(self) -> bool:
        return self.modal.stable

    @property
    def unit_op(self) -> OperatingPoint:
        """The operating point with one entry per unit (as the nonlinear model numbers them)."""
        return self.op

    def tables(self) -> dict:
        """``Modes`` and ``Participation`` of this scenario (DataFrames, units in the headers)."""
        return {"Modes": self.modal.to_frame(),
                "Participation": self.modal.participation_frame().rename_axis("mode").reset_index()}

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
            if m.artefact:
                item["artefact"] = m.artefact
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
            **({"notes": list(self.modal.notes)} if self.modal.notes else {}),
        }


@dataclass(frozen=True, repr=False)
class AnalysisResult(Result):
    """Every scenario of a spec analysed with one model (the result of :func:`lvmg_design.analyze`)."""

    main_table = "Modes"

    name: str
    model: str
    scenarios: tuple[ScenarioResult, ...]
    voltage_basis: dict | None = None      # lvmg_design.perunit.voltage_basis of the spec's system
    model_warnings: tuple[str, ...] = ()   # about the model as a whole (once, not per scenario)
    model_notes: tuple[str, ...] = ()

    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from .text import analysis_text

        return analysis_text(self)

    def brief(self) -> dict:
        return {"name": self.name, "model": self.model, "equilibrium_method": self.equilibrium_method,
                "scenarios": [s.name for s in self.scenarios], "stable": self.stable}

    @property
    def equilibrium_method(self) -> str:
        methods = {s.op.method for s in self.scenarios}
        return "exact" if "exact" in methods else methods.pop()

    @property
    def warnings(self) -> list[str]:
        return [*self.model_warnings, *(f"{s.name}: {w}" for s in self.scenarios for w in s.op.warnings)]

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
            **({"voltage_basis": dict(self.voltage_basis)} if self.voltage_basis else {}),
            **({"notes": list(self.model_notes)} if self.model_notes else {}),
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
        from .gfl_tables import equilibrium_frame as gfl_equilibrium
        from .report.network import network_tables

        gfl = gfl_equilibrium(self)
        return {"Equilibrium": self.equilibrium_frame(), **({"GFL equilibrium": gfl} if gfl is not None else {}),
                **network_tables(self), "Modes": self.to_frame(), "Participation": self.participation_frame()}


@dataclass(frozen=True, repr=False)
class FleetScenarioResult(ScenarioResult):
    """A scenario analysed per class; the JSON adds ``count`` per DG and the path's notes."""

    counts: np.ndarray = field(default_factory=lambda: np.ones(0))
    notes: tuple[str, ...] = ()

    @classmethod
    def of(cls, op: OperatingPoint, sm: StateMatrix, modal: ModalResult) -> FleetScenarioResult:
        """The result from the class model's steps (class sizes from ``sm.counts``)."""
        return cls(op=op, state_matrix=sm, modal=modal, counts=sm.counts, notes=modal.notes)

    @property
    def unit_op(self) -> OperatingPoint:
        """The class operating point expanded to every unit (``NAME#k`` for a class of k > 1)."""
        from dataclasses import replace

        op, reps = self.op, self.counts.astype(int)
        names = tuple(n if k == 1 else f"{n}#{j + 1}" for n, k in zip(op.names, reps, strict=True)
                      for j in range(k))
        return replace(op, names=names, **{a: np.repeat(getattr(op, a), reps)
                                           for a in ("P", "Q", "E", "E_droop", "delta")})

    def to_dict(self, participation: bool = True) -> dict:
        out = super().to_dict(participation)
        for dg, k in zip(out["equilibrium"]["dgs"], self.counts, strict=True):
            dg["count"] = int(k)
        out["equilibrium"]["units"] = int(self.counts.sum())
        out["notes"] = list(self.notes)
        return out
