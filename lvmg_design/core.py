"""Shared types at the bottom of the package: the operating point and the ``Model`` protocol.

Every fidelity (:mod:`lvmg_design.models.simplified`, :mod:`lvmg_design.models.network`, the
class fleet :class:`lvmg_design.models.fleet.FleetModel`) implements :class:`Model`, and every
command (``analyze``, ``check``, ``sweep``, ``study``, ``simulate``, the design problems) reaches
a model only through :func:`lvmg_design.models.build_model` and this interface::

    op  = model.operating_point(scenario)      # OperatingPoint (typed equilibrium, scalar w_e)
    sm  = model.linearise(op)                  # StateMatrix (A, A_r: structural zero removed, A5)
    res = model.modal(sm, participation)       # ModalResult (eigenvalues, modes, multiplicities)
    sl  = model.symbolic(scenario, params)     # SymbolicLinearisation (CasADi, for the design NLP)
    nl  = model.nonlinear(scenario)            # NonlinearModel (CasADi ODE, for simulate)

This module imports nothing of the package at run time (the annotations are strings), so any
module may import it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # annotations only: no run-time dependency
    from .dynamics import NonlinearModel
    from .linear import StateMatrix, SymbolicLinearisation
    from .modal import ModalResult
    from .spec import Scenario, Spec


@dataclass(frozen=True)
class OperatingPoint:
    """Equilibrium of one scenario (immutable, the same record for every model).

    Attributes
    ----------
    scenario
        Name of the scenario.
    method
        ``"analytic"`` (15)-(20), ``"exact"`` (A4) or ``"power-flow"`` (network models).
    names
        One entry per unit (per class on the fleet path).
    w_e
        Common angular frequency, rad/s (a scalar for every model).
    V_L
        Load-bus voltage, V.
    P, Q, E, E_droop, delta
        Per unit: W, var, V (used in the linearisation), V (``E_s − n·Q``; equals ``E`` for the
        exact equilibrium), rad.
    P_L, Q_L
        Total load power, W and var.
    residual
        Norm of the equilibrium residual where a solver computed one.
    warnings
        What the equilibrium policy did (e.g. the ``auto`` fallback to exact).
    extra
        Model-specific additions to the JSON equilibrium (network nodes, losses, shunts).
    """

    scenario: str
    method: str
    names: tuple[str, ...]
    w_e: float
    V_L: float
    P: np.ndarray
    Q: np.ndarray
    E: np.ndarray
    E_droop: np.ndarray
    delta: np.ndarray
    P_L: float
    Q_L: float
    residual: float | None = None
    warnings: tuple[str, ...] = ()
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # read-only per-unit arrays: an operating point is shared by results and never changed
        for name in ("P", "Q", "E", "E_droop", "delta"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray) and value.flags.writeable:
                value = value.copy()
                value.flags.writeable = False
                object.__setattr__(self, name, value)


#: the typed equilibrium record (one name for both uses)
Equilibrium = OperatingPoint


@runtime_checkable
class Model(Protocol):
    """What every model of the microgrid offers (see the module docstring).

    Attributes
    ----------
    name
        The fidelity (``simplified``, ``network-static``, ``network-dynamic``); the JSON ``model``.
    spec
        The spec the model was built from.
    """

    name: str
    spec: Spec

    def operating_point(self, scenario: Scenario) -> OperatingPoint:
        """Equilibrium of ``scenario``; raises ``InfeasibleOperatingPoint`` where none exists.

        Parameters
        ----------
        scenario
            A scenario of the model's spec (name and load scale).
        """
        ...

    def linearise(self, op: OperatingPoint) -> StateMatrix:
        """State matrix at ``op`` (full ``A`` and the reduced ``A_r``).

        Parameters
        ----------
        op
            An operating point of this model.
        """
        ...

    def modal(self, sm: StateMatrix, participation: bool = True) -> ModalResult:
        """Eigenvalues, modes (with multiplicities) and critical mode of ``sm``.

        Parameters
        ----------
        sm
            A state matrix of this model.
        participation
            Compute participation factors.
        """
        ...

    def symbolic(self, scenario: Scenario, params: dict[str, Any]) -> SymbolicLinearisation:
        """Reduced state matrix of ``scenario`` as a CasADi expression of ``params``.

        Parameters
        ----------
        scenario
            A scenario of the model's spec.
        params
            ``"Z"``, ``"theta"``, ``"m"``, ``"n"``: CasADi expressions per unit; a key left out
            keeps the spec's value.
        """
        ...

    def nonlinear(self, scenario: Scenario) -> NonlinearModel:
        """The nonlinear ODE of ``scenario`` for time-domain simulation.

        Parameters
        ----------
        scenario
            The scenario whose equilibrium the simulation starts from.
        """
        ...


class Result:
    """What every result of a command offers (mixed into the result dataclasses).

    ``to_dict()`` (the JSON of ``--json``), ``tables()`` (report sheets: name -> DataFrame, units
    in the headers), ``to_frame()`` (the main table), a short ``repr`` (a few fields, never the
    arrays) and ``str`` (the text the CLI prints, where the result defines ``text()``).
    Subclasses set :attr:`main_table` and :meth:`brief`; they are dataclasses with
    ``repr=False`` so that this ``__repr__`` applies.
    """

    #: the sheet of ``tables()`` that ``to_frame()`` returns (default: the first)
    main_table: str = ""

    def brief(self) -> dict[str, Any]:
        """The few fields the ``repr`` shows."""
        return {}

    def to_frame(self):
        """The main table of :meth:`tables` as a pandas DataFrame."""
        tables = self.tables()  # type: ignore[attr-defined]
        return tables[self.main_table] if self.main_table in tables else next(iter(tables.values()))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(" + ", ".join(f"{k}={v!r}" for k, v in self.brief().items()) + ")"

    def __str__(self) -> str:
        text = getattr(self, "text", None)
        return text() if callable(text) else repr(self)
