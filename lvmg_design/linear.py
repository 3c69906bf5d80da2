"""State matrices and the removal of the structural zero (METHOD.md A5).

Shifting every angle by the same constant changes nothing, so ``A·v = 0`` for
a null vector ``v`` known by construction (ones on the angle states of the
simplified model; for network models the currents rotate too). The reduced
model takes angles relative to a reference state ``k`` (``v_k ≠ 0``):

``x = D·z + v·s`` with ``s = x_k / v_k`` and ``z = C·x``, where ``D`` is the
identity without column ``k`` and ``C = (I − v·e_kᵀ/v_k)`` without row ``k``.
Because ``A·v = 0``, ``dz/dt = C·A·D·z``: the reduced matrix ``A_r = C·A·D``
has exactly the eigenvalues of ``A`` minus one zero, identified by
construction rather than by a threshold on the full spectrum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .ops import NP


def reduction_matrices(v: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(C, D)`` of the reduction above for null vector ``v`` and reference state ``k``."""
    n = v.size
    keep = [i for i in range(n) if i != k]
    C = (np.eye(n) - np.outer(v, np.eye(n)[k]) / v[k])[keep, :]
    D = np.eye(n)[:, keep]
    return C, D


def reduce(A, v, k: int, xp=NP):
    """Reduced state matrix ``A_r = C·A·D``: the one implementation of the reduction (A5).

    The cheap form of ``C·A·D``: drop column ``k``, subtract ``v·(row k)/v_k``, drop row ``k``.

    Parameters
    ----------
    A
        State matrix: a numpy array, a stack of them ``(..., n, n)`` (the batched Monte Carlo),
        or a CasADi expression (``xp`` = :data:`lvmg_design.ops.CA`).
    v
        Null vector (``A·v = 0``): numbers, or a CasADi column (the network models' currents
        rotate with the angles, so their null vector depends on the equilibrium).
    k
        Reference state removed (``v_k ≠ 0``).
    xp
        Back-end of ``A``.
    """
    if xp is NP:
        A = np.asarray(A, dtype=float)
        v = np.asarray(v, dtype=float)
        keep = np.array([i for i in range(v.size) if i != k])
        AD = A[..., :, keep]
        out = AD - v[:, None] * AD[..., k:k + 1, :] / v[k]
        return out[..., keep, :]
    import casadi as ca

    n = A.shape[0]
    keep = [i for i in range(n) if i != k]
    vc = v if isinstance(v, ca.SX | ca.MX | ca.DM) else ca.DM(np.asarray(v, dtype=float))
    AD = A[:, keep]
    return (AD - ca.mtimes(vc, AD[k, :]) / vc[k])[keep, :]


@dataclass(frozen=True)
class StateMatrix:
    """A linearised model: full ``A`` (structural zero included) and the reduced ``A_r``.

    Attributes
    ----------
    A
        Full state matrix, states named by ``states``.
    A_r
        Reduced state matrix (``len(states) − 1`` states, named by
        ``reduced_states``); every stability or damping statement uses it.
    null_vector, ref
        ``A·null_vector = 0``; ``ref`` is the index of the reference state removed.
    """

    A: np.ndarray
    A_r: np.ndarray
    states: tuple[str, ...]
    reduced_states: tuple[str, ...]
    null_vector: np.ndarray
    ref: int

    @classmethod
    def with_structural_zero(cls, A, states, v: np.ndarray, ref: int) -> StateMatrix:
        A = np.asarray(A, dtype=float)
        A_r = reduce(A, v, ref)
        names = tuple(states)
        reduced = tuple(s for i, s in enumerate(names) if i != ref)
        return cls(A=A, A_r=A_r, states=names, reduced_states=reduced, null_vector=v, ref=ref)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def lift(self, right: np.ndarray, left: np.ndarray, lam: complex) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvectors of the full ``A`` from those of ``A_r`` (for λ ≠ 0).

        Right: ``r = D·z + v·s`` with ``λ·s = e_kᵀ·A·D·z / v_k``. Left:
        ``y = u·C`` (``y·v = 0``). Used for participation factors in the
        full state set.
        """
        r, y = self.lift_many(np.asarray(right)[:, None], np.asarray(left)[:, None], np.array([lam]))
        return r[:, 0], y[:, 0]

    def lift_many(self, right: np.ndarray, left: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lift` of many eigenvectors at once (columns of ``right``, ``left``), O(n) each.

        ``D·z`` is ``z`` with a zero inserted at ``ref``; ``u·C`` is ``u`` at the kept positions
        and ``−Σ u_i·v_i / v_k`` at ``ref`` (``C = (I − v·e_kᵀ/v_k)`` without row ``k``), so no
        ``n × n`` matrix is formed.
        """
        v, k = self.null_vector, self.ref
        keep = np.array([i for i in range(v.size) if i != k])
        s = (self.A[k, keep] / v[k]) @ right / lam                       # (m,)
        r = np.zeros((v.size, right.shape[1]), dtype=complex)
        r[keep] = right
        r += np.outer(v, s)
        y = np.zeros((v.size, left.shape[1]), dtype=complex)
        y[keep] = left
        y[k] = -(v[keep] @ left) / v[k]
        return r, y


@dataclass(frozen=True)
class SymbolicLinearisation:
    """A model's reduced state matrix as a CasADi expression, for the design NLP.

    The equilibrium is part of the expression: ``unknowns`` ``u`` (empty when
    the equilibrium is in closed form) satisfy ``residual(u, params) = 0``,
    and ``A_r`` is the reduced state matrix (structural zero removed, see
    :func:`reduce`) as an expression of ``(u, params)``, where ``params`` are
    the CasADi expressions the caller passed for ``Z``, ``theta``, ``m``, ``n``.

    Attributes
    ----------
    unknowns
        Equilibrium unknowns ``u`` (``ca.SX``, ``0×1`` for a closed form).
    residual
        ``g(u, params) = 0``, same length as ``u``.
    guess
        Numeric start for ``u`` at the spec's own parameters.
    A_r
        Reduced state matrix, expression of ``(u, params)``.
    inequalities
        ``h(u, params) ≥ 0`` (e.g. ``1 − acos_arg²`` of (17)); may be ``0×1``.
    outputs
        ``"w_e"`` (scalar, rad/s), ``"E"`` (droop voltage per unit, V), ``"P"`` (W), ``"Q"`` (var).
    method
        Equilibrium used (``"analytic"`` | ``"exact"``; empty if the model does not say).
    inequality_names
        One label per entry of ``inequalities`` (for infeasibility reasons).
    """

    unknowns: Any
    residual: Any
    guess: np.ndarray
    A_r: Any
    inequalities: Any
    outputs: dict
    method: str = ""
    inequality_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class ClassLinearisation(SymbolicLinearisation):
    """:class:`SymbolicLinearisation` of a class model (``count > 1``) plus the differential blocks.

    ``differential``: ``[(class name, D_c expression)]`` for every class with ``count > 1`` (the
    modes of one unit against the others of its class, multiplicity ``count − 1``);
    ``differential_states``: the state names of each block where they are not all droop states (the
    network models' blocks, :mod:`lvmg_design.models.network_fleet`, carry the coupling current).
    Built by :meth:`lvmg_design.models.fleet.FleetModel.symbolic` and
    :meth:`lvmg_design.models.network_fleet.NetworkFleetModel.symbolic`.
    """

    differential: tuple = ()
    differential_states: tuple = ()
