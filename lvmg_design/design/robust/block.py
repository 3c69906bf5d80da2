"""The ``robust`` block of a design result as typed records (issue 20, item 1).

:class:`RobustBlock` (with :class:`WorstPoint`, :class:`NominalRecord`, :class:`NlpBlock` and
:class:`NlpRun`) carries what the robust search found; ``to_dict()`` renders the JSON block of
CONTRACT (``robust``: ``robust``, ``method``, ``model``, ``ray``, ``design``, ``factor``,
``iterations``, ``history``, ``scenarios``, ``worst``, ``evaluations``, ``seconds``, ``rate``,
``nominal``, ``certificate``, ``certificate_note``, ``tolerances``, ``nlp``, ``objective``,
``cost``). Each record is also a read-only mapping of its rendered fields, so the readers of the
block (``result.robust["worst"]``, the text and the Robust report sheet) see the JSON.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any


class _Rendered(Mapping):
    """Read-only mapping view of ``to_dict()`` (the JSON the record renders to)."""

    def to_dict(self) -> dict[str, Any]:          # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())


@dataclasses.dataclass(eq=False)
class WorstPoint(_Rendered):
    """The worst point of the box found: the factor per toleranced field and its relative margin.

    ``passed`` (the exact verification at that point) and ``note`` (why it could not be verified) are
    rendered only once known.
    """

    factors: dict[str, float]
    margin: float | None
    passed: bool | None = None
    note: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"factors": dict(self.factors), "margin": self.margin}
        if self.passed is not None:
            out["passed"] = self.passed
        if self.note is not None:
            out["note"] = self.note
        return out


@dataclasses.dataclass(eq=False)
class NominalRecord(_Rendered):
    """The nominal design the robust one is compared with (status, objective, its certificate)."""

    status: str
    objective: float | None
    scale: float | None
    certificate: dict | None

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "objective": self.objective, "scale": self.scale,
                "probability": self.certificate["probability"] if self.certificate else None,
                "certificate": self.certificate}


@dataclasses.dataclass(eq=False)
class NlpRun(_Rendered):
    """What the per-DG robust NLP did when it ran (rendered into :class:`NlpBlock`)."""

    status: str                      # converged | stopped | not robust
    formulation: str
    iterations: int
    scenario_count: int
    objective: float | None
    ray_objective: float | None
    objective_meaning: str
    worst_margin: float | None
    scenario_margin: float | None
    evaluations: int
    seconds: float
    loop_seconds: float
    history: list
    return_status: str | None
    certificate: dict | None         # samples, probability, failed

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclasses.dataclass(eq=False)
class NlpBlock(_Rendered):
    """The ``robust.nlp`` block: whether the per-DG robust NLP's answer is taken, and why (not)."""

    accepted: bool = False
    reason: str = ""
    status: str = "not run"
    start: str = "ray"               # ray | nominal
    ray_objective_value: float | None = None
    run: NlpRun | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"accepted": self.accepted, "reason": self.reason, "status": self.status,
                               "start": self.start, "ray_objective_value": self.ray_objective_value}
        if self.run is not None:
            out.update({k: v for k, v in self.run.to_dict().items() if k != "status"})
            out["status"] = self.run.status
        return out


@dataclasses.dataclass(eq=False)
class RobustBlock(_Rendered):
    """The ``robust`` block of a design result (CONTRACT); ``objective`` and ``cost`` once priced."""

    robust: bool
    method: str
    model: str
    ray: str
    design: str                      # nlp | ray
    factor: float | None
    iterations: int
    history: list
    scenarios: list[dict[str, float]]
    worst: WorstPoint
    evaluations: int
    seconds: float
    rate: float | None
    nominal: NominalRecord
    certificate: dict | None
    certificate_note: str
    tolerances: dict
    nlp: NlpBlock | None = None
    objective: float | None = None
    cost: float | None = None
    priced: bool = False             # objective and cost computed (rendered only then)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "robust": self.robust, "method": self.method, "model": self.model, "ray": self.ray,
            "design": self.design, "factor": self.factor, "iterations": self.iterations,
            "history": self.history, "scenarios": self.scenarios, "worst": self.worst.to_dict(),
            "evaluations": self.evaluations, "seconds": self.seconds, "rate": self.rate,
            "nominal": self.nominal.to_dict(), "certificate": self.certificate,
            "certificate_note": self.certificate_note, "tolerances": self.tolerances,
        }
        if self.nlp is not None:
            out["nlp"] = self.nlp.to_dict()
        if self.priced:
            out["objective"] = self.objective
            out["cost"] = self.cost
        return out
