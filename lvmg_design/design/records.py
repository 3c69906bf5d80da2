"""Typed records of the design engine: a solve (the CONTRACT ``solver`` block), its subproblems, the polishes.

The engine fills these records as it works (:mod:`.stages`, :mod:`.continuation`, :mod:`.polish`);
the JSON and the text are rendered from them (:meth:`SolveRecord.to_dict`, :meth:`PolishSummary.to_dict`)
with the CONTRACT's key names. A field left ``None`` is not written (the JSON of a bracketing has no
``iterations`` of IPOPT's, say), except the fields a record names in ``always`` (written even when None).
The stage itself is :class:`lvmg_design.design.stages.Stage`, the optimality evidence
:class:`lvmg_design.design.evidence.Optimality`.

A formulation that solves a sequence of subproblems (the spectral rows at smoothing ``t = 0``, the ``ssa``
continuation in ``ε``) records each one as a :class:`StageStatus`; the CONTRACT string of
``solver.return_status`` (``t=0: Solve_Succeeded``, ``eps=0.1: Solve_Succeeded (9 it); ...``) is rendered
from them by :func:`stages_status`, here only. A reason or warning that names such a status is a
:class:`Message`: the JSON's string, which keeps its parts typed so that :mod:`lvmg_design.text` folds the
statuses without reading them back out of the string.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

#: the label of each kind of subproblem in the CONTRACT strings (``t=0: ...``, ``eps=0.01: ...``)
STAGE_LABELS = {"smoothing": "t", "epsilon": "eps"}


@dataclass(frozen=True)
class StageStatus:
    """How one subproblem of a formulation's continuation ended.

    Attributes
    ----------
    kind
        ``smoothing`` (the spectral rows, :func:`lvmg_design.design.spectral.solve_stages`: one stage at
        smoothing ``t = 0``) or ``epsilon`` (the ``ssa`` continuation in ``ε_rel``,
        :func:`lvmg_design.design.ssa_stages.solve`), :data:`STAGE_LABELS`.
    value
        The stage's ``t`` or ``ε_rel``.
    return_status
        IPOPT's return status, or ``wall time`` (the budget ran out before the stage started).
    iterations
        IPOPT's iterations in the stage, where the label carries them (the ``ε`` stages; None: not written).
    """

    kind: str
    value: float
    return_status: str
    iterations: int | None = None

    def label(self) -> str:
        """The stage in the CONTRACT string: ``t=0: Solve_Succeeded``, ``eps=0.01: Solve_Succeeded (12 it)``."""
        it = "" if self.iterations is None else f" ({self.iterations} it)"
        return f"{STAGE_LABELS[self.kind]}={self.value:g}: {self.return_status}{it}"


def stages_status(stages: Sequence[StageStatus]) -> str:
    """The CONTRACT ``return_status`` of a sequence of subproblems: the stages' labels joined by ``"; "``."""
    return "; ".join(s.label() for s in stages)


class Message(str):
    """A status, reason or warning as the JSON writes it, with its parts kept typed for the text.

    ``Message(*parts)``: each part is a plain string, a :class:`Message` or a tuple of :class:`StageStatus`
    (written as :func:`stages_status`; anything else as ``str()`` of it, as an f-string would). The string
    itself is the parts joined, the CONTRACT text, so a ``Message`` is a ``str`` wherever one is read (JSON,
    ``in``, comparisons); :mod:`lvmg_design.text` walks ``parts`` and folds the stages. A string operation
    on a ``Message`` (an f-string, ``+``) gives a plain ``str`` of the same content: compose with
    ``Message(...)`` and :meth:`joined` instead.
    """

    parts: tuple

    def __new__(cls, *parts):
        self = super().__new__(cls, "".join(_raw(p) for p in parts))
        self.parts = parts
        return self

    @classmethod
    def joined(cls, sep: str, items) -> Message:
        """``sep.join(items)`` keeping the items' parts."""
        parts: list = []
        for k, item in enumerate(items):
            parts += [sep, item] if k else [item]
        return cls(*parts)


def _raw(part) -> str:
    """A part of a :class:`Message` as the JSON writes it."""
    if isinstance(part, str):
        return part
    return stages_status(part) if isinstance(part, tuple) else str(part)


def status_message(record) -> Message:
    """The ``return_status`` of a solve (a :class:`SolveRecord`, an :class:`lvmg_design.design.formulation.NlpOutcome`)
    as a :class:`Message`: its subproblems where it has them, else its status as it is."""
    stages = tuple(getattr(record, "subproblems", ()) or ())
    return Message(stages) if stages else Message(str(record.return_status))


