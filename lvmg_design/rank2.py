"""The rank-2 structure of the fleet state matrix: ``A = blkdiag(D_c) + U·G·β·K`` (a leaf module).

:func:`lvmg_design.aggregate.rank_two` builds it from an equilibrium ((24)-(30), per class);
:mod:`lvmg_design.secular` (eigenvalues) and :mod:`lvmg_design.aggregate` (eigenvectors,
participation) use it. Nothing here depends on a model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RankTwo:
    """``A = blkdiag(D_c) + U·G·β·K`` of (24)-(30), per class ``c`` (leading batch axes allowed).

    Attributes
    ----------
    D
        ``(..., C, 3, 3)`` local blocks, states ``(ΔE, Δφ, Δω)`` of one unit, load bus frozen.
    U
        ``(..., C, 3, 2)`` how ``(ΔV_L, Δφ_L)`` drive one unit.
    G
        ``(..., 2, 2)`` ``α⁻¹`` of (26)-(27), count-weighted sums.
    B
        ``(..., C, 2, 3)`` ``β`` of (28) for one unit.
    counts
        ``(C,)`` units per class (``K``).
    """

    D: np.ndarray
    U: np.ndarray
    G: np.ndarray
    B: np.ndarray
    counts: np.ndarray

    @property
    def C(self) -> int:
        return self.D.shape[-3]

    def dense(self) -> np.ndarray:
        """The class-level state matrix in the order of (29): ``[ΔE_1..C, Δφ_1..C, Δω_1..C]``."""
        C = self.C
        batch = self.D.shape[:-3]
        A = np.zeros((*batch, 3 * C, 3 * C))
        idx = np.arange(C)[:, None] + C * np.arange(3)[None, :]          # (C, 3) state indices
        A[..., idx[:, :, None], idx[:, None, :]] = self.D
        U = np.swapaxes(self.U, -3, -2).reshape(*batch, 3 * C, 2)        # rows in (29) order
        BK = (self.B * self.counts[:, None, None])
        BK = np.moveaxis(BK, -3, -1).reshape(*batch, 2, 3 * C)           # columns in (29) order
        return A + U @ (self.G @ BK)

    def differential_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of every ``D_c`` ``(..., C, 3)``: the differential modes of class ``c``."""
        return np.linalg.eigvals(self.D)


# -- the resolvent of the local blocks ---------------------------------------------------------


def resolvent_entries(lam: np.ndarray, rt: RankTwo) -> tuple[tuple[np.ndarray, ...], ...]:
    """Entries ``r[i][j]`` (each ``(M, C)``) of ``(λ − D_c)⁻¹`` for every point and class.

    The adjugate of the pattern ``λ − D = [[p, −b, 0], [0, λ, −1], [−c, −d, s]]``
    (``p = λ − D_EE``, ``s = λ + w_f``) over its determinant: O(1) per unit and point.
    """
    D = rt.D
    a, b, c, d, w = D[:, 0, 0], D[:, 0, 1], D[:, 2, 0], D[:, 2, 1], -D[:, 2, 2]
    lam = np.asarray(lam, dtype=complex)[:, None]
    p, s = lam - a, lam + w
    ls = lam * s - d
    inv = 1.0 / (p * ls - b * c)
    return ((ls * inv, b * s * inv, b * inv),
            (c * inv, p * s * inv, p * inv),
            (lam * c * inv, (p * d + b * c) * inv, p * lam * inv))


def resolvent_products(lam: np.ndarray, rt: RankTwo) -> tuple[np.ndarray, np.ndarray]:
    """``(λ − D_c)⁻¹·U_c`` and ``β_c·(λ − D_c)⁻¹`` for every point and class.

    ``lam`` has shape ``(M,)``; the results ``(M, C, 3, 2)`` and ``(M, C, 2, 3)``.
    """
    r = resolvent_entries(lam, rt)
    R = np.stack([np.stack(row, -1) for row in r], -2)
    return R @ rt.U, rt.B @ R
