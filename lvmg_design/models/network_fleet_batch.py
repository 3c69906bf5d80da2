"""``study`` of a class fleet in the network models at class cost (:mod:`lvmg_design.models.network_fleet`).

:class:`ClassNetworkBatch` is :class:`lvmg_design.models.network_batch.NetworkBatch` on the class network
(one unit per class: coupling ``Z/k``, droops ``m/k``, ``n/k``; the model's count-weighted reactance
frequency): the compiled power flow and DAE Jacobians have C units instead of N. A study varies a class as
one field (its units stay identical), so every sample is again a class fleet, and its eigenvalues are the
coupled class network's plus each class's differential block (one unit against its fixed node voltage,
:meth:`NetworkFleetModel.differential_blocks`), exactly those of the expanded fleet. The damping floor's
modes follow the one rule of :func:`lvmg_design.constraints.damping_modes` over all blocks
(:func:`lvmg_design.constraints.least_damping_ratio_blocks`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..spec import Spec
from .network_batch import NetworkBatch
from .network_fleet import NetworkFleetModel


class ClassNetworkBatch(NetworkBatch):
    """Samples of a class fleet under ``network-static`` | ``network-dynamic``, per class (module docstring)."""

    def __init__(self, spec: Spec, model: str):
        super().__init__(spec, model)
        self.class_counts = self.counts.astype(float)
        self.counts = np.ones_like(self.counts)     # parameter_vector: one entry per class (no repeat)

    def _full_model(self, spec: Spec) -> NetworkFleetModel:
        return NetworkFleetModel(spec, dynamic=self.dynamic)

    def parameter_vector(self, s: int, cls: dict, k: int) -> np.ndarray:
        """:meth:`NetworkBatch.parameter_vector` of the class network (coupling ``R/k``, ``L/k``, droops ``m/k``,
        ``n/k``)."""
        p = super().parameter_vector(s, cls, k).copy()
        C = self.class_counts.size
        p[:4 * C] /= np.tile(self.class_counts, 4)
        return p

    def _blocks(self, net, res: dict[str, Any], p: np.ndarray) -> list[tuple]:
        """The differential block of every class with count > 1 at one sample's class power flow ``res``."""
        from ..constraints import is_droop_state

        pf = {k: res[k] for k in ("v", "i", "E", "phi", "w_e")}
        pf["net"] = _with_parameters(net, p, net.N)
        return [(b.A, np.linalg.eigvals(b.A), np.array([is_droop_state(x) for x in b.states]), b.count)
                for b in self.model.differential_blocks(pf)]

    def evaluate(self, s: int, p: np.ndarray) -> dict[str, Any] | None:
        res = super().evaluate(s, p)
        if res is None:
            return None
        net = self.scenarios[s].net
        blocks = self._blocks(net, res, p)
        return _with_blocks(res, blocks)

    def evaluate_spec(self, spec: Spec, s: int) -> dict[str, Any] | None:
        res = super().evaluate_spec(spec, s)
        if res is None:
            return None
        from ..constraints import is_droop_state

        sm = res["state_matrix"]
        blocks = [(b.A, np.linalg.eigvals(b.A), np.array([is_droop_state(x) for x in b.states]), b.count)
                  for b in sm.differential]
        return _with_blocks(res, blocks)


def _with_parameters(net, p: np.ndarray, C: int):
    """``net`` with the sample's class parameters ``R_c, L_c, m, n`` (the first ``4C`` entries of ``p``)."""
    from dataclasses import replace

    return replace(net, R_c=p[0:C], L_c=p[C:2 * C], m=p[2 * C:3 * C], n=p[3 * C:4 * C])


def _with_blocks(res: dict[str, Any], blocks: list) -> dict[str, Any]:
    """The sample's result with every eigenvalue of the expanded fleet (a class's differential ones ``count − 1``
    times) and the blocks ``(A, λ, droop)`` for the damping rule."""
    coupled = (res["A_r"], res["lam"], res["droop"])
    out = dict(res)
    out["lam"] = np.concatenate([res["lam"], *[np.tile(b[1], b[3] - 1) for b in blocks]])
    out["blocks"] = [coupled, *[b[:3] for b in blocks]]
    return out
