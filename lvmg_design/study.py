"""Monte Carlo studies over the spec's ``tolerances`` (``lvmg-design study``).

Every path of ``spec.tolerances`` (``dgs.*.coupling.Z: 0.1``) names one or more
fields; each matched field gets its own factor ``1 + u``, ``u`` uniform in
``[−t, t]``, drawn per sample. A DG with ``count > 1`` is one field: the class
varies as a whole (its units stay identical, so the exact class aggregation of
:mod:`lvmg_design.aggregate` applies to every sample).

Samples are evaluated in vectorised batches: the analytic equilibrium (15)-(20),
the structured state matrix (24)-(30) and LAPACK eigenvalues of a stack of
reduced matrices, all over a leading sample axis. Samples whose analytic
equilibrium is infeasible fall back to the exact equilibrium (A4), one by one,
when ``analysis.equilibrium`` is ``auto``. The factors are drawn once, up front,
from ``numpy.random.default_rng(seed)``, and cut into batches of a fixed size, so
a local run and a run on a Dask cluster evaluate the very same batches and give
identical numbers.

A spec the batched models do not take (a ``secondary`` block, a load with a voltage
characteristic, a tolerance on ``loads.*.model.*``: :func:`needs_per_sample`) is evaluated sample
by sample through the exact path of ``check`` (build the model, analyse, margins of
:func:`lvmg_design.constraints.evaluate`), in the same fixed batches (:func:`_per_sample_batch`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .core import Result
from .dynamics import INNER_KINDS
from .errors import InfeasibleOperatingPoint, SpecError
from .modal import damping_ratio
from .paths import Quoted, is_wildcard, join_path, split_path
from .spec import Spec

#: samples per batch (fixed, so that local and distributed runs cut the same batches)
BATCH = 500
#: samples per batch of a network model (evaluated one by one: smaller batches spread over workers)
NETWORK_BATCH = 20

_DG_FIELDS = ("m", "n", "coupling.Z", "coupling.theta", "coupling.R", "coupling.L", "coupling.X")
#: inner-loop fields (``--model detailed`` only; the names of :data:`lvmg_design.dynamics.INNER_KINDS`)
_INNER_FIELDS = tuple(f"inner.{k}" for k in INNER_KINDS)
_LOAD_FIELDS = ("R", "X", "L", "P", "Q")
#: the fields of a grid-following unit a study varies (the per-sample path only: :func:`needs_per_sample`)
_GFL_FIELDS = ("P", "Q", "rating", "pll.kp", "pll.ki", "current.kp", "current.ki", "support.m", "support.n",
               "voltage_filter_cutoff", "Lf", "rLf", "Cf")
#: a load model's shares and exponents (the per-sample path only: :func:`needs_per_sample`)
_LOAD_MODEL_FIELDS = ("model.z", "model.i", "model.p", "model.np", "model.nq")


@dataclass(frozen=True)
class Varied:
    """One toleranced field: ``kind`` ``dg``, ``load`` or ``gfl``, index of the item, field name."""

    path: str                 # the item's own path, e.g. dgs.DG1.coupling.Z
    kind: str
    index: int
    field: str
    tolerance: float
    nominal: float            # SI value in the spec


def varied_fields(spec: Spec) -> list[Varied]:
    """Expand ``spec.tolerances`` into one entry per matched field (order: spec order).

    Raises
    ------
    SpecError
        A path the vectorised study cannot vary (named with its field path).
    """
    out: list[Varied] = []
    problems = []
    for path, tol in spec.tolerances.items():
        parts = split_path(path)
        head, sel, rest = parts[0], parts[1] if len(parts) > 1 else "", ".".join(parts[2:])
        if head == "dgs" and rest in _DG_FIELDS + _INNER_FIELDS:
            items = [(i, d.name) for i, d in enumerate(spec.dgs) if is_wildcard(sel) or sel == d.name]
            kind = "dg"
        elif head == "loads" and rest in _LOAD_FIELDS + _LOAD_MODEL_FIELDS:
            items = [(i, ld.name) for i, ld in enumerate(spec.loads) if is_wildcard(sel) or sel == ld.name]
            kind = "load"
        elif head == "gfls" and rest in _GFL_FIELDS:
            items = [(i, g.name) for i, g in enumerate(spec.gfls) if is_wildcard(sel) or sel == g.name]
            kind = "gfl"
        else:
            problems.append((f"tolerances.{path}", "study varies dgs.*.{" + ",".join(_DG_FIELDS + _INNER_FIELDS)
                             + "}, loads.*.{" + ",".join(_LOAD_FIELDS) + "} and gfls.*.{"
                             + ",".join(_GFL_FIELDS) + "}"))
            continue
        for i, name in items:
            item_path = join_path([head, Quoted(name), *parts[2:]])
            (value,) = spec.get(item_path)
            out.append(Varied(item_path, kind, i, rest, float(tol), float(value)))
    if problems:
        raise SpecError(problems)
    return out


# -- the problem shipped to every batch (plain arrays: cheap to pickle) ---------------------


@dataclass(frozen=True)
class Problem:
    """Everything a batch needs, as plain numbers and arrays (picklable for Dask)."""

    names: tuple[str, ...]
    counts: np.ndarray
    R: np.ndarray             # per class, coupling at w_n
    X: np.ndarray
    m: np.ndarray
    n: np.ndarray
    w_f: np.ndarray
    loads: tuple[tuple[str, float, float], ...]   # ("Z", R, X) or ("S", P, Q) per load
    scenarios: tuple[tuple[str, float], ...]
    p: float
    V_n: float
    E_s: float
    w_s: float
    w_n: float
    equilibrium: str
    min_decay: float
    min_damping: float
    max_freq: float | None
    max_volt: float | None
    varied: tuple[Varied, ...]
    model: str = "simplified"        # the fidelity evaluated
    spec: Spec | None = None         # the nominal spec (network models, per-sample path)
    per_sample: bool = False         # every sample through check's exact path (needs_per_sample)


#: the fidelities ``study`` evaluates (``--model``)
STUDY_MODELS = ("simplified", "network-static", "network-dynamic", "detailed")


def problem_of(spec: Spec, equilibrium: str | None = None, model: str | None = None) -> Problem:
    """The plain-array problem of a study of ``spec`` with ``model`` (default ``analysis.model``)."""
    from .aggregate import class_bus

    name = model or spec.analysis.model
    if name not in STUDY_MODELS:
        field = "model" if model else "analysis.model"
        raise SpecError([(field, f"study evaluates {', '.join(STUDY_MODELS)}; not {name!r}")])
    varied = tuple(varied_fields(spec))
    # the simplified batch's common bus has no GFL injections: per sample, as check (docs/gfl.md)
    per_sample = needs_per_sample(spec, name)
    if per_sample:
        _check_share_box(spec, varied)
    inner = [v for v in varied if v.field.startswith("inner.")]
    if inner and name != "detailed":
        raise SpecError([(f"tolerances.{inner[0].path}", f"an inner-loop tolerance needs --model detailed "
                          f"(the {name} model has no inner loops)")])
    bus, counts = class_bus(spec)
    z = bus.Z * np.exp(1j * bus.theta)
    s = spec.system
    loads = []
    for ld in spec.loads:
        if ld.P is not None or ld.Q is not None:
            loads.append(("S", ld.P or 0.0, ld.Q or 0.0))
        else:
            x = ld.X if ld.X is not None else s.nominal_frequency * (ld.L or 0.0)
            loads.append(("Z", ld.R or 0.0, x))
    c = spec.constraints
    return Problem(
        names=bus.names, counts=counts, R=z.real.copy(), X=z.imag.copy(), m=bus.m, n=bus.n, w_f=bus.w_f,
        loads=tuple(loads), scenarios=tuple((sc.name, sc.load_scale) for sc in spec.scenarios),
        p=s.p, V_n=s.nominal_voltage, E_s=s.E_s, w_s=s.w_s, w_n=s.nominal_frequency,
        equilibrium=equilibrium or spec.analysis.equilibrium, min_decay=c.min_decay_rate,
        min_damping=c.min_damping_ratio, max_freq=c.max_frequency_deviation,
        max_volt=c.max_voltage_deviation, varied=varied,
        model=name, spec=spec if name != "simplified" or per_sample else None, per_sample=per_sample,
    )


def needs_per_sample(spec: Spec, model: str | None = None) -> bool:
    """True when the batched models cannot evaluate ``spec``: a ``secondary`` block, a load with a
    voltage characteristic (``loads[].model`` other than constant impedance), or a tolerance on a
    load model's share or exponent (``loads.L1.model.p``); with grid-following units (``gfls``), the
    simplified model (its batches have no GFL injections), a tolerance on a GFL field (the network
    batches vary DG and load fields only) or an unknown ``model`` (None). Such a study evaluates
    every sample through the exact path ``check`` takes (:func:`_per_sample_batch`)."""
    if spec.secondary is not None or any(not ld.is_impedance for ld in spec.loads):
        return True
    if spec.gfls and (model in (None, "simplified") or any(split_path(p)[0] == "gfls" for p in spec.tolerances)):
        return True
    return any(split_path(p)[0] == "loads" and len(split_path(p)) > 2 and split_path(p)[2] == "model"
               for p in spec.tolerances)


def _check_share_box(spec: Spec, varied: tuple[Varied, ...]) -> None:
    """``SpecError`` naming the tolerance when a corner of the box leaves a load model invalid.

    The shares follow the path setter (:func:`lvmg_design.spec._load_model_with`): ``z = 1 − i − p``
    after ``p`` or ``i``, ``p`` after ``z``. Each share is multilinear in the factors of one load,
    so its extremes over the box are at the vertices: every vertex of every load's varied model
    fields is tried (at most 2⁵) before any sample is drawn.
    """
    import itertools

    by_load: dict[int, list[Varied]] = {}
    for v in varied:
        if v.kind == "load" and v.field.startswith("model."):
            by_load.setdefault(v.index, []).append(v)
    for fields in by_load.values():
        for signs in itertools.product((-1.0, 1.0), repeat=len(fields)):
            sp = spec
            try:
                for v, sg in zip(fields, signs, strict=True):
                    sp = sp.scale(v.path, 1.0 + sg * v.tolerance)
            except SpecError as exc:
                names = ", ".join(f"tolerances.{v.path}" for v in fields)
                why = "; ".join(f"{f}: {m}" for f, m in exc.problems) if hasattr(exc, "problems") else str(exc)
                raise SpecError([(f"tolerances.{fields[0].path}", f"a corner of the box of {names} "
                                  f"gives an invalid load model ({why})")]) from None


def draw_factors(problem: Problem, samples: int, seed: int) -> np.ndarray:
    """Factors ``1 + u`` (``samples × fields``), ``u`` uniform in ``[−t, t]`` per field."""
    rng = np.random.default_rng(seed)
    tol = np.array([v.tolerance for v in problem.varied])
    u = rng.uniform(-1.0, 1.0, size=(samples, tol.size))
    return 1.0 + u * tol


# -- one batch ----------------------------------------------------------------------------------


def _parameters(problem: Problem, factors: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample class arrays ``(K, C)`` and load admittance terms after applying the factors.

    The factors act in the order of the tolerances, as :meth:`Spec.scale` would act on the
    spec: ``Z`` keeps θ, ``θ`` keeps ``Z``, ``R`` keeps ``L`` (``X``), ``L``/``X`` keep ``R``.
    ``inner`` holds the factors of the inner-loop fields (``Kiv`` …, ``(K, C)``; only those varied).
    """
    K = factors.shape[0]
    R = np.tile(problem.R, (K, 1))
    X = np.tile(problem.X, (K, 1))
    m = np.tile(problem.m, (K, 1))
    n = np.tile(problem.n, (K, 1))
    loads = [(kind, np.full(K, a), np.full(K, b)) for kind, a, b in problem.loads]
    inner: dict[str, np.ndarray] = {}
    for j, v in enumerate(problem.varied):
        f = factors[:, j]
        if v.field.startswith("inner."):
            key = v.field[len("inner."):]
            inner.setdefault(key, np.ones((K, problem.counts.size)))[:, v.index] *= f
        elif v.kind == "dg":
            i = v.index
            if v.field == "m":
                m[:, i] *= f
            elif v.field == "n":
                n[:, i] *= f
            elif v.field == "coupling.Z":
                R[:, i] *= f
                X[:, i] *= f
            elif v.field == "coupling.theta":
                Z, th = np.hypot(R[:, i], X[:, i]), np.arctan2(X[:, i], R[:, i]) * f
                R[:, i], X[:, i] = Z * np.cos(th), Z * np.sin(th)
            elif v.field == "coupling.R":
                R[:, i] *= f
            else:                                   # coupling.L or coupling.X: the reactance at w_n
                X[:, i] *= f
        else:
            kind, a, b = loads[v.index]
            if v.field in ("R", "P"):
                a = a * f
            else:
                b = b * f
            loads[v.index] = (kind, a, b)
    Y = np.zeros(K, dtype=complex)
    for kind, a, b in loads:
        Y += (a - 1j * b) / (problem.p * problem.V_n**2) if kind == "S" else 1.0 / (a + 1j * b)
    return {"Z": np.hypot(R, X), "theta": np.arctan2(X, R), "m": m, "n": n, "Y": Y, "loads": loads,
            "inner": inner}


