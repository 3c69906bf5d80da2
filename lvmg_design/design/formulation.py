"""The eigenvalue formulations of the design NLP behind one protocol, with one row type.

:func:`lvmg_design.design.nlp.solve` builds what every formulation shares (:class:`Builder`: the design
variables, per scenario the equilibrium unknowns and equations, the operating-point and operating-limit
rows) and hands each scenario's reduced matrix ``A_r(u, x)`` (and, for classes, every differential block)
to a :class:`Formulation`, which adds its eigenvalue constraints and solves:

- :class:`Lmi`: the Lyapunov / conic-sector certificates of :mod:`.lmi` (extra unknowns ``P``, equalities);
- :class:`Spectral`: one row per mode on the exact eigenvalues, exact gradients (:mod:`.spectral`);
- :class:`Ssa`: the smoothed spectral abscissa by continuation in ε (:mod:`.ssa`);
- :class:`lvmg_design.design.modal.Modal`: fleet scale (:mod:`lvmg_design.design.modal`, issue 19): numeric rows on
  the network model itself, no symbolic linearisation; it takes the whole problem (``solve_direct``).

The protocol, for a new formulation::

    class MyFormulation:
        name = "mine"
        direct = False                    # True: solve_direct(spec, mdl, par, x0, ipopt[, verify]) -> NlpOutcome
        def add_matrix(self, b: Builder, A_mat, A0, where: str, mask) -> None: ...
        def solve(self, b: Builder, ipopt: dict | None) -> NlpOutcome: ...

registered in :data:`FORMULATIONS`. ``add_matrix`` receives the symbolic matrix (of the variables so
far), its value at the start, the scenario label, the droop mask of ``constraints.damping_modes: droop``
(None: the floor on every mode) as a callable ``mask(n)`` (computed only where a formulation needs it),
and whether the matrix is a class's differential block.

:class:`Row` is the one row type of the per-mode formulations (``spectral`` and ``ssa``): a rotation ``w``
and a shift of one eigenvalue constraint ``Re(w·λ) + shift ≤ 0``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .records import StageStatus, stages_status
from .rows import Row, masked, scenario_rows  # noqa: F401  (the one row type)


@dataclass(frozen=True)
class NlpOutcome:
    """What IPOPT returned (no interpretation: :mod:`.stages` verifies it)."""

    success: bool
    return_status: str
    x: np.ndarray                    # design variables at the last iterate
    objective: float
    iterations: int
    seconds: float                   # IPOPT wall time
    build_seconds: float             # building the NLP (symbolic linearisation, certificates)
    variables: int
    constraints: int
    methods: dict[str, str]          # equilibrium used per scenario
    certificates: tuple[str, ...]    # labels of the certificate blocks
    multipliers: dict[str, float] = field(default_factory=dict)   # largest |λ_g| per constraint label
    bound_multipliers: np.ndarray | None = None                    # λ_x of the design variables
    #: the subproblems of a formulation that solves several (``return_status`` is rendered from them)
    subproblems: tuple[StageStatus, ...] = ()


def multipliers_by_label(lam_g: np.ndarray, row_labels: list[str]) -> dict[str, float]:
    """Largest ``|λ|`` of the rows of each constraint label (0 where none is active)."""
    out: dict[str, float] = {}
    for lab, v in zip(row_labels, np.abs(np.asarray(lam_g, float).ravel()), strict=False):
        out[lab] = max(out.get(lab, 0.0), float(v))
    return out



@dataclass
class Builder:
    """The NLP every formulation shares, under construction (:func:`lvmg_design.design.nlp.solve`).

    ``xs``/``x_start``/``lbx``/``ubx``: the variable blocks (design variables first); ``g``/``lbg``/``ubg``:
    the constraint rows, ``labels`` one per :meth:`add` call, ``row_labels`` one per row (multipliers).
    """

    par: Any
    sigma: float
    zeta: float
    spec: Any = None
    t_build: float = field(default_factory=time.perf_counter)
    xs: list = field(default_factory=list)
    x_start: list = field(default_factory=list)
    lbx: list = field(default_factory=list)
    ubx: list = field(default_factory=list)
    g: list = field(default_factory=list)
    lbg: list = field(default_factory=list)
    ubg: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    row_labels: list = field(default_factory=list)
    methods: dict = field(default_factory=dict)
    build_seconds: float = 0.0

    def add(self, expr, lo, hi, label: str) -> None:
        """Constraint rows ``lo ≤ expr ≤ hi`` (broadcast), one label."""
        import casadi as ca

        expr = ca.vec(ca.SX(expr))
        k = expr.numel()
        if k == 0:
            return
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(lo, float), (k,)))
        self.ubg.append(np.broadcast_to(np.asarray(hi, float), (k,)))
        self.labels.append(label)
        self.row_labels.extend([label] * k)

    def add_variables(self, v, start: np.ndarray, lo: float = -np.inf, hi: float = np.inf) -> None:
        """A block of unknowns with its start value (free unless bounded)."""
        self.xs.append(v)
        self.x_start.append(np.asarray(start, float))
        self.lbx.append(lo * np.ones(np.asarray(start).size))
        self.ubx.append(hi * np.ones(np.asarray(start).size))

    def assembled(self):
        """``(X, G, lbg, ubg, lbx, ubx, x_start)`` of the whole NLP."""
        import casadi as ca

        return (ca.vertcat(*self.xs), ca.vertcat(*self.g), np.concatenate(self.lbg), np.concatenate(self.ubg),
                np.concatenate(self.lbx), np.concatenate(self.ubx), np.concatenate(self.x_start))

    def outcome(self, X, G, Xv, ok: bool, status: str | tuple[StageStatus, ...], seconds: float, iterations: int,
                extra_rows: int = 0, multipliers: dict | None = None, lam_x=None, f_val: float | None = None):
        """The :class:`lvmg_design.design.nlp.NlpOutcome` of a solve (``status``: IPOPT's, or the subproblems
        of the solve; ``f_val``: the solver's objective, else the objective evaluated at ``Xv``)."""
        import casadi as ca

        if f_val is None:
            f_val = float(ca.Function("objective", [X], [self.par.objective], ["X"], ["f"])(Xv))
        nx = self.par.x.numel()
        stages = status if isinstance(status, tuple) else ()
        return NlpOutcome(success=ok, return_status=stages_status(status) if isinstance(status, tuple) else status,
                          x=np.asarray(Xv, float).ravel()[:nx], objective=f_val,
                          iterations=iterations, seconds=seconds, build_seconds=self.build_seconds,
                          variables=int(X.numel()), constraints=int(G.numel()) + extra_rows, methods=self.methods,
                          certificates=tuple(self.labels), multipliers=multipliers or {},
                          bound_multipliers=lam_x, subproblems=stages)

    def built(self) -> None:
        """The build is over: its time is recorded."""
        self.build_seconds = time.perf_counter() - self.t_build


class Formulation(Protocol):
    """How a formulation turns the reduced matrices into constraints and solves (module docstring)."""

    name: str
    direct: bool

    def add_matrix(self, b: Builder, A_mat, A0: np.ndarray, where: str, mask, differential: bool) -> None:
        """Add the eigenvalue constraints of one matrix (``mask(n)``: the droop mask, lazily;
        ``differential``: a class's differential block, not a scenario's reduced matrix)."""

    def solve(self, b: Builder, ipopt: dict | None):
        """Solve the built NLP: an :class:`lvmg_design.design.nlp.NlpOutcome`."""


class Lmi:
    """Lyapunov (decay) and conic-sector (damping) certificates: extra unknowns and equalities (:mod:`.lmi`)."""

    name, direct = "lmi", False

    def add_matrix(self, b: Builder, A_mat, A0, where, mask, differential) -> None:
        import casadi as ca

        from . import lmi

        A_n, A0_n, s = lmi.normalise(A_mat, A0)
        n = A0.shape[0]
        blocks = []
        if b.zeta == 0 or b.sigma > 0:
            M = A_n + (b.sigma / s) * ca.DM.eye(n)
            blocks.append(lmi.decay_block(M, A0_n + (b.sigma / s) * np.eye(n),
                                          f"constraints.min_decay_rate in scenario {where!r}"))
        if b.zeta > 0:
            blocks.append(lmi.sector_block(A_n, A0_n, b.zeta, f"constraints.min_damping_ratio in scenario {where!r}"))
        for blk in blocks:
            b.add_variables(blk.variables, blk.start)
            b.add(blk.equalities, 0.0, 0.0, blk.label)
            b.add(blk.trace, 0.0, 1.0, f"{blk.label} (certificate size)")

    def solve(self, b: Builder, ipopt):
        from . import lmi

        X, G, lbg, ubg, lbx, ubx, x0 = b.assembled()
        b.built()

        sol, ok, status, seconds, iterations = lmi.solve(X, b.par.objective, G, lbg, ubg, lbx, ubx, x0, ipopt)
        return b.outcome(X, G, sol["x"], ok, status, seconds, iterations, f_val=float(sol["f"]),
                         multipliers=multipliers_by_label(np.asarray(sol["lam_g"], float), b.row_labels),
                         lam_x=np.asarray(sol["lam_x"], float).ravel()[:b.par.x.numel()])


class Spectral:
    """One row per mode on the exact eigenvalues (:mod:`.spectral`)."""

    name, direct = "spectral", False

    def __init__(self):
        self.blocks: list = []

    def add_matrix(self, b: Builder, A_mat, A0, where, mask, differential) -> None:
        from . import lmi

        A_n, _A0_n, s = lmi.normalise(A_mat, A0)
        rows = scenario_rows(where, b.sigma / s, b.zeta, b.zeta == 0 or b.sigma > 0)
        self.blocks.append((A_n, masked(rows, None if b.zeta == 0 else mask(A0.shape[0]))))
        b.labels += [r.label for r in rows]

    def solve(self, b: Builder, ipopt):
        from . import spectral

        X, G, lbg, ubg, lbx, ubx, x0 = b.assembled()
        b.built()
        info: dict = {}
        Xv, ok, stages, seconds, iterations = spectral.solve_stages(X, b.par.objective, G, lbg, ubg, lbx, ubx, x0,
                                                                    self.blocks, ipopt, info=info)
        mult, lam_x = {}, None
        if "lam_g" in info:
            rl = list(b.row_labels)
            for (_a, rows), k in zip(self.blocks, info["rows_per_block"], strict=True):
                per = k // max(len(rows), 1)
                rl += [r.label for r in rows for _ in range(per)]
            mult = multipliers_by_label(info["lam_g"], rl)
            lam_x = info["lam_x"][:b.par.x.numel()]
        return b.outcome(X, G, Xv, ok, stages, seconds, iterations, extra_rows=sum(len(r) for _a, r in self.blocks),
                         multipliers=mult, lam_x=lam_x)


class Ssa:
    """The smoothed spectral abscissa of the slow block, by continuation in ε (:mod:`.ssa`)."""

    name, direct = "ssa", False

    def __init__(self):
        self.blocks: list = []

    def add_matrix(self, b: Builder, A_mat, A0, where, mask, differential) -> None:
        from . import ssa

        A_n, _A0_n, s, cut, fast = ssa.normalise(A_mat, A0)
        rows = scenario_rows(where, b.sigma / s, b.zeta, b.zeta == 0 or b.sigma > 0)
        # the droop mask on the scenario matrix only (a class's differential block keeps every slow mode)
        self.blocks.append((A_n, masked(rows, mask(A0.shape[0]) if b.zeta > 0 and not differential else None),
                            cut, fast))
        b.labels += [r.label for r in rows]

    def solve(self, b: Builder, ipopt):
        from . import ssa

        X, G, lbg, ubg, lbx, ubx, x0 = b.assembled()
        blocks = [ssa.make_block(X, A_n, rows, cut, k, fast) for k, (A_n, rows, cut, fast) in enumerate(self.blocks)]
        b.built()
        info: dict = {}
        nx = b.par.x.numel()
        problem = ssa.Problem(X, b.par.objective, G, lbg, ubg, lbx, ubx, x0, blocks, ssa.make_callback)
        Xv, ok, stages, seconds, iterations = ssa.solve(problem, ssa.StageOptions(ipopt, n_log=nx), info)
        mult, lam_x = {}, None
        if "lam_g" in info:
            mult = multipliers_by_label(info["lam_g"], list(b.row_labels) + [r.label for blk in self.blocks
                                                                               for r in blk[1]])
            lam_x = info["lam_x"][:nx]
        return b.outcome(X, G, Xv, ok, stages, seconds, iterations, extra_rows=sum(len(blk[1]) for blk in self.blocks),
                         multipliers=mult, lam_x=lam_x)


#: formulation name -> its class (``design.formulation``; ``auto`` is decided by
#: :func:`lvmg_design.design.stages.choose_formulation`). ``"modal"`` is
#: :class:`lvmg_design.design.modal.Modal`, which registers itself here when :mod:`lvmg_design.design.modal`
#: is imported (that package imports this module for :class:`NlpOutcome`, so this one cannot import it;
#: :func:`lvmg_design.design.nlp.solve` imports it before the look-up).
FORMULATIONS: dict[str, type] = {"lmi": Lmi, "spectral": Spectral, "ssa": Ssa}
