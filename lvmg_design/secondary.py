"""Secondary frequency/voltage restoration around any model (spec key ``secondary``, docs/loads.md).

Every fidelity's states begin with ``[E_1..E_N, φ_1..φ_N, ω_1..ω_N]`` and its droop rows read
``dE_i/dt = w_fi·(E_s − n_i·Q_i − E_i)``, ``dω_i/dt = w_fi·(ω_s − m_i·P_i − ω_i)`` (3)-(6), (24).
Secondary control adds a correction to each participating unit's set-points, ``ω_s + Ω_i`` and
``E_s + U_i`` (the correction reaches ``ω_i``, ``E_i`` through the unit's power filter, as a set-point
change does), so it wraps a model instead of rewriting it:

- ``centralised``: ``dΩ/dt = k_ω·(ω_s − ω̄)``, ``dU/dt = k_E·(E_s − Ē)`` with ``ω̄``, ``Ē`` the means
  over the participating connected units; with a communication ``delay`` ``T`` each unit receives
  them through a first-order lag, ``T·dΩ_i/dt = Ω − Ω_i`` (without, ``Ω_i = Ω``).
- ``averaging`` (distributed averaging, all-to-all): every participating unit integrates its own
  error and follows the mean of the others' corrections at the rate ``c`` (``consensus``),
  ``dΩ_i/dt = k_ω·(ω_s − ω_i) + c·(mean_{j≠i} Ω̃_j − Ω_i)``, the same for ``U_i``, where ``Ω̃_j`` is
  ``Ω_j`` received through the lag (``Ω_j`` itself without delay).

At an equilibrium every frequency is ``ω_s`` and (centralised) the mean participating ``E`` is
``E_s`` or (averaging) the voltage errors balance the consensus terms. The equilibrium is the base
model's with constant per-unit set-point offsets (the ``offsets`` of the models), the offsets found
by a Newton iteration on the conditions above; the state matrix is the base one bordered by the
secondary states (the loops are linear, so the border is constant); the nonlinear model adds the
secondary states to the base ODE.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .errors import InfeasibleOperatingPoint
from .linear import StateMatrix, SymbolicLinearisation
from .ops import CA, NP
from .spec import Spec


@dataclass(frozen=True)
class Loops:
    """The secondary loops of one spec, per unit (CommonBus order)."""

    units: tuple[str, ...]
    part: tuple[int, ...]        # indices of the participating units
    w_f: np.ndarray
    ki_w: float | None
    ki_E: float | None
    scheme: str
    delay: float
    consensus: float
    w_s: float
    E_s: float

    @property
    def N(self) -> int:
        return len(self.units)

    @property
    def Np(self) -> int:
        return len(self.part)

    # -- the states ---------------------------------------------------------------------------
    def blocks(self) -> list[tuple[str, str, int]]:
        """``(kind, name, size)`` of the secondary state blocks in order."""
        out = []
        for kind, ki in (("Omega", self.ki_w), ("U", self.ki_E)):
            if ki is None:
                continue
            if self.scheme == "centralised":
                out.append((kind, "central", 1))
            else:
                out.append((kind, "unit", self.Np))
            if self.delay > 0:
                out.append((kind, "lag", self.Np))
        return out

    @property
    def size(self) -> int:
        return sum(n for _, _, n in self.blocks())

    def state_names(self) -> list[str]:
        names = []
        for kind, name, _n in self.blocks():
            if name == "central":
                names.append(f"secondary.{kind}")
            else:
                suffix = "" if name == "unit" else "_received"
                names += [f"{self.units[i]}.secondary.{kind}{suffix}" for i in self.part]
        return names

    # -- equilibrium unknowns: Ω (common to the participating units), U (central, or per unit) ---
    @property
    def n_unknowns(self) -> int:
        nw = 1 if self.ki_w is not None else 0
        nE = 0 if self.ki_E is None else (1 if self.scheme == "centralised" else self.Np)
        return nw + nE

    def split(self, y) -> tuple[Any, Any]:
        """``(Ω, U)``: Ω a scalar (or None), U a scalar or one per participating unit (or None)."""
        k = 0
        Om = U = None
        if self.ki_w is not None:
            Om, k = y[0], 1
        if self.ki_E is not None:
            U = y[k] if self.scheme == "centralised" else y[k:k + self.Np]
        return Om, U

    def offsets(self, y, xp=NP):
        """Per-unit ``(dω_s, dE_s)`` of the unknowns ``y`` (0 for units that opt out)."""
        Om, U = self.split(y)
        mask = np.zeros(self.N)
        mask[list(self.part)] = 1.0
        if xp is NP:
            dw = mask * (0.0 if Om is None else float(Om))
            dE = np.zeros(self.N)
            if U is not None:
                dE[list(self.part)] = np.asarray(U, float) if np.ndim(U) else float(U)
            return dw, dE
        import casadi as ca

        dw = ca.DM(mask) * (0.0 if Om is None else Om)
        if U is None:
            dE = ca.DM.zeros(self.N)
        else:
            pieces = [ca.DM(0)] * self.N
            for j, i in enumerate(self.part):
                pieces[i] = U if self.scheme == "centralised" else U[j]
            dE = ca.vertcat(*pieces)
        return dw, dE

    def residual(self, y, w_e, E, xp=NP):
        """Equilibrium conditions of the loops (scaled to be relative)."""
        Om, U = self.split(y)
        out = []
        if Om is not None:
            out.append((w_e - self.w_s) / self.w_s)
        if U is not None:
            Ep = [E[i] for i in self.part]
            if self.scheme == "centralised":
                out.append((sum(Ep) / self.Np - self.E_s) / self.E_s)
            else:
                for j in range(self.Np):
                    others = [U[k] for k in range(self.Np) if k != j]
                    cons = self.consensus * (sum(others) / len(others) - U[j]) if others else 0.0
                    out.append((self.ki_E * (self.E_s - Ep[j]) + cons) / (self.ki_E * self.E_s))
        if xp is NP:
            return np.array([float(v) for v in out])
        import casadi as ca

        return ca.vertcat(*out)

    def state_values(self, y) -> np.ndarray:
        """The secondary states at the equilibrium of unknowns ``y`` (integrators and lags)."""
        Om, U = self.split(y)
        vals = []
        for kind, name, n in self.blocks():
            v = Om if kind == "Omega" else U
            if name == "central":
                vals.append(float(v))
            else:
                vals += list(np.broadcast_to(np.asarray(v, float), (n,)))
        return np.array(vals)

    # -- dynamics ----------------------------------------------------------------------------------
    def rhs(self, s, w, E, online, w_s, E_s):
        """``(ds/dt, Ω_i, U_i)``: secondary dynamics and the per-unit corrections (CasADi)."""
        import casadi as ca

        k = 0
        ds = []
        corr = {"Omega": [ca.MX(0) if isinstance(s, ca.MX) else ca.SX(0)] * self.N,
                "U": [ca.MX(0) if isinstance(s, ca.MX) else ca.SX(0)] * self.N}
        meas = {"Omega": (w, w_s, self.ki_w), "U": (E, E_s, self.ki_E)}
        part = list(self.part)
        o = [online[i] for i in part]
        on = sum(o[1:], o[0])
        for kind in ("Omega", "U"):
            y, target, ki = meas[kind]
            if ki is None:
                continue
            if self.scheme == "centralised":
                c = s[k]
                mean = sum((o[j] * y[i] for j, i in enumerate(part)), 0) / on
                ds.append(ki * (target - mean))
                k += 1
                applied = [c] * self.Np
                if self.delay > 0:
                    lag = [s[k + j] for j in range(self.Np)]
                    ds += [(c - lag[j]) / self.delay for j in range(self.Np)]
                    applied = lag
                    k += self.Np
            else:
                own = [s[k + j] for j in range(self.Np)]
                k += self.Np
                received = own
                lag_rows = []
                if self.delay > 0:
                    received = [s[k + j] for j in range(self.Np)]
                    lag_rows = [(own[j] - received[j]) / self.delay for j in range(self.Np)]
                    k += self.Np
                rows = []
                for j, i in enumerate(part):
                    others = [received[q] for q in range(self.Np) if q != j]
                    cons = self.consensus * (sum(others[1:], others[0]) / len(others) - own[j]) if others else 0
                    rows.append(ki * (target - y[i]) + cons)
                ds += rows + lag_rows
                applied = own
            for j, i in enumerate(part):
                corr[kind][i] = applied[j]
        return ca.vertcat(*ds), ca.vertcat(*corr["Omega"]), ca.vertcat(*corr["U"])

    def border(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Constant blocks of the linearisation: ``∂(corrections)/∂s`` (2N × S: Ω rows then U rows),
        ``∂(ds/dt)/∂[E, ω]`` (S × 2N) and ``∂(ds/dt)/∂s`` (S × S), every unit connected."""
        import casadi as ca

        s = ca.SX.sym("s", self.size)
        w, E = ca.SX.sym("w", self.N), ca.SX.sym("E", self.N)
        ds, Om, U = self.rhs(s, w, E, ca.DM.ones(self.N), self.w_s, self.E_s)
        corr = ca.vertcat(Om, U)
        F = ca.Function("border", [s, w, E], [ca.jacobian(corr, s), ca.jacobian(ds, ca.vertcat(E, w)),
                                              ca.jacobian(ds, s)])
        G, C, D = F(np.zeros(self.size), np.full(self.N, self.w_s), np.full(self.N, self.E_s))
        return np.array(G), np.array(C), np.array(D)