def _bus(problem: Problem, par: dict, rows, load_scale: float, scenario: str):
    from .models.simplified import CommonBus

    Y = load_scale * par["Y"][rows]
    return CommonBus(
        names=problem.names, Z=par["Z"][rows], theta=par["theta"][rows], m=par["m"][rows], n=par["n"][rows],
        w_f=problem.w_f, p=problem.p, V_n=problem.V_n, E_s=problem.E_s, w_s=problem.w_s, w_n=problem.w_n,
        G_L=Y.real[..., None] if np.ndim(Y) else Y.real, B_L=-Y.imag[..., None] if np.ndim(Y) else -Y.imag,
        scenario=scenario,
    )


def evaluate_batch(problem: Problem, factors: np.ndarray) -> dict[str, np.ndarray]:
    """Margins of every sample of a batch at every scenario (pure: the same input, the same output).

    Returns arrays ``(K, S)`` per quantity (S scenarios): ``abscissa`` (largest Re λ of the
    reduced model and differential modes, 1/s), ``crit_im`` (its Im λ, rad/s), ``zeta``
    (smallest damping ratio), the margins of :func:`lvmg_design.constraints.evaluate`
    (``decay``, ``damping``, ``frequency``, ``voltage``; NaN where not constrained),
    ``feasible`` and ``exact`` (equilibrium used).
    """
    from .models.simplified import structural_vector

    if problem.per_sample:
        return _per_sample_batch(problem, factors)
    if problem.model != "simplified":
        return _network_batch(problem, factors)
    K, C = factors.shape[0], problem.counts.size
    S = len(problem.scenarios)
    par = _parameters(problem, factors)
    out = {k: np.full((K, S), np.nan) for k in ("abscissa", "crit_im", "zeta", "decay", "damping",
                                                  "frequency", "voltage", "w_e")}
    out["feasible"] = np.zeros((K, S), dtype=bool)
    out["exact"] = np.zeros((K, S), dtype=bool)
    has_diff = problem.counts > 1
    v = structural_vector(C)
    with np.errstate(invalid="ignore"):                     # (17) outside [-1, 1]: flagged below
        for s, (scen, load_scale) in enumerate(problem.scenarios):
            _scenario(problem, par, s, scen, load_scale, out, has_diff, v)
    return out


