"""One evaluator of designs: (spec, parametrisation, model, equilibrium method) with cached margins.

Every stage of the engine asks the same three questions of a vector ``x`` of design variables: how
far is ``par.apply(spec, x)`` from the constraints (:meth:`Evaluator.margin`), which constraint is the
worst and where (:meth:`Evaluator.worst`), and does the independent verification pass
(:meth:`Evaluator.verify`)? An :class:`Evaluator` answers them, each value computed once per ``x``.

The protocol is small so that a formulation with its own numerics can supply another implementation
(the modal formulation of :mod:`lvmg_design.design.modal` at fleet scale: its margins come from its own
sparse eigen-solver);
:class:`SpecEvaluator` is the default, on the exact margins of :func:`lvmg_design.certify.worst_constraint`
(the one worst-margin definition; ``-inf`` where no operating point exists) and the verification of
:func:`lvmg_design.certify.verify`.

Usage (the continuation of :mod:`.continuation`, the polish of :mod:`.polish`, the robust search)::

    ev = SpecEvaluator.resolve(spec, par, "network-dynamic", "auto", sdp=True)
    ev.margin(x)            # float, >= 0 feasible, -inf without an operating point
    ev.worst(x)             # certify.Worst: margin, field, scenario, reached
    ev.verify(x)            # certify.Verification (.passed), bracket= for one-parameter answers
    ev.feasible(x)          # margin >= 0
    ev.along(x)             # v -> margin(x·v): the margin along the design's ray (for search.boundary)
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from ..certify import Verification, Worst, verify, worst_constraint


class Evaluator(Protocol):
    """What the engine asks of a design ``x`` (see the module docstring)."""

    spec: Any
    par: Any
    model: str
    method: str | None

    def spec_at(self, x) -> Any:
        """The designed spec ``par.apply(spec, x)``."""

    def margin(self, x) -> float:
        """Smallest relative constraint margin (``≥ 0`` feasible, ``-inf``: no operating point)."""

    def worst(self, x) -> Worst:
        """The worst constraint (margin, spec field, scenario, value reached)."""

    def verify(self, x, bracket=None) -> Verification:
        """The independent verification (exact eigenvalues, certificates)."""


def _key(x) -> bytes:
    return np.ascontiguousarray(np.asarray(x, float).ravel()).tobytes()


class SpecEvaluator:
    """The default :class:`Evaluator`: the exact margins and the verification of :mod:`lvmg_design.certify`.

    Parameters
    ----------
    spec
        The spec the design variables are applied to.
    par
        The :class:`lvmg_design.design.nlp.Parametrisation` (``apply``, bounds).
    model
        The model name the margins are computed in.
    method
        The equilibrium method, already resolved (:meth:`resolve` decides ``auto`` once).
    sdp
        Also run the SDP certificate in :meth:`verify`.
    """

    def __init__(self, spec, par, model: str, method: str | None, sdp: bool = True):
        self.spec, self.par, self.model, self.method, self.sdp = spec, par, model, method, sdp
        self._worst: dict[bytes, Worst] = {}
        self._verified: dict[bytes, Verification] = {}

    @classmethod
    def resolve(cls, spec, par, model: str, equilibrium: str | None, sdp: bool = True) -> SpecEvaluator:
        """The evaluator of ``model`` with ``auto`` equilibrium decided once for the design
        (:func:`lvmg_design.design.parametrisation.resolve_equilibrium`)."""
        from .parametrisation import resolve_equilibrium

        return cls(spec, par, model, resolve_equilibrium(spec, model, equilibrium), sdp)

    def spec_at(self, x):
        return self.par.apply(self.spec, np.asarray(x, float))

    def worst(self, x) -> Worst:
        k = _key(x)
        if k not in self._worst:
            self._worst[k] = worst_constraint(self.spec_at(x), self.model, self.method)
        return self._worst[k]

    def margin(self, x) -> float:
        return self.worst(x).margin

    def feasible(self, x) -> bool:
        return self.margin(x) >= 0

    def verify(self, x, bracket=None) -> Verification:
        if bracket is not None:                  # an answer compared with its bracket: not cached
            return verify(self.spec_at(x), self.model, self.method, sdp=self.sdp, bracket=bracket)
        k = _key(x)
        if k not in self._verified:
            self._verified[k] = verify(self.spec_at(x), self.model, self.method, sdp=self.sdp)
        return self._verified[k]

    def clipped(self, x) -> np.ndarray:
        """``x`` clipped to the bounds of the parametrisation."""
        return np.clip(np.asarray(x, float), self.par.lbx, self.par.ubx)

    def along(self, x):
        """The margin along the ray of ``x``: ``v -> margin(clip(x·v))`` (for :func:`.search.boundary`)."""
        x = np.asarray(x, float)
        return lambda v: self.margin(self.clipped(x * v))

    def scalar(self):
        """The margin of a one-parameter design: ``v -> margin([v])``."""
        return lambda v: self.margin(np.array([v]))


class MeasuredEvaluator(SpecEvaluator):
    """A :class:`SpecEvaluator` whose margins come from another implementation of the same measure.

    The modal formulation (:mod:`lvmg_design.design.modal`, issue 19) keeps its power flow and
    linearisation of every point it visits; its :meth:`~lvmg_design.design.modal.ModalEvaluator.worst` is
    the measure of :func:`lvmg_design.certify.worst_constraint` on them (the same dense modal analysis and
    accuracy check, tested to agree with ``analyze``). The driver's evidence (1 % single-DG steps, the
    common-scale comparison, the polish) then costs a warm-started Newton step per point instead of a
    fresh build of the model. The verification stays the independent one of :class:`SpecEvaluator`.

    Parameters
    ----------
    base
        The evaluator whose spec, parametrisation, model, method and verification are used.
    margin
        ``margin(x)``: the smallest relative margin (None or ``-inf``: no operating point).
    worst
        ``worst(x) -> (margin, field, scenario, reached)``, or None (then :meth:`worst` is ``base``'s).
    """

    def __init__(self, base: SpecEvaluator, margin, worst=None):
        super().__init__(base.spec, base.par, base.model, base.method, base.sdp)
        self._margin_of, self._worst_of = margin, worst
        self._verified = base._verified          # the same verification: what base verified is not repeated

    def margin(self, x) -> float:
        m = self._margin_of(np.asarray(x, float))
        return -np.inf if m is None else float(m)

    def worst(self, x) -> Worst:
        if self._worst_of is None:
            return super().worst(x)
        w = self._worst_of(np.asarray(x, float))
        m, fld, scen, reached = w
        return Worst(margin=float(m), field=fld, scenario=scen or "?", reached=reached,
                     undecided=bool(getattr(w, "undecided", False)))
