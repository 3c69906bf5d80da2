"""Modal analysis: eigenvalues, damping, frequencies, participation, critical mode.

All statements about stability use the reduced model (structural zero
removed by construction, :mod:`lvmg_design.linear`); the reported eigenvalue
list adds the structural zero back so that users see the 3N eigenvalues of
the full model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .linear import StateMatrix


@dataclass(frozen=True)
class Mode:
    """One eigenvalue with its damping ratio ``ζ = −Re λ/|λ|`` and frequency ``|Im λ|/2π``."""

    eigenvalue: complex
    participation: dict[str, float] = field(default_factory=dict)
    structural: bool = False
    multiplicity: int = 1
    artefact: str | None = None       # e.g. "numerical shunt": a mode of the model's numerics, not physical

    @property
    def re(self) -> float:
        return float(self.eigenvalue.real)

    @property
    def im(self) -> float:
        return float(self.eigenvalue.imag)

    @property
    def damping_ratio(self) -> float:
        return damping_ratio(self.eigenvalue)

    @property
    def frequency_hz(self) -> float:
        return abs(self.im) / (2 * math.pi)

    def dominant(self, k: int = 3) -> list[str]:
        return [s for s, _ in sorted(self.participation.items(), key=lambda kv: -kv[1])[:k]]

    def to_dict(self, participation: bool = True) -> dict:
        out = {"re": self.re, "im": self.im, "damping_ratio": self.damping_ratio,
               "frequency_hz": self.frequency_hz}
        if self.multiplicity != 1:
            out["multiplicity"] = self.multiplicity
        if self.artefact:
            out["artefact"] = self.artefact
        if participation and self.participation:
            out["participation"] = dict(self.participation)
        return out


def damping_ratio(lam):
    """``ζ = −Re λ/|λ|``, the one definition in the package; 0 at ``λ = 0`` (meaningless there).

    Parameters
    ----------
    lam
        An eigenvalue (returns a float) or an array of them (returns an array).
    """
    lam = np.asarray(lam, dtype=complex)
    mag = np.abs(lam)
    zeta = np.where(mag > 0, -lam.real / np.where(mag > 0, mag, 1.0), 0.0)
    return float(zeta) if zeta.ndim == 0 else zeta


@dataclass(frozen=True)
class ModalResult:
    """Eigen-structure of one operating point.

    ``eigenvalues`` are those of the full model (structural zero included and
    flagged); ``modes`` are the non-structural ones, one per conjugate pair
    (``Im λ ≥ 0``); ``critical`` is the rightmost mode of the reduced model.
    """

    eigenvalues: tuple[Mode, ...]
    modes: tuple[Mode, ...]
    critical: Mode
    least_damped: Mode
    states: tuple[str, ...]
    notes: tuple[str, ...] = ()      # how the modes were computed, where a model says more

    @classmethod
    def from_modes(cls, reduced: list[Mode], states: tuple[str, ...], notes: tuple[str, ...] = ()) -> ModalResult:
        """The one selection of the critical and least-damped modes.

        Parameters
        ----------
        reduced
            Every eigenvalue of the reduced model (both members of a conjugate pair).
        states
            Names of the full model's states (participation keys).
        notes
            How the modes were computed.

        Notes
        -----
        ``eigenvalues`` adds the structural zero and sorts by ``(−Re, −Im)``; ``modes`` keeps one
        per conjugate pair (``Im λ ≥ 0``); ``critical`` is the rightmost (ties: the less damped),
        ``least_damped`` the one of smallest ζ (ties: the rightmost).
        """
        structural = Mode(0j, {}, structural=True)
        eigenvalues = tuple(sorted([*reduced, structural], key=lambda m: (-m.re, -m.im)))
        modes = tuple(m for m in reduced if m.im >= 0)
        # artefacts (a numerical shunt's modes, label_shunt_modes) are never the critical or least-damped mode
        physical = tuple(m for m in modes if not m.artefact) or modes
        critical = max(physical, key=lambda m: (m.re, -m.damping_ratio))
        least = min(physical, key=lambda m: (m.damping_ratio, -m.re))
        return cls(eigenvalues=eigenvalues, modes=modes, critical=critical, least_damped=least,
                   states=tuple(states), notes=tuple(notes))

    @property
    def stable(self) -> bool:
        """Every eigenvalue of the reduced model has ``Re λ < 0``."""
        return self.critical.re < 0

    @property
    def spectral_abscissa(self) -> float:
        return self.critical.re

    def to_frame(self):
        """Modes as a DataFrame with units in the headers."""
        import pandas as pd

        rows = [
            {
                "Re λ (1/s)": m.re,
                "Im λ (rad/s)": m.im,
                "damping ratio ζ (-)": m.damping_ratio,
                "frequency (Hz)": m.frequency_hz,
                "multiplicity (-)": m.multiplicity,
                "dominant states": (f"[{m.artefact}: artefact] " if m.artefact else "") + ", ".join(m.dominant()),
            }
            for m in self.modes
        ]
        return pd.DataFrame(rows)

    def participation_frame(self):
        """Participation factors (rows: modes, columns: states)."""
        import pandas as pd

        index = [f"{m.re:.4g}{m.im:+.4g}j" for m in self.modes]
        return pd.DataFrame([m.participation for m in self.modes], index=index,
                            columns=list(self.states)).fillna(0.0)


def analyse(sm: StateMatrix, participation: bool = True) -> ModalResult:
    """Eigenvalues of the reduced model, lifted to the full state set.

    Participation factors ``p_ki = |y_ki·r_ki| / Σ_i |y_ki·r_ki|`` use right
    (``r``) and left (``y``) eigenvectors of the full ``A`` (lifted from
    ``A_r``, see :meth:`StateMatrix.lift_many`), normalised to sum 1 per mode. They are computed
    for the reported modes only (one per conjugate pair, ``Im λ ≥ 0``: the conjugate has the same
    factors), all lifts in one vectorised step.
    """
    import scipy.linalg as sla

    if participation:
        lam, left, right = sla.eig(sm.A_r, left=True, right=True)
    else:
        lam = np.linalg.eigvals(sm.A_r)
    order = np.lexsort((-lam.imag, -lam.real))
    parts: dict[int, dict[str, float]] = {}
    if participation:
        shown = np.array([i for i in order if lam[i].imag >= 0], dtype=int)
        r, y = sm.lift_many(right[:, shown], left[:, shown].conj(), lam[shown])
        w = np.abs(y * r)                                               # (n, modes)
        total = w.sum(axis=0)
        for j, idx in enumerate(shown):
            if total[j] > 0:
                parts[int(idx)] = {s: float(x) for s, x in zip(sm.states, w[:, j] / total[j], strict=True)}
    all_modes = [Mode(complex(lam[idx]), parts.get(int(idx), {})) for idx in order]
    return ModalResult.from_modes(all_modes, sm.states)


#: how many times faster than every other mode a numerical shunt's modes must be to be labelled: the
#: shunt draws DEFAULT_SHUNT_SHARE = 1e-5 of the load power (models/network.py), so its R/L is ~1e5 times
#: that of any load at the same inductance (measured 6e4 on the Pogaku microgrid, 3e5 on the paper's);
#: without such a gap nothing is labelled (and a note says so)
SHUNT_GAP = 1e3


def label_shunt_modes(modal: ModalResult, shunt_nodes: list[str]) -> ModalResult:
    """The modes of the network models' numerical shunts labelled ``artefact: "numerical shunt"``.

    A node where every branch is inductive gets a large shunt resistance ``R_sh`` (METHOD.md B), which
    adds one mode per shunt node (a conjugate pair in the dq frame) at ``Re λ ≈ −R_sh·Σ 1/L`` of the
    branches there (−7e9 1/s on the Pogaku microgrid): a property of the numerics, not of the
    microgrid. They are the ``2·len(shunt_nodes)`` fastest eigenvalues, and are labelled only where
    they sit :data:`SHUNT_GAP` times faster than the next one. Labelled modes stay in the lists
    (their count in ``notes``) and are never the critical or least-damped mode.
    """
    import dataclasses

    k = 2 * len(shunt_nodes)
    if k == 0:
        return modal
    reduced = [m for m in modal.eigenvalues if not m.structural]
    by_re = sorted(range(len(reduced)), key=lambda i: reduced[i].re)
    picked, count = [], 0
    for i in by_re:
        if count >= k:
            break
        picked.append(i)
        count += reduced[i].multiplicity
    rest = [reduced[i].re for i in by_re[len(picked):]]
    slowest_picked = max(reduced[i].re for i in picked)
    nodes = ", ".join(shunt_nodes)
    if count != k or not rest or not slowest_picked < SHUNT_GAP * min(rest[0], -1.0):
        note = (f"the modes of the numerical shunt(s) at {nodes} are not separated from the others by "
                f"{SHUNT_GAP:g} times: not labelled")
        return dataclasses.replace(modal, notes=(*modal.notes, note))
    chosen = set(picked)
    labelled = [dataclasses.replace(m, artefact="numerical shunt") if i in chosen else m
                for i, m in enumerate(reduced)]
    lam = reduced[picked[0]].eigenvalue
    note = (f"{k} eigenvalue(s) of the numerical shunt(s) at {nodes} (Re λ ≈ {lam.real:.2g} 1/s, R_shunt/L: not "
            "physical) are labelled artefacts and never taken as the critical mode")
    return ModalResult.from_modes(labelled, modal.states, (*modal.notes, note))