def _scenario(problem: Problem, par: dict, s: int, scen: str, load_scale: float, out: dict,
              has_diff: np.ndarray, v: np.ndarray) -> None:
    from .aggregate import class_analytic, class_exact, rank_two, reduce_batch
    from .safety import in_voltage_band

    K, C = par["m"].shape
    rows = np.arange(K)
    bus = _bus(problem, par, rows, load_scale, scen)
    eq = class_analytic(bus, problem.counts)
    arg = eq["acos_arg"]
    ok = np.all(np.abs(arg) <= 1.0, axis=1)
    P, Q, E = eq["P"], eq["Q"], eq["E"]
    V_L = np.full((K, 1), problem.V_n)
    w_e = np.asarray(eq["w_e"])[:, 0]
    E_droop = eq["E_droop"]
    if problem.equilibrium == "analytic":
        todo = np.array([], dtype=int)
    elif problem.equilibrium == "exact":
        todo = rows
    else:
        todo = np.flatnonzero(~ok)
    P, Q, E, E_droop = (np.array(a, dtype=float) for a in (P, Q, E, E_droop))
    for k in todo:
        try:
            ex = class_exact(_bus(problem, par, k, load_scale, scen), problem.counts)
        except InfeasibleOperatingPoint:
            ok[k] = False
            continue
        ok[k] = True
        out["exact"][k, s] = True
        P[k], Q[k], E[k], E_droop[k] = ex["P"], ex["Q"], ex["E"], ex["E_droop"]
        V_L[k, 0], w_e[k] = ex["V_L"], float(np.asarray(ex["w_e"]).ravel()[0])
    # a physical point only (lvmg_design.safety): the trivial root V_L ≈ 0 counts as infeasible
    ok &= in_voltage_band(np.concatenate([V_L, E], axis=1), problem.V_n, axis=1)
    good = np.flatnonzero(ok)
    out["feasible"][:, s] = ok
    if good.size == 0:
        return
    gbus = _bus(problem, par, good, load_scale, scen)
    rt = rank_two(P[good], Q[good], E[good], V_L[good], gbus, problem.counts)
    lam = np.linalg.eigvals(reduce_batch(rt.dense(), v, C))        # (G, 3C − 1)
    if has_diff.any():
        lam = np.concatenate([lam, np.linalg.eigvals(rt.D[:, has_diff]).reshape(len(good), -1)], axis=1)
    idx = np.argmax(lam.real, axis=1)
    crit = lam[np.arange(len(good)), idx]
    zeta = damping_ratio(lam)
    out["abscissa"][good, s] = crit.real
    out["crit_im"][good, s] = np.abs(crit.imag)
    out["zeta"][good, s] = zeta.min(axis=1)
    out["decay"][good, s] = -crit.real - problem.min_decay
    out["damping"][good, s] = zeta.min(axis=1) - problem.min_damping
    out["w_e"][good, s] = w_e[good]
    if problem.max_freq is not None:
        out["frequency"][good, s] = problem.max_freq - np.abs(w_e[good] - problem.w_s)
    if problem.max_volt is not None:
        out["voltage"][good, s] = problem.max_volt - np.max(np.abs(E_droop[good] - problem.E_s), axis=1)


