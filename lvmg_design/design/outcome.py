"""The status of a design, decided in one place from typed evidence (issue 20, item 1).

Every design command (``min-Z``, ``max-droop``, their robust variants, ``tradeoff`` per point) reads
its status from :func:`decide_status`; the places that gather evidence (the continuation of
:mod:`.problems`, the comparisons with the one-parameter answers, the robust search of
:mod:`.robust`, the cross-fidelity re-check of :mod:`.crosscheck`, the command line on a solver
failure) build an :class:`Evidence` record and never write a status string themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Status(StrEnum):
    """Design status (CONTRACT: ``status`` of ``min-Z`` / ``max-droop``); the value is the JSON string."""

    SOLVED = "solved"
    FEASIBLE = "feasible"
    OPTIMISTIC = "optimistic"
    NOT_ROBUST = "not-robust"
    INFEASIBLE = "infeasible"
    FAILED = "failed"

    @property
    def ok(self) -> bool:
        """A design that meets the constraints in the verification model (exit 0)."""
        return self in (Status.SOLVED, Status.FEASIBLE)

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1


@dataclass(frozen=True)
class Evidence:
    """What is known about the returned design, as the status rule needs it.

    Attributes
    ----------
    verified
        The design meets the constraints in the verification model (exact eigenvalues and the
        Lyapunov certificate of every scenario).
    optimal
        The solver's own answer, proven a local optimum: IPOPT converged, or the boundary of a
        one-parameter problem bracketed (False for a start, a stopped iterate, a replacement).
    optimality_holds
        A 1 % step of each varied DG toward a better objective breaks a constraint.
    lower_only
        Not verified, but a stage in a lower-fidelity model met the constraints.
    rejected_by
        A more faithful model whose cross-fidelity re-check rejects the verified design (issue 25).
    robust
        ``design.robust``: every point of the tolerances box met (None: not asked).
    error
        No design at all: the solver failed or no operating point exists (a raised error).
    """

    verified: bool = False
    optimal: bool = False
    optimality_holds: bool = False
    lower_only: bool = False
    rejected_by: str | None = None
    robust: bool | None = None
    error: bool = False


def decide_status(ev: Evidence) -> Status:
    """The one status rule (docs/engine.md, "Statuses").

    - ``failed``: no design (an error before one existed);
    - ``infeasible``: nothing verified, and no lower-fidelity stage met the constraints either;
    - ``optimistic``: meets the constraints only in a less faithful model (a lower-fidelity stage,
      or the verification model while a more faithful re-check rejects it);
    - ``not-robust``: verified at the nominal point, a point of the tolerances box violated;
    - ``solved``: verified, optimal, and the 1 % steps break a constraint;
    - ``feasible``: verified, not proven optimal.
    """
    if ev.error:
        return Status.FAILED
    if not ev.verified:
        return Status.OPTIMISTIC if ev.lower_only else Status.INFEASIBLE
    if ev.robust is False:
        return Status.NOT_ROBUST
    if ev.rejected_by is not None:
        return Status.OPTIMISTIC
    return Status.SOLVED if ev.optimal and ev.optimality_holds else Status.FEASIBLE