@dataclass
class PolishSummary:
    """What the exact-boundary polish of :mod:`.polish` did (the JSON ``solver.polish``).

    Attributes
    ----------
    evaluations, seconds
        Exact margin evaluations and the wall time of the polish.
    ray_factor
        The factor of the first move (every variable together along the ray).
    groups_moved, groups_visited
        DG groups moved alone, and visited, over every sweep.
    budget_exhausted
        The time budget ran out before every group was visited.
    start_margin
        The smallest relative margin at the start.
    note
        Why nothing was polished (an infeasible start); None otherwise.
    sweeps, final_margin, coordinate_change
        Coordinate sweeps made, the margin at the end, the largest ``|ln(x/x_ray)|`` of the coordinate moves
        (None where a variable is not positive); not written where nothing was polished.
    objective_before, objective_after, accepted, retreat
        Set by the caller (:func:`lvmg_design.design.stages.polish_stage`): the objective before and after,
        whether the polished design replaced the answer, and the retreat step that verified it.
    """

    evaluations: int = 0
    seconds: float = 0.0
    ray_factor: float = 1.0
    groups_moved: int = 0
    groups_visited: int = 0
    budget_exhausted: bool = False
    start_margin: float = 0.0
    note: str | None = None
    sweeps: int | None = None
    final_margin: float | None = None
    coordinate_change: float | None = None
    objective_before: float | None = None
    objective_after: float | None = None
    accepted: bool | None = None
    retreat: float | None = None

    def to_dict(self) -> dict:
        out = {"evaluations": self.evaluations, "seconds": self.seconds, "ray_factor": self.ray_factor,
               "groups_moved": self.groups_moved, "groups_visited": self.groups_visited,
               "budget_exhausted": self.budget_exhausted, "start_margin": self.start_margin}
        if self.note is not None:
            out["note"] = self.note
        if self.sweeps is not None:
            out.update(sweeps=self.sweeps, final_margin=self.final_margin, coordinate_change=self.coordinate_change)
        if self.objective_before is not None:
            out.update(objective_before=self.objective_before, objective_after=self.objective_after,
                       accepted=self.accepted)
        if self.retreat is not None:
            out["retreat"] = self.retreat
        return out


@dataclass
class CoordinateSummary:
    """What the per-DG polish of the driver did (:func:`lvmg_design.design.stages.coordinate_stage`, the JSON
    ``solver.coordinate_polish``).

    Attributes
    ----------
    rounds
        Rounds made (each: the DGs whose 1 % step still met the constraints moved alone onto their boundaries,
        verified, the evidence again).
    moved
        The DG groups moved, in order (a group moved in two rounds is named twice).
    evaluations, seconds
        Margin evaluations of the boundary searches and the wall time (verification and evidence included).
    budget_exhausted
        The time budget ended the rounds.
    objective_before, objective_after
        The objective before the first round and of the design kept.
    retreat
        The largest round-off retreat of the moved DGs' own coordinates that verified a round.
    loose
        The DG groups whose 1 % step still meets the constraints at the end.
    note
        Why a round was not kept (its design did not verify), None otherwise.
    """

    rounds: int = 0
    moved: list = field(default_factory=list)
    evaluations: int = 0
    seconds: float = 0.0
    budget_exhausted: bool = False
    objective_before: float | None = None
    objective_after: float | None = None
    retreat: float = 0.0
    loose: list = field(default_factory=list)
    note: str | None = None

    def to_dict(self) -> dict:
        out = {"rounds": self.rounds, "moved": list(self.moved), "evaluations": self.evaluations,
               "seconds": self.seconds, "budget_exhausted": self.budget_exhausted,
               "objective_before": self.objective_before, "objective_after": self.objective_after,
               "retreat": self.retreat, "loose": list(self.loose)}
        if self.note is not None:
            out["note"] = self.note
        return out


@dataclass
class SolveRecord:
    """How one stage's design was found (the JSON ``solver`` block of the CONTRACT).

    ``name``: ``ipopt`` or ``bracketing`` (None: a design that was not solved for, a start or a move along
    a ray, which has a ``return_status`` only). The other fields are those of the CONTRACT's ``solver``:
    the formulation and its size (``states``, ``variables``, ``constraints``), IPOPT's ``return_status``,
    ``iterations`` and ``seconds`` (``build_seconds``: building the NLP; ``wall_seconds``: the stage with its
    callbacks and the polish), the ``start``, the fallbacks (``first_attempt``: the status before a restart
    from the stopped iterate; ``fallback_from``: the per-mode rows' status before ``ssa``; ``kept_over``: the
    ``ssa`` status a better stopped spectral iterate won over), the round-off ``retreat`` that verified the
    answer (or ``repaired``: the stopped iterate moved along its ray), the ``polish``, the per-DG
    ``coordinate_polish`` of the driver, the ``equilibrium``;
    for a bracketing the ``method``, the ``parameter`` and the margin ``evaluations``.
    """

    return_status: str = ""
    name: str | None = None
    method: str | None = None
    parameter: str | None = None
    formulation: str | None = None
    states: int | None = None
    iterations: int | None = None
    evaluations: int | None = None
    seconds: float | None = None
    build_seconds: float | None = None
    variables: int | None = None
    constraints: int | None = None
    start: str | float | None = None
    feasible_start: bool | None = None
    damping_rule: str | None = None
    first_attempt: str | None = None
    fallback_from: str | None = None
    kept_over: str | None = None
    retreat: float | None = None
    repaired: str | None = None
    polish: PolishSummary | None = None
    coordinate_polish: CoordinateSummary | None = None
    equilibrium: str | None = None
    wall_seconds: float | None = None
    #: fields written even when None (the ``states`` of a class design moved along its ray)
    always: tuple[str, ...] = ()
    #: the subproblems of the solve (``return_status`` is rendered from them, :func:`stages_status`);
    #: not a JSON field of its own
    subproblems: tuple[StageStatus, ...] = ()

    def to_dict(self) -> dict:
        out: dict = {}
        for f in fields(self):
            if f.name in ("always", "subproblems"):
                continue
            v = getattr(self, f.name)
            if v is None and f.name not in self.always:
                continue
            out[f.name] = v.to_dict() if isinstance(v, (PolishSummary, CoordinateSummary)) else v
        if self.subproblems:
            out["return_status"] = status_message(self)       # the same string, its stages typed
        return out