_NETWORK_CACHE: dict[int, tuple[Problem, Any]] = {}


def _network_evaluator(problem: Problem):
    """The :class:`NetworkBatch` of ``problem``, built once per process (local run or Dask worker)."""
    from .models.network_batch import DetailedBatch, NetworkBatch

    hit = _NETWORK_CACHE.get(id(problem))
    if hit is None or hit[0] is not problem:
        _NETWORK_CACHE.clear()
        if problem.model == "detailed":
            ev = DetailedBatch(problem.spec)
        elif any(c > 1 for c in problem.counts):      # classes: the class network (models/network_fleet_batch.py)
            from .models.network_fleet_batch import ClassNetworkBatch

            ev = ClassNetworkBatch(problem.spec, problem.model)
        else:
            ev = NetworkBatch(problem.spec, problem.model)
        hit = (problem, ev)
        _NETWORK_CACHE[id(problem)] = hit
    return hit[1]


def sample_spec(problem: Problem, factors: np.ndarray) -> Spec:
    """The spec of one sample: every varied field times its factor, in the order of the tolerances."""
    spec = problem.spec
    for v, f in zip(problem.varied, factors, strict=True):
        spec = spec.scale(v.path, float(f))
    return spec


def _network_batch(problem: Problem, factors: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`evaluate_batch` for the network models: compiled parametric functions per sample.

    ``fallback`` counts the samples and scenarios the full model evaluated (Newton from the
    nominal power flow did not reach the high-voltage solution).
    """
    from .models.network_batch import margins

    ev = _network_evaluator(problem)
    K, S = factors.shape[0], len(problem.scenarios)
    keys = ("abscissa", "crit_im", "zeta", "decay", "damping", "frequency", "voltage", "w_e")
    out = {k: np.full((K, S), np.nan) for k in keys}
    out["feasible"] = np.zeros((K, S), dtype=bool)
    out["exact"] = np.zeros((K, S), dtype=bool)
    out["fallback"] = np.zeros((K, S), dtype=bool)
    par = _parameters(problem, factors)
    for k in range(K):
        for s in range(S):
            res = ev.evaluate(s, ev.parameter_vector(s, par, k))
            if res is None:
                out["fallback"][k, s] = True
                res = ev.evaluate_spec(sample_spec(problem, factors[k]), s)
            if res is None:
                continue
            out["feasible"][k, s] = True
            for key, value in margins(res, problem).items():
                out[key][k, s] = value
    return out


def _per_sample_batch(problem: Problem, factors: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`evaluate_batch` through the exact per-sample path of ``check``.

    Each sample's spec (:func:`sample_spec`) is built (:func:`lvmg_design.models.build_model`),
    every scenario analysed (:func:`lvmg_design.analysis.analyze_scenario`) and its margins taken
    by :func:`lvmg_design.constraints.evaluate`, the functions ``check`` calls: the verdict of a
    sample is the verdict ``check`` gives its spec. Used for the specs the batched models do not
    take (:func:`needs_per_sample`): secondary loops, voltage-dependent loads, GFL units. A sample whose
    operating point does not exist (or is refused by :mod:`lvmg_design.safety`) is infeasible,
    as ``check`` exits 1 on it. ``exact`` is True where the simplified model used the exact equilibrium.
    """
    from .analysis import analyze_scenario
    from .constraints import evaluate
    from .models import build_model

    K, S = factors.shape[0], len(problem.scenarios)
    keys = ("abscissa", "crit_im", "zeta", "decay", "damping", "frequency", "voltage", "w_e")
    out = {k: np.full((K, S), np.nan) for k in keys}
    out["feasible"] = np.zeros((K, S), dtype=bool)
    out["exact"] = np.zeros((K, S), dtype=bool)
    for k in range(K):
        spec = sample_spec(problem, factors[k])
        try:
            mdl = build_model(spec, problem.model, problem.equilibrium)
        except InfeasibleOperatingPoint:
            continue
        for s, sc in enumerate(spec.scenarios):
            try:
                with np.errstate(invalid="ignore"):      # acos outside [-1, 1] under auto: exact follows
                    res = analyze_scenario(mdl, sc, participation=False)
            except InfeasibleOperatingPoint:
                continue
            chk = evaluate(res, spec.constraints, spec.system.E_s, spec.system.w_s, spec=spec)
            crit = res.modal.critical
            out["feasible"][k, s] = True
            out["exact"][k, s] = res.op.method == "exact"
            out["abscissa"][k, s] = crit.re
            out["crit_im"][k, s] = abs(crit.im)
            out["decay"][k, s] = chk.margins["decay (1/s)"]
            out["damping"][k, s] = chk.margins["damping (-)"]
            out["zeta"][k, s] = chk.margins["damping (-)"] + problem.min_damping
            out["w_e"][k, s] = res.op.w_e
            for key in ("frequency", "voltage"):
                if _MARGINS[key] in chk.margins:
                    out[key][k, s] = chk.margins[_MARGINS[key]]
    return out


# -- the study ------------------------------------------------------------------------------------


_MARGINS = {"decay": "decay (1/s)", "damping": "damping (-)", "frequency": "frequency (rad/s)",
            "voltage": "voltage (V)"}


@dataclass(frozen=True, repr=False)
class StudyResult(Result):
    """A Monte Carlo study: per-sample factors and margins, the pass probability, the worst case."""

    main_table = "Study"

    name: str
    samples: int
    seed: int
    scheduler: str | None
    problem: Problem
    factors: np.ndarray
    values: dict[str, np.ndarray]
    passed: np.ndarray               # (K,) every scenario meets every constraint
    relative: np.ndarray             # (K,) smallest margin / its natural scale, over scenarios
    notes: tuple[str, ...] = field(default_factory=tuple)

    def text(self) -> str:
        """The text ``lvmg-design`` prints for this result (also ``str(result)``)."""
        from .text import study_text

        return study_text(self)

    def brief(self) -> dict:
        return {"name": self.name, "samples": self.samples, "seed": self.seed,
                "probability": round(self.probability, 6)}

    @property
    def probability(self) -> float:
        return float(self.passed.mean())

    def interval(self, z: float = 1.96) -> tuple[float, float]:
        """Wilson score interval of the pass probability (95 % for z = 1.96)."""
        n, p = self.samples, self.probability
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return max(0.0, centre - half), min(1.0, centre + half)

    @property
    def worst(self) -> int:
        """Index of the sample with the smallest relative margin (infeasible samples first)."""
        return int(np.argmin(self.relative))

    def sample_dict(self, k: int) -> dict[str, Any]:
        factors = {v.path: float(self.factors[k, j]) for j, v in enumerate(self.problem.varied)}
        out: dict[str, Any] = {"sample": k, "pass": bool(self.passed[k]), "relative_margin": float(self.relative[k]),
                               "factors": factors, "scenarios": []}
        for s, (scen, _) in enumerate(self.problem.scenarios):
            feasible = bool(self.values["feasible"][k, s])
            method = "exact" if self.values["exact"][k, s] else "analytic"
            row: dict[str, Any] = {"name": scen, "feasible": feasible,
                                   "equilibrium_method": method if self.problem.model == "simplified" else "power-flow"}
            if feasible:
                row["critical"] = {"re": float(self.values["abscissa"][k, s]),
                                   "im": float(self.values["crit_im"][k, s])}
                row["min_damping_ratio"] = float(self.values["zeta"][k, s])
                row["margins"] = {label: float(self.values[key][k, s]) for key, label in _MARGINS.items()
                                  if not np.isnan(self.values[key][k, s])}
            out["scenarios"].append(row)
        return out

    def to_dict(self, per_sample: bool = True) -> dict[str, Any]:
        lo, hi = self.interval()
        doc = {
            "name": self.name, "model": self.problem.model, "samples": self.samples, "seed": self.seed,
            "scheduler": self.scheduler,
            "tolerances": {v.path: v.tolerance for v in self.problem.varied},
            "probability": self.probability, "probability_ci95": [lo, hi],
            "passed": int(self.passed.sum()), "failed": int((~self.passed).sum()),
            "infeasible": int((~self.values["feasible"].all(axis=1)).sum()),
            "worst": self.sample_dict(self.worst),
            "notes": list(self.notes),
        }
        if per_sample:
            doc["table"] = self.rows()
        return doc

    def rows(self, start: int = 0, stop: int | None = None) -> list[dict[str, Any]]:
        """One flat row per sample (samples ``start`` to ``stop``, default all), units in the keys."""
        rows = []
        for k in range(start, min(self.samples, self.samples if stop is None else stop)):
            row: dict[str, Any] = {"sample": k}
            for j, v in enumerate(self.problem.varied):
                row[f"{v.path} factor (-)"] = float(self.factors[k, j])
            for s, (scen, _) in enumerate(self.problem.scenarios):
                row[f"{scen}: Re λ critical (1/s)"] = _f(self.values["abscissa"][k, s])
                row[f"{scen}: Im λ critical (rad/s)"] = _f(self.values["crit_im"][k, s])
                row[f"{scen}: min damping ratio ζ (-)"] = _f(self.values["zeta"][k, s])
                row[f"{scen}: frequency (rad/s)"] = _f(self.values["w_e"][k, s])
            row["relative margin (-)"] = float(self.relative[k])
            row["pass"] = bool(self.passed[k])
            rows.append(row)
        return rows

    def tables(self) -> dict[str, Any]:
        import pandas as pd

        lo, hi = self.interval()
        summary = pd.DataFrame([{
            "model": self.problem.model, "samples (-)": self.samples, "seed (-)": self.seed,
            "passed (-)": int(self.passed.sum()),
            "probability (-)": self.probability, "95 % low (-)": lo, "95 % high (-)": hi,
            "worst sample (-)": self.worst, "worst relative margin (-)": float(self.relative[self.worst]),
        }])
        return {"Summary": summary, "Study": pd.DataFrame(self.rows())}


def _f(x: float) -> float | None:
    return None if np.isnan(x) else float(x)


def combine_margins(problem: Problem, values: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pass flags and smallest relative margins (as :func:`lvmg_design.constraints.evaluate`)."""
    from .constraints import margin_scale
    from .spec import Constraints

    c = Constraints(min_decay_rate=problem.min_decay, min_damping_ratio=problem.min_damping,
                    max_frequency_deviation=problem.max_freq, max_voltage_deviation=problem.max_volt)
    feasible = values["feasible"]
    ok = feasible & (values["abscissa"] < 0)
    scaled = []
    for key, label in _MARGINS.items():
        mg = values[key]
        limit = {"frequency": problem.max_freq, "voltage": problem.max_volt}.get(key, 0.0)
        if limit is None:
            continue
        ok &= feasible & (np.nan_to_num(mg, nan=-1.0) >= 0)
        scaled.append(mg / margin_scale(label, c))
    rel = np.where(feasible, np.min(np.stack(scaled), axis=0), -np.inf)
    return ok.all(axis=1), rel.min(axis=1)


def run_study(spec: Spec, samples: int, seed: int = 0, scheduler: str | None = None,
              equilibrium: str | None = None, progress: Callable[[int], None] | None = None,
              model: str | None = None) -> StudyResult:
    """Monte Carlo over ``spec.tolerances``: locally in batches, or on the Dask cluster at ``scheduler``.

    Parameters
    ----------
    spec
        The fleet; ``spec.tolerances`` gives the relative half-width of every varied field.
    samples
        Number of Monte Carlo samples (uniform draws within the tolerances).
    seed
        Seed of ``numpy.random.default_rng``: the same seed gives the same numbers.
    scheduler
        Address of a Dask scheduler (``tcp://host:8786``); ``None``: batches on this machine.
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    progress
        Called with the number of samples finished after every batch; ``None``: silent.
    model
        ``simplified`` (vectorised batches), ``network-static``, ``network-dynamic`` or ``detailed``
        (per sample with functions compiled once, :mod:`.models.network_batch`; inner-loop tolerances
        ``dgs.*.inner.Kiv`` … need ``detailed``); default ``analysis.model``.
    """
    if not spec.tolerances:
        raise SpecError([("tolerances", "the spec has no tolerances to sample (e.g. {dgs.*.coupling.Z: 0.1})")])
    if samples < 1:
        raise SpecError([("samples", "give at least 1 sample")], source="option")
    problem = problem_of(spec, equilibrium, model)
    factors = draw_factors(problem, samples, seed)
    size = BATCH if problem.model == "simplified" and not problem.per_sample else NETWORK_BATCH
    batches = [factors[i:i + size] for i in range(0, samples, size)]
    results: list[dict[str, np.ndarray] | None] = [None] * len(batches)
    if scheduler is None:
        for i, b in enumerate(batches):
            results[i] = evaluate_batch(problem, b)
            if progress:
                progress(len(b))
    else:
        results = _on_dask(scheduler, problem, batches, progress)
    values = {k: np.concatenate([r[k] for r in results]) for k in results[0]}
    passed, relative = combine_margins(problem, values)
    notes = []
    if values["exact"].any():
        notes.append(f"{int(values['exact'].any(axis=1).sum())} samples used the exact equilibrium")
    if any(c > 1 for c in problem.counts):
        notes.append("a DG with count > 1 varies as a class: its units stay identical")
    if "fallback" in values and values["fallback"].any():
        notes.append(f"{int(values['fallback'].any(axis=1).sum())} samples needed the full power flow "
                     "(Newton from the nominal point did not converge)")
    zero = [v.path for v in problem.varied if v.tolerance > 0 and v.nominal == 0.0]
    if zero:
        notes.append(f"a relative tolerance on a zero value varies nothing: {', '.join(zero)}")
    if problem.per_sample:
        why = ("GFL units (the simplified model, or a toleranced GFL field)"
               if problem.spec is not None and problem.spec.gfls and not needs_per_sample(
                   problem.spec.model_copy(update={"gfls": []}), problem.model)
               else "secondary loops or voltage-dependent loads")
        notes.append(f"{why}: every sample through check's exact path "
                     f"(build the model, analyse, margins), in batches of {NETWORK_BATCH}")
    elif problem.model != "simplified":
        notes.append(f"{problem.model}: the shunt resistances of inductive nodes keep their nominal values")
    from .oplimits import FIELDS, any_limit

    if any_limit(spec.constraints):      # the batch evaluation covers the mode and deviation margins only
        given = [f for f in FIELDS.values() if getattr(spec.constraints, f.split(".")[1]) is not None]
        notes.append(f"the operating limits ({', '.join(given)}) are not part of this probability (the batch "
                     "evaluation covers the modes and the deviation limits); check the worst sample with "
                     "`lvmg-design check`")
    return StudyResult(name=spec.name, samples=samples, seed=seed, scheduler=scheduler, problem=problem,
                       factors=factors, values=values, passed=passed, relative=relative, notes=tuple(notes))


def _on_dask(address: str, problem: Problem, batches: list[np.ndarray],
             progress: Callable[[int], None] | None) -> list[dict[str, np.ndarray]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SpecError([("scheduler", "Dask is not installed (pip install 'lvmg-design[dask]')")],
                        source="option") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SpecError([("scheduler", f"cannot reach the Dask scheduler at {address!r} ({exc})")],
                        source="option") from None
    try:
        shared = client.scatter(problem, broadcast=True)
        futures = [client.submit(evaluate_batch, shared, b, pure=False) for b in batches]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(batches)
        for fut in as_completed(futures):
            i = index[fut.key]
            results[i] = fut.result()
            if progress:
                progress(len(batches[i]))
        return results
    finally:
        client.close()