def loops_of(spec: Spec) -> Loops:
    from .dynamics import unit_names

    sec = spec.secondary
    assert sec is not None
    by_name = {d.name: d for d in spec.dgs}
    units = unit_names(spec)
    part = tuple(k for k, (_, dg) in enumerate(units) if by_name[dg].secondary is not False)
    return Loops(
        units=tuple(u for u, _ in units), part=part,
        w_f=np.array([spec.w_f(by_name[dg]) for _, dg in units]),
        ki_w=sec.frequency.ki if sec.frequency else None, ki_E=sec.voltage.ki if sec.voltage else None,
        scheme=sec.scheme, delay=float(sec.delay), consensus=float(sec.consensus),
        w_s=spec.system.w_s, E_s=spec.system.E_s,
    )


def augment(A, loops: Loops, reduced: bool = False):
    """The state matrix with the secondary states appended: ``[[A, B], [C, D]]``.

    ``B`` feeds the corrections into the droop rows (``w_fi·Ω_i`` into ``dω_i/dt``, ``w_fi·U_i``
    into ``dE_i/dt``), ``C`` reads ``E`` and ``ω``, ``D`` the loops themselves (constant: the loops
    are linear). ``reduced``: ``A`` is the reduced matrix (the first angle removed, so the ω rows
    sit one higher); the secondary states do not move with the angles, so the reduction of the
    bordered matrix is the bordered reduced matrix. ``A`` numeric or CasADi.
    """
    G, C, D = loops.border()
    N = loops.N
    n = A.shape[0]
    B = np.zeros((n, loops.size))
    Cx = np.zeros((loops.size, n))
    rows_E, rows_w = np.arange(N), np.arange(2 * N, 3 * N) - (1 if reduced else 0)
    B[rows_E, :] = loops.w_f[:, None] * G[N:2 * N, :]
    B[rows_w, :] = loops.w_f[:, None] * G[0:N, :]
    Cx[:, rows_E] = C[:, 0:N]
    Cx[:, rows_w] = C[:, N:2 * N]
    if isinstance(A, np.ndarray):
        return np.block([[A, B], [Cx, D]])
    import casadi as ca

    return ca.vertcat(ca.horzcat(A, ca.DM(B)), ca.horzcat(ca.DM(Cx), ca.DM(D)))


