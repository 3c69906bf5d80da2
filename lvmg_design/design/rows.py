"""The one row type of the per-mode eigenvalue formulations (``spectral`` and ``ssa``, issue 20).

Pure data (no imports of the package): :mod:`.spectral`, :mod:`.ssa` and :mod:`lvmg_design.design.formulation` share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import replace as dc_replace


@dataclass(frozen=True)
class Row:
    """One eigenvalue constraint ``Re(w·λ) + shift ≤ 0`` of a scenario (``w = 1``: the decay floor).

    ``spectral`` applies it to each mode (the ``⌈n/2⌉`` largest values), ``ssa`` to the smoothed abscissa
    of the slow block. ``droop_mask``: per reduced state, whether it is a droop state; a damping row then
    covers only the droop modes (``constraints.damping_modes: droop``, :func:`lvmg_design.constraints.damping_modes`);
    None: every mode.
    """

    label: str
    w: complex
    shift: float
    droop_mask: tuple[bool, ...] | None = None


def scenario_rows(label: str, sigma_n: float, zeta: float, with_decay: bool) -> list[Row]:
    """The rows of one scenario: decay (shift ``σ_min/s``) and/or damping sector (rotation ``√(1−ζ²) + jζ``)."""
    rows = []
    if with_decay:
        rows.append(Row(f"constraints.min_decay_rate in scenario {label!r}", 1.0 + 0j, sigma_n))
    if zeta > 0:
        rows.append(Row(f"constraints.min_damping_ratio in scenario {label!r}",
                        complex(math.sqrt(1.0 - zeta**2), zeta), 0.0))
    return rows


def masked(rows: list, mask: tuple[bool, ...] | None) -> list:
    """The damping rows (complex rotation) restricted to the droop modes of ``mask`` (None: unchanged)."""
    if mask is None:
        return rows
    return [dc_replace(r, droop_mask=mask) if r.w.imag > 0 else r for r in rows]
