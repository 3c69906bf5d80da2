"""The modal evaluator: exact rows and eigenvalue derivatives of a design point in one network model.

One power flow, linearisation, decoupling and dense eigen-decomposition per point, shared by every row
(:mod:`lvmg_design.design.modal`, the method), and the verification's exact measure on the same
operating points for the design driver's evidence (:meth:`ModalEvaluator.worst`, :meth:`ModalEvaluator.margin`).

(Longer than the ~600 lines of the package's rule: the rows, their lazy first-order data and the exact
measure share the per-scenario CasADi functions and warm starts of one :class:`ModalEvaluator`; the exact
measure, ``worst``/``_worst``/``_class_state_matrix``, is the part to move out when it next grows; the rows'
error bounds are in :mod:`lvmg_design.design.modal.bounds`, the slow modes and their decoupling in
:mod:`lvmg_design.design.modal.slow`.)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .bounds import supported_breach, supported_meets
from .slow import _eig_batch, _slow_eig

#: rows whose gradient is computed: relative value above ``−WINDOW`` (the SQP uses every row: ``inf``)
WINDOW = 0.6
#: ... in the SQP: rows further than this from their floor (natural sizes) keep a zero gradient (a trust box
#: of at most a factor 2 does not bring them to it; their values are still exact and every row is checked)
SQP_WINDOW = 2.0
#: rows are held at ``≤ −TARGET`` (relative margin) at first: the verification's Lyapunov certificate fails
#: exactly on the boundary (problems.TARGET_MARGIN = 1e-6); twice that keeps the answer ~1e-6 inside. Where
#: the answer does not pass the verification's own measure, the target grows by TARGET_GROWTH (see solve)
TARGET = 2e-6
#: the driver's evidence (:meth:`ModalEvaluator.margin`): a relative margin farther than this from zero in
#: the decoupled rows decides its sign alone (they differ from the whole matrix's eigenvalues by up to ~1e-3
#: relative near a coalescence, module docstring of :func:`lvmg_design.design.modal.solve`, and by ~1e-5
#: elsewhere: tests/test_design_modal.py; five times the larger); nearer, the exact measure decides. The exact
#: measure costs ~1.5 s a point at 50 DGs (the accuracy resolution of 351 states), the rows ~0.2 s
EXACT_BAND = 5e-3
#: the spec field of each margin the modal rows model (as ``problems._CONSTRAINT_OF``, which this module cannot
#: import: problems imports the formulation; tests/test_design_modal.py compares the fields of both)
_FIELD_OF = {"decay (1/s)": "constraints.min_decay_rate", "damping (-)": "constraints.min_damping_ratio"}


def _nz_function(name: str, inputs: list, mats: list):
    """A CasADi Function returning the nonzeros of ``mats`` (one dense vector) and their patterns."""
    import casadi as ca

    nz, pats, offs = [], [], [0]
    for M in mats:
        M = ca.sparsify(ca.SX(M))
        sp = M.sparsity()
        rows, cols = sp.get_triplet()
        # (row, column) per nonzero, and the CSC structure of CasADi's own column-major nonzero order
        pats.append((np.asarray(rows, int), np.asarray(cols, int), M.shape,
                     np.asarray(sp.row(), np.int32), np.asarray(sp.colind(), np.int32)))
        nz.append(M.nz[:] if M.nnz() else ca.SX(0, 1))
        offs.append(offs[-1] + M.nnz())
    vec = ca.vertcat(*[ca.vertcat(*v) if isinstance(v, list) else v for v in nz])
    return ca.Function(name, inputs, [vec]), pats, offs, vec


class Buffered:
    """A CasADi Function evaluated into preallocated numpy arrays (CasADi's buffer API): the outputs as dense
    numpy arrays without the element-by-element ``DM`` → numpy conversion of ``np.asarray(F(...))`` (measured
    on the simplified model's 50-DG Jacobian of ``vec(A_r)``, 495 000 nonzeros: 6 ms a call of conversion).
    Every output must be dense (a column of nonzeros, or a dense matrix); the arrays returned are fresh copies."""

    def __init__(self, F):
        self.F = F
        self.buf, self.run = F.buffer()
        self.outs = []
        for i in range(F.n_out()):
            sp = F.sparsity_out(i)
            if not sp.is_dense():
                raise ValueError(f"output {i} of {F.name()} is not dense")
            out = np.zeros(sp.nnz())
            self.outs.append((out, sp.shape))
            self.buf.set_res(i, memoryview(out))

    def __call__(self, *args) -> list:
        keep = [np.ascontiguousarray(np.asarray(a, float).ravel()) for a in args]
        for i, a in enumerate(keep):
            self.buf.set_arg(i, memoryview(a))
        self.run()
        return [out.reshape(shape, order="F").copy() for out, shape in self.outs]


def _sparse(vals: np.ndarray, pat):
    import scipy.sparse as sps

    _rows, _cols, shape, indices, indptr = pat
    return sps.csc_matrix((vals, indices, indptr), shape=shape)


@dataclass
class _Scenario:
    name: str
    net: object
    lay: object
    lay_pf: object
    F_pf: object          # (u, x) -> nz of [r, r_u, r_x]
    pf_pats: list
    pf_offs: list
    F_blk: object         # (u, x) -> nz of [f_x, f_z, g_x, g_z]
    blk_pats: list
    blk_offs: list
    F_dblk: object        # (u, x) -> nz of d(blk nz)/d(u, x)
    dblk_pat: tuple
    droop: np.ndarray     # per reduced state: a droop state
    V_min: float
    u: np.ndarray         # last accepted power-flow solution
    fast: object = None   # mask of the reduced states decoupled as fast (None: not chosen yet / none)
    fast_chosen: bool = False
    L: object = None      # the last decoupling (warm start of the next)
    diff: list = None     # class fleets: [_Diff] of every class with count > 1
    F_diff: object = None  # (u, x) -> [vec of every A_d (column-major), its Jacobian in (u, x)] (dense, small)


@dataclass
class _Diff:
    """One class's differential block (:func:`lvmg_design.models.network_fleet.differential_block_expr`)."""

    name: str
    count: int
    states: tuple
    droop: np.ndarray     # per state: a droop state
    at: int               # offset of its entries in the output of _Scenario.F_diff


@dataclass
class _Lin:
    """One scenario linearised at a design point (:meth:`ModalEvaluator._linearise`)."""

    u: np.ndarray         # power-flow solution
    lu: object            # splu of r_u
    Rx: np.ndarray        # r_x (dense)
    fz: object            # sparse blocks used by the gradients
    lu_g: object          # splu of g_z (None: no algebraic variables)
    G: np.ndarray         # g_z⁻¹·g_x
    A: np.ndarray         # f_x − f_z·g_z⁻¹·g_x
    v0: np.ndarray        # null vector of A (the angle reference)
    A_r: np.ndarray       # the reduced matrix (A5)
    Dir: np.ndarray | None = None   # [du/dx; I], once per point (:meth:`ModalEvaluator._direction`)


@dataclass
class Row:
    scenario: str
    kind: str             # "decay" | "damping"
    value: float
    label: str
    cluster: int          # index in Point.clusters
    member: int           # index of the mode inside its cluster


@dataclass
class Cluster:
    """The first-order data of one mode (a cluster of one): ``lam`` (1,) and ``E`` (1, 1, n_x) = dλ/dx_j."""

    lam: np.ndarray
    E: np.ndarray


@dataclass
class Point:
    """The rows of one design point; their first-order data (:attr:`clusters`, :attr:`window`) is computed
    on first access: SLSQP asks for values at its line-search points and for gradients only at the iterates
    it accepts (measured at 50 DGs: the gradients are half the cost of a point)."""

    x: np.ndarray
    f: float
    df: np.ndarray
    rows: list            # every subject row (values)
    worst: float          # largest row value (≤ 0 feasible)
    us: dict
    seconds: float
    pending: list = None  # [(rows of one scenario, mode index -> Row, gradients())] not yet computed
    window_size: float = WINDOW
    breaches: list = None  # per scenario with a violated row: breach() -> True where the arithmetic supports one
    meets: list = None     # per scenario: meets() -> True where the arithmetic supports that every row is met
    _window: list = None
    _clusters: list = None

    def _first_order(self) -> None:
        if self._clusters is not None:
            return
        t0 = time.perf_counter()
        self._clusters, self._window = [], []
        for rows, row_of, gradients in self.pending or ():
            for cl, data in gradients():
                for j, k in enumerate(cl):
                    for r in row_of.get(k, ()):
                        r.cluster, r.member = len(self._clusters), j
                self._clusters.append(data)
            self._window += [r for r in rows if r.value > -self.window_size and r.cluster >= 0]
        self.pending = None
        self.seconds += time.perf_counter() - t0

    @property
    def window(self) -> list:
        """The rows within the window (relative value above ``−window_size``) with their first-order data."""
        self._first_order()
        return self._window

    @property
    def clusters(self) -> list:
        self._first_order()
        return self._clusters

    def supported_breach(self) -> bool:
        """Some violated row's eigenvalue lies outside its floor by more than its error bound allows
        (:func:`lvmg_design.design.modal.bounds.supported_breach`): the point breaks a constraint of the whole
        matrix too."""
        return any(b() for b in self.breaches or ())

    def supported_meets(self) -> bool:
        """Every scenario meets every constraint by more than its rows' error bounds allow to doubt, within the
        voltage band (:func:`lvmg_design.design.modal.bounds.supported_meets`): the whole matrix meets them too."""
        return bool(self.meets) and all(m() for m in self.meets)


class ModalEvaluator:
    """Exact values and derivatives of every constraint row of a design point in one network model."""

    def __init__(self, spec, par, model: str):
        import casadi as ca

        from ...constraints import is_droop_state
        from ...models.kernel import dae, gfl_states, layout, scales, split_u, unpack_xz, xz_of
        from ...models.network import NetworkModel, network_equations
        from ...models.network_fleet import NetworkFleetModel, differential_block_expr

        self.spec, self.par, self.model = spec, par, model
        self.c = spec.constraints
        dyn = model == "network-dynamic"
        # class fleets (count > 1): the class-aggregated network (models/network_fleet.py), one unit per class
        self.classes = any(d.count > 1 for d in spec.dgs)
        self.mdl = NetworkFleetModel(spec, dyn) if self.classes else NetworkModel(spec, dyn)
        X = par.x
        self.nx_design = X.numel()
        self.f_fun = ca.Function("f", [X], [par.objective, ca.gradient(par.objective, X)])
        self.scenarios: list[_Scenario] = []
        for sc in spec.scenarios:
            net = self.mdl.network(sc)
            lay_pf, lay = layout(net, False), layout(net, dyn)
            N = net.N

            def col(v, N=N):
                return v if isinstance(v, ca.SX | ca.MX) else ca.DM(np.broadcast_to(np.asarray(v, float), (N,)).copy())

            spec_values = {"Z": np.hypot(net.R_c, net.w_n * net.L_c), "theta": np.arctan2(net.w_n * net.L_c, net.R_c),
                           "m": net.m, "n": net.n}
            if self.classes:        # per-unit parameters -> the class network's Z/k, θ, m/k, n/k
                given = self.mdl._class_params({k: v for k, v in par.params.items() if k in spec_values})
                Z, th, m, n = (given[k] if k in given else col(spec_values[k]) for k in ("Z", "theta", "m", "n"))
            else:
                Z, th, m, n = (col(par.params.get(k, spec_values[k])) for k in ("Z", "theta", "m", "n"))
            kw = {"R_c": Z * ca.cos(th), "L_c": Z * ca.sin(th) / net.w_n, "m": m, "n": n,
                  "power_at": self.mdl.power_at}
            u = ca.SX.sym("u", lay_pf.nu)
            E, phi, w_e, v_re, v_im, i_re, i_im = split_u(u, lay_pf)
            r, _eqs = self.mdl.power_flow_residual(net, u, **kw)
            I_ref, V_ref = scales(net)
            F_pf, pf_pats, pf_offs, _ = _nz_function("pf", [u, X], [r, ca.jacobian(r, u), ca.jacobian(r, X)])
            xs, zs, ws = ca.SX.sym("x", lay.nx), ca.SX.sym("z", lay.nz), ca.SX.sym("w")
            x_dg_s, vr, vi, ir, ii = unpack_xz(xs, zs, lay)
            eqs_s = network_equations(net, x_dg_s, vr, vi, ir, ii, ws,
                                      w_react=self.mdl.w_react(ws, net, x_dg_s), x_gfl=gfl_states(xs, lay), **kw)
            f, g = dae(eqs_s, lay, I_ref, V_ref)
            blocks = [ca.jacobian(f, xs), ca.jacobian(f, zs), ca.jacobian(g, xs), ca.jacobian(g, zs)]
            x_u, z_u = xz_of(E, phi, w_e * ca.DM.ones(N), v_re, v_im, i_re, i_im, lay, net)
            blocks = ca.substitute(blocks, [ca.vertcat(xs, zs, ws)], [ca.vertcat(x_u, z_u, w_e)])
            F_blk, blk_pats, blk_offs, vec = _nz_function("blk", [u, X], blocks)
            dvec = ca.sparsify(ca.jacobian(vec, ca.vertcat(u, X)))
            F_dblk, dpats, _o, _v = _nz_function("dblk", [u, X], [dvec])
            red_states = [s for j, s in enumerate(self.mdl.state_names(net, lay)) if j != N]
            droop = np.array([is_droop_state(s) for s in red_states], bool)
            diffs, vecs, at = [], [], 0
            for c, k_c in enumerate(getattr(self.mdl, "counts", ())):
                if k_c < 2:
                    continue
                A_d, st = differential_block_expr(net, c, float(k_c), (E, phi, w_e, v_re, v_im, i_re, i_im),
                                                  (Z[c], th[c], m[c], n[c]), dynamic=dyn,
                                                  power_at=self.mdl.power_at, reactance_at=self.mdl.reactance_at)
                vecs.append(ca.reshape(A_d, A_d.numel(), 1))
                diffs.append(_Diff(net.names[c], int(k_c), st, np.array([is_droop_state(q) for q in st], bool), at))
                at += A_d.numel()
            F_diff = None
            if vecs:                # every class's block in one call (one Function per scenario)
                vec_all = ca.vertcat(*vecs)
                F_diff = ca.Function("A_diff", [u, X], [vec_all, ca.jacobian(vec_all, ca.vertcat(u, X))])
            u0 = self.mdl._guess_u(net, sc)
            self.scenarios.append(_Scenario(sc.name, net, lay, lay_pf, Buffered(F_pf), pf_pats, pf_offs,
                                            Buffered(F_blk), blk_pats, blk_offs, Buffered(F_dblk), dpats[0], droop,
                                            0.5 * net.V_n, np.asarray(u0, float), diff=diffs, F_diff=F_diff))
        self._fresh_state()

    def _fresh_state(self) -> None:
        """The state every evaluator starts with (its subclasses too): no design point yet, the first window and
        target of the rows, empty memories of the exact measure and the margins."""
        self.evaluations = 0
        self.window = WINDOW
        self.target = TARGET
        self._exact: dict[bytes, tuple] = {}
        self._margins: dict[bytes, float | None] = {}

    # -- one scenario ---------------------------------------------------------------------------------
    def _power_flow(self, s: _Scenario, x: np.ndarray, u0: np.ndarray):
        """Newton on ``r(u, x) = 0`` from ``u0``; ``(u, splu(r_u), r_x)`` or None (no high-voltage solution)."""
        import scipy.sparse.linalg as spl

        u = np.array(u0, float)
        for _it in range(40):
            nz = s.F_pf(u, x)[0].ravel()
            r = nz[s.pf_offs[0]:s.pf_offs[1]]
            norm = float(np.max(np.abs(r)))
            Ju = _sparse(nz[s.pf_offs[1]:s.pf_offs[2]], s.pf_pats[1])
            try:
                lu = spl.splu(Ju)
            except RuntimeError:
                return None
            if norm < 1e-11:
                break
            step = -lu.solve(r)
            t = 1.0
            while t > 1e-4:
                r_new = s.F_pf(u + t * step, x)[0].ravel()[s.pf_offs[0]:s.pf_offs[1]]
                n_new = float(np.max(np.abs(r_new)))
                if np.isfinite(n_new) and (n_new < (1 - 1e-4 * t) * norm or n_new < 1e-11):
                    break
                t *= 0.5
            u = u + t * step
        else:
            return None
        if norm >= 1e-9:
            return None
        lp = s.lay_pf
        N, K = lp.N, lp.K
        E = u[:N]
        v = u[2 * N + 1:2 * N + 1 + K] + 1j * np.concatenate([[0.0], u[2 * N + 1 + K:2 * N + 2 * K]])
        if np.any(E <= s.V_min) or np.any(np.abs(v) <= s.V_min):
            return None                      # the low-voltage solution: not the operating point
        Rx = _sparse(nz[s.pf_offs[2]:s.pf_offs[3]], s.pf_pats[2]).toarray()
        return u, lu, Rx

    def _linearise(self, s: _Scenario, x: np.ndarray, u0: np.ndarray) -> _Lin | None:
        """Power flow, Jacobian blocks and ``A``, ``A_r`` of one scenario at ``x`` (None: no operating point)."""
        import scipy.sparse.linalg as spl

        from ...linear import reduce

        pf = self._power_flow(s, x, u0)
        if pf is None:
            return None
        u, lu, Rx = pf
        lay = s.lay
        N = lay.N
        blk = s.F_blk(u, x)[0].ravel()
        o = s.blk_offs
        fx, fz, gx, gz = (_sparse(blk[o[k]:o[k + 1]], s.blk_pats[k]) for k in range(4))
        if lay.nz:
            lu_g = spl.splu(gz.tocsc())
            G = lu_g.solve(gx.toarray())
            A = fx.toarray() - fz @ G
        else:
            lu_g, G, A = None, np.zeros((0, lay.nx)), fx.toarray()
        # null vector (angles +1, currents rotated) and the reduction of linear.py (reference: the first angle)
        nu = s.lay_pf.nu
        B = s.lay_pf.B
        i_re, i_im = u[nu - 2 * B:nu - B], u[nu - B:]
        v0 = self.mdl.null_vector(lay, i_re + 1j * i_im)       # the model's own (GFL angles included)
        return _Lin(u, lu, Rx, fz, lu_g, G, A, v0, reduce(A, v0, N))

    def _scenario(self, s: _Scenario, x: np.ndarray, u0: np.ndarray, gradients: bool):
        from ...constraints import damping_selection, droop_shares

        lin = self._linearise(s, x, u0)
        if lin is None:
            return None
        u, A_r = lin.u, lin.A_r
        modes = _slow_eig(s, A_r)
        lam, share = modes.lam, modes.share
        n_coupled = lam.size
        # class fleets: every class's differential block (its modes, multiplicity count − 1, are rows too)
        blocks, J = [], None
        if s.diff:
            vec, J = s.F_diff(u, x)
            vec = np.asarray(vec, float).ravel()
            mats = [vec[d.at:d.at + len(d.states) ** 2].reshape(len(d.states), len(d.states), order="F")
                    for d in s.diff]
            for d, (lam_d, vl_d, vr_d) in zip(s.diff, _eig_batch(mats), strict=True):
                blocks.append((d, lam.size, lam_d, vl_d, vr_d))
                share = np.concatenate([share, droop_shares(vl_d, vr_d, d.droop)])
                lam = np.concatenate([lam, lam_d])
        c = self.c
        cand = np.flatnonzero(lam.imag < 0)
        # the rule of constraints.damping_modes: the droop-dominated modes, every mode where none is
        rows = mode_rows(lam, c, cand if c.damping_modes == "all" else cand[damping_selection(share[cand])])
        out = {"u": u, "rows": rows, "lam": lam}
        window = self.window

        def clusters() -> list:         # the first-order data, computed when asked for (Point.clusters)
            coupled = [r for r in rows if r[2] < n_coupled]
            return (self._gradients(s, x, lin, lam[:n_coupled], modes, coupled, window)
                    + self._diff_gradients(lin, blocks, J, rows, window))

        out["gradients"] = clusters
        out["breach"] = lambda: supported_breach(lin.A_r, modes, rows, n_coupled, c)
        out["meets"] = lambda: (self._in_band(s, u)
                                and supported_meets(lin.A_r, modes, rows, n_coupled, c, EXACT_BAND))
        if gradients:
            out["clusters"] = clusters()
        return out

    def _direction(self, lin: _Lin) -> np.ndarray:
        """``[du/dx; I]``: the operating point's sensitivity (one sparse LU solve) stacked on the identity."""
        if lin.Dir is None:
            lin.Dir = np.vstack([-lin.lu.solve(lin.Rx), np.eye(self.nx_design)])
        return lin.Dir

    def _diff_gradients(self, lin: _Lin, blocks: list, J, rows: list, window: float) -> list:
        """``[(modes, Cluster)]`` of the differential modes near their floor: ``dλ = yᴴ dA_d v / (yᴴ v)`` with
        ``dA_d`` the total derivative of the block along ``[du/dx; I]`` (the block's own eigenvectors)."""
        near = {k for _kind, val, k in rows if val > -window}
        found: list = []
        if not any(first + j in near for _d, first, lam_d, _l, _r in blocks for j in range(lam_d.size)):
            return found
        T = np.asarray(J, float) @ self._direction(lin)              # (Σ n_d²) × n_x, column-major entries
        for d, first, lam_d, vl_d, vr_d in blocks:
            ks = [j for j in range(lam_d.size) if first + j in near]
            if not ks:
                continue
            n = lam_d.size
            Y, V = vl_d[:, ks], vr_d[:, ks]
            # entry (r, c) of A_d is at r + c·n (column-major): the weight of mode q there is conj(y_r)·v_c
            W = np.einsum("rq,cq->qcr", Y.conj(), V).reshape(len(ks), n * n)
            dlam = (W @ T[d.at:d.at + n * n]) / np.sum(Y.conj() * V, axis=0)[:, None]
            for i, j in enumerate(ks):
                found.append(([first + j], Cluster(lam_d[[j]], dlam[i].reshape(1, 1, -1))))
        return found

    def _gradients(self, s: _Scenario, x: np.ndarray, lin: _Lin, lam, modes, rows, window: float) -> list:
        """``[(modes, Cluster)]``: exact first-order data of the modes near their floor (relative value above
        ``−window``; module docstring)."""
        u, fz, lu_g, G, A, v0 = (lin.u, lin.fz, lin.lu_g, lin.G, lin.A, lin.v0)
        lay = s.lay
        N = lay.N
        o = s.blk_offs
        near = sorted({k for _kind, val, k in rows if val > -window})
        clusters = [[k] for k in near]          # one mode each (see the module docstring)
        found: list = []
        if not near:
            return found
        ks = sorted({k for cl in clusters for k in cl})
        col = {k: j for j, k in enumerate(ks)}
        keep = np.array([j for j in range(lay.nx) if j != N])
        # full-A eigenvectors (module docstring): right v = D·v_r + β·v0, left y with yᴴ = y_rᴴ·C
        Yl, Vr = modes.vectors(ks)
        Vf = np.zeros((lay.nx, len(ks)), complex)
        Vf[keep] = Vr
        resid = A @ Vf - Vf * lam[ks][None, :]
        beta = -(resid[N] / v0[N]) / lam[ks]
        Vf = Vf + v0[:, None] * beta[None, :]
        Yf = np.zeros((lay.nx, len(ks)), complex)
        Yf[keep] = Yl
        Yf[N] = -(v0[keep] @ Yl) / v0[N]
        # contractions: yᴴ dA v = yᴴ dfx v − yᴴ dfz a − bᴴ (dgx v − dgz a), a = G v, b = g_z⁻ᴴ f_zᴴ y
        if lay.nz:
            Aa = G @ Vf
            rhs = np.asarray(fz.T @ Yf)            # g_z is real: g_z⁻ᴴ = g_z⁻ᵀ on both parts
            Bb = lu_g.solve(np.ascontiguousarray(rhs.real), trans="T") + 1j * lu_g.solve(
                np.ascontiguousarray(rhs.imag), trans="T")
        else:
            Aa = Bb = np.zeros((0, len(ks)), complex)
        # direction matrix [du/dx; I] and the block derivatives along it
        Dir = self._direction(lin)
        Jd = _sparse(s.F_dblk(u, x)[0].ravel(), s.dblk_pat)
        T = np.asarray(Jd @ Dir)                    # (nnz of blocks) × n_x
        pairs = []
        for cl in clusters:
            pairs += [(p, q) for p in cl for q in cl]
        P_idx = np.array([col[p] for p, _q in pairs])
        Q_idx = np.array([col[q] for _p, q in pairs])
        # weights of every pair on every block nonzero, then one product with T
        W = np.zeros((len(pairs), T.shape[0]), complex)
        parts = [(Yf, Vf, 1.0), (Yf, Aa, -1.0), (Bb, Vf, -1.0), (Bb, Aa, 1.0)]
        for b, (L_, R_, sgn) in enumerate(parts):
            rr, cc = s.blk_pats[b][:2]
            if rr.size == 0:
                continue
            W[:, o[b]:o[b + 1]] = sgn * (L_[rr][:, P_idx].conj() * R_[cc][:, Q_idx]).T
        S = W @ T                                    # pairs × n_x: yᴴ_p dA_j v_q
        at = 0
        for cl in clusters:
            m = len(cl)
            blkS = S[at:at + m * m].reshape(m, m, -1)
            at += m * m
            Yc, Vc = Yf[:, [col[k] for k in cl]], Vf[:, [col[k] for k in cl]]
            Mc = Yc.conj().T @ Vc                    # Y_cᴴ V_c (diagonal up to round-off)
            E = np.linalg.solve(Mc, blkS.reshape(m, -1)).reshape(m, m, -1)
            found.append((cl, Cluster(lam[cl], E)))
        return found

    # -- a design point ---------------------------------------------------------------------------------
    def point(self, x: np.ndarray, gradients: bool = True, us: dict | None = None) -> Point | None:
        """Every row of every scenario at ``x`` (None: no operating point in some scenario); with ``gradients``
        the first-order data of the rows within the window, computed when :attr:`Point.window` or
        :attr:`Point.clusters` is first read (without: none)."""
        t0 = time.perf_counter()
        self.evaluations += 1
        x = np.asarray(x, float)
        f, df = self.f_fun(x)
        rows, pending, new_us, breaches, meets = [], [], {}, [], []
        for s in self.scenarios:
            u0 = (us or {}).get(s.name, s.u)
            res = self._scenario(s, x, u0, False)
            if res is None:
                return None
            new_us[s.name] = res["u"]
            mine, row_of = [], {}
            for kind, val, k in res["rows"]:
                fld = "constraints.min_decay_rate" if kind == "decay" else "constraints.min_damping_ratio"
                row = Row(s.name, kind, float(val), f"{fld} in scenario {s.name!r}", -1, -1)
                mine.append(row)
                row_of.setdefault(k, []).append(row)
            rows += mine
            if gradients:
                pending.append((mine, row_of, res["gradients"]))
            if "breach" in res and any(r.value > 0 for r in mine):
                breaches.append(res["breach"])
            meets.append(res.get("meets", lambda: False))
        worst = max((r.value for r in rows), default=-math.inf)
        pt = Point(x, float(f), np.asarray(df, float).ravel(), rows, worst, new_us, time.perf_counter() - t0,
                   pending, self.window, breaches, meets)
        if not gradients:
            pt._clusters, pt._window = [], []
        return pt

    # -- the driver's evidence: the exact measure of the verification on this evaluator's operating points --
    def worst(self, x: np.ndarray) -> tuple[float, str, str, float]:
        """``(worst relative margin, constraint field, scenario, value reached)`` at ``x``, the measure of
        :func:`lvmg_design.design.problems._worst` (``analyze`` in this network model, then
        :func:`lvmg_design.constraints.evaluate` and ``relative_margins``) computed on this evaluator's
        power flow and linearisation: the same dense modal analysis (:func:`lvmg_design.modal.analyse`),
        spectrum check and accuracy resolution (:func:`lvmg_design.accuracy.resolve_modal`) of the same
        ``A_r``, without building the model's CasADi functions again for every spec (tested to agree with
        ``analyze``: tests/test_design_modal.py)."""
        key = np.asarray(x, float).tobytes()
        hit = self._exact.get(key)
        if hit is None:
            hit = self._worst(np.asarray(x, float))
            if len(self._exact) > 256:
                self._exact.clear()
            self._exact[key] = hit
        return hit

    def _worst(self, x: np.ndarray) -> tuple[float, str, str, float]:
        from types import SimpleNamespace

        from ...accuracy import resolve_modal
        from ...certify import Worst
        from ...constraints import evaluate, relative_margins
        from ...errors import IllConditioned, SolverFailure
        from ...linear import StateMatrix
        from ...modal import ModalResult, analyse
        from ...safety import check_spectrum

        c, sysm = self.c, self.spec.system
        worst = (math.inf, "", "", math.nan)
        for s in self.scenarios:
            lin = self._linearise(s, x, s.u)
            if lin is not None and not self._in_band(s, lin.u):
                lin = None
            if lin is None:
                return (-math.inf, "operating point (no power-flow solution within the voltage band)", s.name,
                        math.nan)
            sm = StateMatrix.with_structural_zero(lin.A, self.mdl.state_names(s.net, s.lay), lin.v0, ref=s.lay.N)
            if self.classes:                     # NetworkFleetModel.linearise: plus the differential blocks
                sm = self._class_state_matrix(s, sm, lin.u, x)
            try:                                 # as lvmg_design.analysis.analyze_scenario
                md = self.mdl.modal(sm, False) if self.classes else analyse(sm, False)
                eig = [m.eigenvalue for m in md.eigenvalues]
                same = all(m.multiplicity == 1 for m in md.eigenvalues) and len(eig) == sm.A.shape[0]
                check_spectrum(eig, sm.A if same else None, s.name)
                if same and type(md) is ModalResult:
                    md = resolve_modal(sm, md, self.spec, s.name)
            except SolverFailure as exc:         # IllConditioned: no verdict (certify.Worst.undecided)
                return Worst(-math.inf, f"operating point ({exc})", s.name, math.nan,
                             undecided=isinstance(exc, IllConditioned))
            res = SimpleNamespace(modal=md, op=None, state_matrix=sm, name=s.name)
            chk = evaluate(res, c, sysm.E_s, sysm.w_s)
            for k, rel in relative_margins(chk.margins, c).items():
                if rel < worst[0]:
                    worst = (rel, _FIELD_OF[k], s.name, _reached(k, chk, md))
        return worst

    def _in_band(self, s: _Scenario, u: np.ndarray) -> bool:
        """The DG and node voltages of the power-flow solution ``u`` lie within
        :data:`lvmg_design.safety.VOLTAGE_BAND` (``safety.check_operating_point``: no verdict outside it)."""
        from ...safety import VOLTAGE_BAND

        lp = s.lay_pf
        N, K = lp.N, lp.K
        v = np.hypot(u[2 * N + 1:2 * N + 1 + K], np.concatenate([[0.0], u[2 * N + 1 + K:2 * N + 2 * K]]))
        lo, hi = (b * self.spec.system.nominal_voltage for b in VOLTAGE_BAND)
        return bool(np.all((lo <= u[:N]) & (u[:N] <= hi)) and np.all((lo <= v) & (v <= hi)))

    def _class_state_matrix(self, s: _Scenario, sm, u: np.ndarray, x: np.ndarray):
        """:class:`lvmg_design.models.network_fleet.NetworkFleetStateMatrix` of the class network at ``u``."""
        from ...models.network_fleet import DifferentialBlock, NetworkFleetStateMatrix

        blocks = []
        vec = np.asarray(s.F_diff(u, x)[0], float).ravel() if s.diff else None
        for d in s.diff or ():
            n_d = len(d.states)
            A_d = vec[d.at:d.at + n_d * n_d].reshape(n_d, n_d, order="F")
            blocks.append(DifferentialBlock(name=d.name, A=A_d, states=d.states, count=d.count))
        return NetworkFleetStateMatrix(A=sm.A, A_r=sm.A_r, states=sm.states, reduced_states=sm.reduced_states,
                                       null_vector=sm.null_vector, ref=sm.ref, counts=self.mdl.counts,
                                       differential=tuple(blocks))

    def margin(self, x: np.ndarray) -> float | None:
        """Smallest relative margin at ``x`` (``problems._rel_margin``'s measure; None: no operating point).

        Where the decoupled rows of :meth:`point` put it farther than :data:`EXACT_BAND` from zero they
        decide its sign alone (they agree with the whole matrix's eigenvalues to ~1e-3 relative: module
        docstring of :func:`solve`); nearer, a violated row whose eigenvalue's error bound supports the
        violation (:meth:`Point.supported_breach`) decides it too (the 1 % steps of the evidence: measured at
        50 DGs, 12 of 50 steps fell in the band, 0.62 s each in the exact measure against ~0.07 s), and so does
        a point whose rows all meet their floors by more than their bounds allow to doubt, within the voltage
        band (:meth:`Point.supported_meets`: the feasible side of the polish and the brackets); otherwise the
        exact measure of :meth:`worst` is returned.

        Remembered per ``x`` (as the exact measure is): the rows' values depend on the warm starts of the power
        flow and the decoupling by ~1e-8 of a natural size (measured on the 4-DG bus, within the bounds), and a
        search that compares a point with its target twice must get the same answer."""
        x = np.asarray(x, float)
        key = x.tobytes()
        if key in self._margins:
            return self._margins[key]
        pt = self.point(x, gradients=False)
        if pt is not None and (abs(pt.worst) > EXACT_BAND or (pt.worst > 0 and pt.supported_breach())
                               or (pt.worst <= 0 and pt.supported_meets())):
            m = -pt.worst
        else:
            w = self.worst(x)[0]
            m = None if w == -math.inf else w
        if len(self._margins) > 256:
            self._margins.clear()
        self._margins[key] = m
        return m

    def accept(self, pt: Point) -> None:
        """Warm start of the next power flows from this point."""
        for s in self.scenarios:
            s.u = pt.us[s.name]


def _reached(key: str, chk, md) -> float:
    """The value a worst margin reached: ``min ζ`` of the modes under the damping floor (the critical mode of
    ``chk`` where damping binds: :func:`lvmg_design.constraints.evaluate` takes the same minimum, so
    :func:`~lvmg_design.constraints.damping_modes` is not computed twice), else ``min(−Re λ)``."""
    if key == "damping (-)":
        return float(chk.critical["damping_ratio"])
    return -max(m.re for m in md.modes)


def mode_rows(lam: np.ndarray, c, damped) -> list[tuple[str, float, int]]:
    """``[(kind, value, mode index)]``: a decay row on every mode with ``Im λ ≥ 0`` (one member of each
    conjugate pair) and a damping row on the modes ``damped`` (indices, ``Im λ < 0``), normalised as
    :func:`lvmg_design.constraints.relative_margins` (the values of :func:`_row_of`)."""
    sig_n, zeta_n = max(c.min_decay_rate, 1.0), max(c.min_damping_ratio, 0.05)
    rows = [("decay", (lam[k].real + c.min_decay_rate) / sig_n, k) for k in np.flatnonzero(lam.imag >= 0)]
    if c.min_damping_ratio > 0:
        rows += [("damping", (c.min_damping_ratio + lam[k].real / abs(lam[k])) / zeta_n, k) for k in damped]
    return rows


def _row_of(kind: str, mu: complex, c) -> tuple[float, complex]:
    """Row value at eigenvalue ``mu`` and its derivative with respect to ``mu`` (as ``∂/∂Re + j∂/∂Im``)."""
    if kind == "decay":
        s = max(c.min_decay_rate, 1.0)
        return (mu.real + c.min_decay_rate) / s, complex(1.0 / s, 0.0)
    zn = max(c.min_damping_ratio, 0.05)
    a, b = mu.real, mu.imag
    r = abs(mu)
    zeta = -a / r
    # dζ/da = −1/r + a²/r³ = −b²/r³, dζ/db = a·b/r³
    return (c.min_damping_ratio - zeta) / zn, complex(b * b / r**3, -a * b / r**3) / zn