class SecondaryModel:
    """A model (``simplified``, ``network-static``, ``network-dynamic``, ``detailed``) with the
    secondary loops of ``spec.secondary``: the interface of every model (:class:`lvmg_design.core.Model`)."""

    def __init__(self, factory, spec: Spec):
        self.factory = factory
        self.spec = spec
        self.base = factory()
        self.name = self.base.name
        self.loops = loops_of(spec)
        self._solved: dict[tuple, tuple[np.ndarray, Any]] = {}

    def __getattr__(self, name: str):
        # attributes of the base model that do not depend on the loops (equilibrium policy, ...)
        if name in ("factory", "base", "spec", "loops", "_solved"):
            raise AttributeError(name)
        return getattr(self.base, name)

    def _model(self, y: np.ndarray):
        mdl = self.factory()
        mdl.offsets = self.loops.offsets(y)
        return mdl

    def solve(self, scenario) -> tuple[np.ndarray, Any, Any]:
        """``(y, model, op)``: the loops' unknowns, the base model with their offsets and its point."""
        key = (scenario.name, float(scenario.load_scale))
        if key in self._solved:
            y, mdl = self._solved[key]
            return y, mdl, mdl.operating_point(scenario)
        loops = self.loops
        op0 = self.base.operating_point(scenario)
        y = []
        if loops.ki_w is not None:
            y.append(loops.w_s - op0.w_e)
        if loops.ki_E is not None:
            E0 = np.asarray(op0.E, float)[list(loops.part)]
            y += [loops.E_s - float(np.mean(E0))] if loops.scheme == "centralised" else list(loops.E_s - E0)
        y = np.array(y, float)

        def r(v):
            mdl = self._model(v)
            op = mdl.operating_point(scenario)
            return loops.residual(v, op.w_e, np.asarray(op.E, float)), mdl, op

        res, mdl, op = r(y)
        J = None
        for _ in range(30):
            if np.max(np.abs(res)) < 1e-12:
                break
            if J is None:                      # the chord method: one finite-difference Jacobian
                J = np.zeros((y.size, y.size))
                for j in range(y.size):
                    h = 1e-6 * max(1.0, abs(y[j]))
                    e = np.zeros(y.size)
                    e[j] = h
                    J[:, j] = (r(y + e)[0] - res) / h
            y = y - np.linalg.solve(J, res)
            res, mdl, op = r(y)
        if not np.max(np.abs(res)) < 1e-9:
            raise InfeasibleOperatingPoint(
                f"scenario {scenario.name!r}: the secondary control has no equilibrium (the set-point "
                f"corrections did not converge, largest relative error {np.max(np.abs(res)):.2e})",
                scenario=scenario.name)
        self._solved[key] = (y, mdl)
        return y, mdl, op

    def operating_point(self, scenario):
        y, _, op = self.solve(scenario)
        Om, U = self.loops.split(y)
        info = {"scheme": self.loops.scheme, "participating": [self.loops.units[i] for i in self.loops.part]}
        if Om is not None:
            info["frequency_correction"] = float(Om)
        if U is not None:
            info["voltage_correction"] = (float(U) if np.ndim(U) == 0
                                          else [float(v) for v in np.asarray(U, float)])
        return replace(op, extra=dict(op.extra or {}, secondary=info))

    def linearise(self, op) -> StateMatrix:
        sc = _Scenario(op.scenario, self._load_scale(op))
        y, mdl, _ = self.solve(sc)
        sm = mdl.linearise(op)
        A = augment(sm.A, self.loops)
        v = np.concatenate([sm.null_vector, np.zeros(self.loops.size)])
        return StateMatrix.with_structural_zero(A, list(sm.states) + self.loops.state_names(), v, ref=sm.ref)

    def _load_scale(self, op) -> float:
        for (name, ls), _ in self._solved.items():
            if name == op.scenario:
                return ls
        return next(s.load_scale for s in self.spec.scenarios if s.name == op.scenario)

    def modal(self, sm, participation: bool = True):
        return self.base.modal(sm, participation)

    def nonlinear(self, scenario):
        """The base ODE with the secondary states appended (:mod:`lvmg_design.dynamics`)."""
        import casadi as ca

        y, mdl, _ = self.solve(scenario)
        nl = mdl.nonlinear(scenario)
        loops = self.loops
        N, nx = loops.N, len(nl.states)
        x, p = ca.MX.sym("x", nx + loops.size), ca.MX.sym("p", len(nl.params))
        xb, s = x[:nx], x[nx:]
        online = ca.vertcat(*[p[nl.index(f"{u}.online")] for u in loops.units])
        w_f = ca.vertcat(*[p[nl.index(f"{u}.w_f")] for u in loops.units])
        ds, Om, U = loops.rhs(s, xb[2 * N:3 * N], xb[0:N], online, p[nl.index("w_s")], p[nl.index("E_s")])
        dw0, dE0 = loops.offsets(y)               # the base ODE holds these offsets already
        inj = ca.vertcat(w_f * (U - ca.DM(dE0)), ca.MX.zeros(N), w_f * (Om - ca.DM(dw0)),
                         ca.MX.zeros(nx - 3 * N))
        f = ca.Function("f", [x, p], [ca.vertcat(nl.f(xb, p) + inj, ds)], ["x", "p"], ["ode"])
        try:
            f = f.expand()           # an SX graph where the base allows it (faster in CVODES)
        except RuntimeError:
            pass
        outputs = ca.Function("outputs", [x, p], list(nl.outputs(xb, p)), ["x", "p"], ["w", "E", "P", "Q", "V"])
        x0 = np.concatenate([nl.x0, loops.state_values(y)])
        note = (f"secondary control ({loops.scheme}"
                + (f", delay {loops.delay:g} s" if loops.delay > 0 else "") + "): "
                + ", ".join(k for k, v in (("frequency", loops.ki_w), ("voltage", loops.ki_E)) if v is not None)
                + " restored")
        return replace(nl, f=f, outputs=outputs, x0=x0, states=tuple(nl.states) + tuple(loops.state_names()),
                       notes=tuple(nl.notes) + (note,))

    def symbolic(self, scenario, params: dict) -> SymbolicLinearisation:
        """The base model's symbolic linearisation with the loops' unknowns and border appended."""
        import casadi as ca

        y, mdl, _ = self.solve(scenario)
        loops = self.loops
        ys = ca.SX.sym("secondary", loops.n_unknowns)
        dw, dE = loops.offsets(ys, CA)
        base = mdl.symbolic(scenario, dict(params, dw_s=dw, dE_s=dE))
        res = loops.residual(ys, base.outputs["w_e"], base.outputs["E"], CA)
        A_r = augment(base.A_r, loops, reduced=True)
        return replace(base, unknowns=ca.vertcat(base.unknowns, ys), residual=ca.vertcat(base.residual, res),
                       guess=np.concatenate([np.asarray(base.guess, float), y]), A_r=A_r)


@dataclass(frozen=True)
class _Scenario:
    name: str
    load_scale: float
