"""The modal evaluator on the simplified model: the rows of :class:`ModalEvaluator` on the closed-form state
matrix of the published method (common load bus, (24)-(30) reduced by (A5)), for ``verify_model:
simplified`` designs.

Per scenario CasADi builds once, from :meth:`lvmg_design.models.simplified.SimplifiedModel.symbolic` (the
same expressions the other formulations' NLPs use): the equilibrium residual ``r(u, x) = 0`` where the
equilibrium is exact ((A4), unknowns ``u = [E, φ, V_L, ω_e]``; none for the analytic (15)-(20)), the
feasibility of (17) ``h(u, x) ≥ 0``, the reduced matrix ``A_r(u, x)`` and the sparse Jacobian of its entries in
``(u, x)``. At a design point: Newton on ``r`` warm-started from the last accepted point, ``A_r`` and one dense
eigen-decomposition with left and right eigenvectors (the simplified model is not stiff: no decoupling), the
rows of every mode (the damping floor applies to every mode of the simplified model: every state is a droop
state, :func:`lvmg_design.constraints.floor_on_every_mode`), and where asked the exact first-order data
``dλ = yᴴ·dA_r·v / (yᴴ·v)`` with ``dA_r`` the total derivative along ``[du/dx; I]``, ``du/dx = −r_u⁻¹·r_x``.

The driver's exact measure (:meth:`SimplifiedModalEvaluator.worst`) is the verification's own
(:func:`lvmg_design.certify.worst_constraint`: ``analyze`` in the simplified model, then the constraints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .evaluator import Buffered, Cluster, ModalEvaluator, _nz_function, _sparse, mode_rows


@dataclass
class _Scenario:
    name: str
    nu: int
    F_r: object           # (u, x) -> [r, r_u, r_x] (None: analytic equilibrium, no unknowns)
    F_A: object           # (u, x) -> [A_r, h]
    F_dA: object          # (u, x) -> nonzeros of d vec(A_rᵀ)/d(u, x) (A_r's entries row by row)
    dA_pat: tuple         # their pattern (evaluator._sparse)
    n: int                # reduced states
    V_min: float          # voltages below this are the low-voltage solution of (A4)
    N: int
    u: np.ndarray         # last accepted equilibrium unknowns


class SimplifiedModalEvaluator(ModalEvaluator):
    """Exact values and derivatives of every constraint row of a design point in the simplified model."""

    def __init__(self, spec, par, mdl):
        import casadi as ca

        self.spec, self.par, self.model = spec, par, "simplified"
        self.c = spec.constraints
        self.classes = False
        self.mdl = mdl
        X = par.x
        self.nx_design = X.numel()
        self.f_fun = ca.Function("f", [X], [par.objective, ca.gradient(par.objective, X)])
        self.scenarios = []
        for sc in spec.scenarios:
            sl = mdl.symbolic(sc, par.params)
            u = sl.unknowns
            nu = int(u.numel())
            A = ca.SX(sl.A_r)
            vec = ca.reshape(A.T, A.numel(), 1)      # row-major entries of A_r: (r, c) at c + r·n
            dense = [ca.densify(e) for e in (sl.residual, ca.jacobian(sl.residual, u), ca.jacobian(sl.residual, X))]
            F_r = Buffered(ca.Function("r", [u, X], dense)) if nu else None
            F_A = Buffered(ca.Function("A", [u, X], [ca.densify(A), ca.densify(ca.SX(sl.inequalities))]))
            F_dA, dpats, _o, _v = _nz_function("dA", [u, X], [ca.jacobian(vec, ca.vertcat(u, X))])
            F_dA = Buffered(F_dA)
            N = len(spec.dgs)
            self.scenarios.append(_Scenario(sc.name, nu, F_r, F_A, F_dA, dpats[0], A.shape[0],
                                            0.5 * spec.system.nominal_voltage, N, np.asarray(sl.guess, float).ravel()))
        self._fresh_state()

    def _equilibrium(self, s: _Scenario, x: np.ndarray, u0: np.ndarray):
        """``(u, du/dx)`` of (A4) by the damped Newton of :func:`lvmg_design.newton.damped_newton` from ``u0``
        (None: not converged, or the low-voltage solution)."""
        from ...newton import damped_newton

        if not s.nu:
            return np.zeros(0), np.zeros((0, x.size))
        u, norm = damped_newton(lambda v: s.F_r(v, x)[0], lambda v: s.F_r(v, x)[1], u0, 1e-11, 40)
        if not norm < 1e-9:
            return None
        _r, Ju, Jx = s.F_r(u, x)
        if np.any(u[:s.N] <= s.V_min) or u[2 * s.N] <= s.V_min:       # E and V_L
            return None
        try:
            du = -np.linalg.solve(Ju, Jx)
        except np.linalg.LinAlgError:
            return None
        return u, du

    def _scenario(self, s: _Scenario, x: np.ndarray, u0: np.ndarray, gradients: bool):
        import scipy.linalg as sla

        eq = self._equilibrium(s, x, u0)
        if eq is None:
            return None
        u, du = eq
        A, h = s.F_A(u, x)
        if h.size and np.any(h.ravel() < 1e-9):            # (17) infeasible: no analytic operating point
            return None
        if not np.all(np.isfinite(A)):
            return None
        lam, vl, vr = sla.eig(A, left=True, right=True)
        # the damping floor on every mode (floor_on_every_mode: the simplified model's states are droop states)
        rows = mode_rows(lam, self.c, np.flatnonzero(lam.imag < 0))
        window = self.window

        def clusters() -> list:
            near = sorted({k for _kind, val, k in rows if val > -window})
            if not near:
                return []
            J = _sparse(s.F_dA(u, x)[0].ravel(), s.dA_pat).tocsc()        # n² × (n_u + n_x), row-major entries
            T = (J[:, s.nu:] + J[:, :s.nu] @ du) if s.nu else J.toarray()  # along [du/dx; I]: n² × n_x, dense
            n, nx = s.n, x.size
            Y, V = vl[:, near], vr[:, near]
            K = len(near)
            # dλ_k/dx_j = Σ_r Σ_c conj(y_rk)·dA[r, c, j]·v_ck: one real GEMM over r ([Re y; −Im y]ᵀ against the
            # rows r of dA, laid out (r, c·n_x + j)), then the sum over c
            Zs = np.vstack([Y.real.T, -Y.imag.T]) @ np.asarray(T).reshape(n, n * nx)     # 2K × (n·n_x)
            Z = (Zs[:K] + 1j * Zs[K:]).reshape(K, n, nx)
            dlam = np.einsum("ck,kcj->kj", V, Z) / np.sum(Y.conj() * V, axis=0)[:, None]
            return [([k], Cluster(lam[[k]], dlam[i].reshape(1, 1, -1))) for i, k in enumerate(near)]

        out = {"u": u, "rows": rows, "lam": lam, "gradients": clusters}
        if gradients:
            out["clusters"] = clusters()
        return out

    def _worst(self, x: np.ndarray):
        """The verification's measure at ``x``: :func:`lvmg_design.certify.worst_constraint` in the simplified
        model with the stage's equilibrium method."""
        from ...certify import worst_constraint

        return worst_constraint(self.par.apply(self.spec, x), "simplified", getattr(self.mdl, "equilibrium", None))


