"""Screening of many fleets (``lvmg-design screen``): the ``check`` of every spec, one row per scenario.

The unit of work is an :class:`Item`: one spec file (a path), or one ``import-pandapower`` request
of a manifest (``source: networks:create_kerber_...`` with DG connection requests), each with its
optional per-row overrides (``load_scale``, ``constraints``, ``model``). :func:`screen_item`
evaluates one item with the library's own :func:`lvmg_design.check.check` (the same verdicts,
margins, critical mode, binding constraint, Z and m factors as ``lvmg-design check`` on that spec
alone; METHOD.md A3-A5 and the factor searches of :mod:`lvmg_design.check`) and, with
``design``, the library's :func:`lvmg_design.design.min_z` or :func:`~lvmg_design.design.max_droop`.
It never raises for a bad spec: every outcome is rows with a ``status``:

- ``ok``: a verdict (``pass`` true or false);
- ``infeasible``: no operating point exists in that scenario (``pass`` false, ``error`` says why);
- ``error``: the spec cannot be read or validated, or the computation failed (``pass`` empty);
- ``timeout``: the item ran past its time budget (set by the runner, :mod:`lvmg_design.screen_pool`).

:func:`item_key` is the cache key of an item: a hash of its content (the spec file's bytes, or the
import request), the options that change the answer (model, equilibrium, constraint floors,
design, factors), its overrides and the package version. :func:`worst_first` orders the rows.

Nothing here prints or writes; discovery of the inputs reads folders, globs and manifests.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError

#: row statuses, and their order in the table (worst first)
STATUSES = ("error", "timeout", "infeasible", "ok")
SPEC_SUFFIXES = (".yaml", ".yml")
MANIFEST_KEYS = ("spec", "source", "dgs", "name", "m_pu", "n_pu", "coupling_pu", "scenarios",
                 "load_scale", "constraints", "model")
CONSTRAINT_KEYS = ("min_decay_rate", "min_damping_ratio", "max_frequency_deviation", "max_voltage_deviation",
                   "damping_modes")
DESIGNS = ("min-Z", "max-droop")


@dataclass(frozen=True)
class Options:
    """What every item of one screen is evaluated with (the command-line options)."""

    model: str | None = None
    equilibrium: str | None = None
    min_damping: float | None = None
    min_decay: float | None = None
    design: str | None = None            # None | "min-Z" | "max-droop"
    factors: bool = True                 # locate the Z and m factors (check's margins along two directions)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Item:
    """One spec to screen: a file (``path``) or an import request (``source``), with overrides."""

    label: str                           # the ``spec`` column: the path as found, or manifest#row (source)
    path: str | None = None              # the spec file the worker reads
    source: dict | None = None           # import-pandapower request: source, dgs, name, m_pu, ...
    overrides: dict = field(default_factory=dict)   # load_scale, constraints {...}, model

    def to_dict(self) -> dict:
        return {"label": self.label, "path": self.path, "source": self.source, "overrides": self.overrides}


# -- inputs: folders, globs, manifests ---------------------------------------------------------------


def is_manifest(path: Path) -> bool:
    """A ``.csv`` file, or a YAML file whose top level is a mapping with a ``specs`` list."""
    if path.suffix.lower() == ".csv":
        return True
    if path.suffix.lower() not in SPEC_SUFFIXES or not path.is_file():
        return False
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = fh.read(65536)
    except OSError:
        return False
    return any(line.rstrip() == "specs:" or line.startswith("specs: [") for line in head.splitlines())


def collect(inputs: list[str]) -> list[Item]:
    """The items of the command's INPUT arguments, in order, duplicates (same file) dropped.

    Each input is a folder (every ``*.yaml``/``*.yml`` below it, recursively, sorted), a glob
    (``'feeders/**/*.yaml'``; ``**`` spans folders), a manifest (:func:`read_manifest`) or one spec
    file. Raises ``SpecError`` naming ``INPUT`` when an input matches nothing or a manifest is bad.
    """
    items: list[Item] = []
    seen: set[str] = set()

    def add(item: Item) -> None:
        key = os.path.realpath(item.path) if item.path and not item.overrides else json.dumps(item.to_dict())
        if key not in seen:
            seen.add(key)
            items.append(item)

    for i, raw in enumerate(inputs):
        where = f"INPUT[{i}]"
        p = Path(raw)
        if p.is_dir():
            found = sorted(str(q) for q in p.rglob("*") if q.suffix.lower() in SPEC_SUFFIXES and q.is_file()
                           and not any(part.startswith(".") for part in q.relative_to(p).parts)
                           and not is_manifest(q))
            if not found:
                raise SpecError([(where, f"no .yaml/.yml spec file in the folder {raw}")])
            for f in found:
                add(Item(label=f, path=f))
        elif glob.has_magic(raw):
            found = sorted(f for f in glob.glob(raw, recursive=True) if os.path.isfile(f)
                           and Path(f).suffix.lower() != ".csv" and not is_manifest(Path(f)))
            if not found:
                raise SpecError([(where, f"the pattern {raw!r} matches no file")])
            for f in found:
                add(Item(label=f, path=f))
        elif is_manifest(p):
            for item in read_manifest(p, where):
                add(item)
        elif p.exists() or p.is_symlink():
            add(Item(label=raw, path=raw))          # one spec (a bad one gets its error row)
        else:
            raise SpecError([(where, f"no such file, folder or pattern: {raw}")])
    return items


def read_manifest(path: Path, where: str = "INPUT") -> list[Item]:
    """The items of a manifest: CSV (a header row) or YAML (``specs:`` list of mappings).

    Every row names either ``spec`` (a spec file, relative to the manifest's folder) or ``source``
    (a pandapower net: ``networks:FUNCTION`` or a JSON file) with ``dgs`` (``BUS:RATING`` connection
    requests; in CSV separated by ``;``) and optionally ``name``, ``m_pu``, ``n_pu``, ``coupling_pu``
    (``r,x``), ``scenarios`` (``NAME=LOAD_SCALE``, CSV ``;``-separated). Overrides on any row:
    ``load_scale`` (multiplies every scenario's), ``model``, ``constraints`` (a mapping; in CSV the
    columns ``min_decay_rate``, ``min_damping_ratio``, ``max_frequency_deviation``,
    ``max_voltage_deviation``, ``damping_modes``). Empty CSV cells are absent.
    """
    from .yamlload import load_yaml, read_spec_text

    base = path.parent
    try:
        text = read_spec_text(path)
    except SpecError as exc:
        raise SpecError([(where, f"{path}: {exc.one_line()}")]) from None
    rows: list[dict[str, Any]] = []
    if path.suffix.lower() == ".csv":
        reader = csv.DictReader(io.StringIO(text))
        unknown = [c for c in (reader.fieldnames or []) if c not in MANIFEST_KEYS + CONSTRAINT_KEYS]
        if unknown:
            raise SpecError([(f"{path}: column {unknown[0]!r}", "unknown column; known: "
                              + ", ".join(MANIFEST_KEYS[:-2] + CONSTRAINT_KEYS))])
        for r in reader:
            row: dict[str, Any] = {}
            cons = {}
            for k, v in r.items():
                if k is None or v is None or not str(v).strip():
                    continue
                v = v.strip()
                if k in CONSTRAINT_KEYS:
                    cons[k] = v if k == "damping_modes" else _number(v, f"{path}: row {reader.line_num}: {k}")
                elif k in ("dgs", "scenarios"):
                    row[k] = [x.strip() for x in v.split(";") if x.strip()]
                elif k in ("m_pu", "n_pu", "load_scale"):
                    row[k] = _number(v, f"{path}: row {reader.line_num}: {k}")
                else:
                    row[k] = v
            if cons:
                row["constraints"] = cons
            rows.append(row)
    else:
        data = load_yaml(text, str(path))
        if not isinstance(data, dict) or not isinstance(data.get("specs"), list) or set(data) - {"specs"}:
            raise SpecError([(f"{path}: specs", "a manifest is a mapping with one key, specs: a list of rows")])
        rows = data["specs"]
    if not rows:
        raise SpecError([(f"{path}: specs", "the manifest lists no spec")])
    items = []
    for n, row in enumerate(rows):
        field_ = f"{path}: specs[{n}]"
        if isinstance(row, str):
            row = {"spec": row}
        if not isinstance(row, dict):
            raise SpecError([(field_, "a row is a mapping (spec: FILE or source: NET with dgs)")])
        bad = [k for k in row if k not in MANIFEST_KEYS]
        if bad:
            raise SpecError([(f"{field_}.{bad[0]}", "unknown key; known: " + ", ".join(MANIFEST_KEYS))])
        overrides = _overrides(row, field_)
        if ("spec" in row) == ("source" in row):
            raise SpecError([(field_, "give exactly one of spec (a file) or source (a pandapower net)")])
        if "spec" in row:
            extra = [k for k in ("dgs", "name", "m_pu", "n_pu", "coupling_pu", "scenarios") if k in row]
            if extra:
                raise SpecError([(f"{field_}.{extra[0]}", "only a source row takes this key")])
            f = Path(str(row["spec"]))
            f = f if f.is_absolute() else base / f
            items.append(Item(label=str(f), path=str(f), overrides=overrides))
        else:
            src = _source_request(row, field_, base)
            items.append(Item(label=f"{path}#{n} ({src['source']})", source=src, overrides=overrides))
    return items


def _number(text: Any, field_: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SpecError([(field_, f"expected a number, got {text!r}")]) from None
    if not math.isfinite(value):
        raise SpecError([(field_, f"expected a finite number, got {text!r}")])
    return value


def _overrides(row: dict, field_: str) -> dict:
    out: dict[str, Any] = {}
    if row.get("load_scale") is not None:
        ls = _number(row["load_scale"], f"{field_}.load_scale")
        if not ls > 0:
            raise SpecError([(f"{field_}.load_scale", f"must be positive, got {ls}")])
        out["load_scale"] = ls
    if row.get("model") is not None:
        from .models import MODELS

        if row["model"] not in MODELS:
            raise SpecError([(f"{field_}.model", f"one of {', '.join(MODELS)}, got {row['model']!r}")])
        out["model"] = row["model"]
    cons = row.get("constraints")
    if cons is not None:
        if not isinstance(cons, dict):
            raise SpecError([(f"{field_}.constraints", "a mapping of constraint keys")])
        for k, v in cons.items():
            if k not in CONSTRAINT_KEYS:
                raise SpecError([(f"{field_}.constraints.{k}", "unknown key; known: " + ", ".join(CONSTRAINT_KEYS))])
            if k != "damping_modes" and v is not None:
                _number(v, f"{field_}.constraints.{k}")
        out["constraints"] = dict(cons)
    return out


def _source_request(row: dict, field_: str, base: Path) -> dict:
    source = str(row["source"])
    if not source.startswith("networks:") and not Path(source).is_absolute():
        source = str(base / source)
    dgs = row.get("dgs")
    if isinstance(dgs, str):
        dgs = [x.strip() for x in dgs.split(";") if x.strip()]
    if not isinstance(dgs, list) or not dgs or not all(isinstance(d, str) for d in dgs):
        raise SpecError([(f"{field_}.dgs", "a source row needs dgs: a list of BUS:RATING connection requests")])
    out: dict[str, Any] = {"source": source, "dgs": list(dgs)}
    if row.get("name") is not None:
        out["name"] = str(row["name"])
    for k in ("m_pu", "n_pu"):
        if row.get(k) is not None:
            out[k] = _number(row[k], f"{field_}.{k}")
    cp = row.get("coupling_pu")
    if cp is not None:
        parts = cp.split(",") if isinstance(cp, str) else cp
        if not isinstance(parts, list | tuple) or len(parts) != 2:
            raise SpecError([(f"{field_}.coupling_pu", f"expected r,x (two numbers), got {cp!r}")])
        out["coupling_pu"] = [_number(x, f"{field_}.coupling_pu") for x in parts]
    sc = row.get("scenarios")
    if sc is not None:
        scen = []
        for j, s in enumerate(sc if isinstance(sc, list) else [sc]):
            if isinstance(s, dict):
                scen.append({"name": str(s.get("name")), "load_scale": _number(s.get("load_scale"),
                                                                                 f"{field_}.scenarios[{j}]")})
                continue
            label, sep, value = str(s).partition("=")
            if not sep or not label.strip():
                raise SpecError([(f"{field_}.scenarios[{j}]", f"expected NAME=LOAD_SCALE, got {s!r}")])
            scen.append({"name": label.strip(), "load_scale": _number(value, f"{field_}.scenarios[{j}]")})
        out["scenarios"] = scen
    return out


# -- the cache key --------------------------------------------------------------------------------


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("lvmg-design")
    except PackageNotFoundError:
        return "unknown"


def content_digest(item: Item) -> str:
    """SHA-256 of what the item's answer depends on in its input: the file's bytes, or the request.

    Raises ``SpecError`` where the file cannot be read (the item gets an error row, uncached).
    """
    if item.path is not None:
        from .yamlload import read_spec_text

        return hashlib.sha256(read_spec_text(item.path).encode("utf-8")).hexdigest()
    doc = dict(item.source or {})
    try:
        from importlib.metadata import version

        doc["pandapower"] = version("pandapower")
    except Exception:  # noqa: BLE001 - no pandapower: the worker reports it
        doc["pandapower"] = None
    if not str(doc.get("source", "")).startswith("networks:"):
        try:
            doc["file"] = hashlib.sha256(Path(doc["source"]).read_bytes()).hexdigest()
        except OSError:
            doc["file"] = None
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def item_key(item: Item, options: Options, digest: str, version: str | None = None) -> str:
    """The cache key: content digest, options, overrides and package version, hashed together."""
    doc = {"content": digest, "options": options.to_dict(), "overrides": item.overrides,
           "label": item.label, "version": version or package_version(), "format": 1}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


# -- one item ---------------------------------------------------------------------------------------

_NETS: dict[str, Any] = {}       # pandapower nets built once per worker process (networks:FUNCTION is pure)


def load_item(item: Item, options: Options):
    """The validated spec of an item with every override applied, and the content digest read.

    Order of precedence: the spec, then the command's options (``--min-damping`` ...), then the
    manifest row's overrides.
    """
    if item.path is not None:
        from .spec import parse_spec
        from .yamlload import read_spec_text

        text = read_spec_text(item.path)        # read once: the digest is of what is parsed
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
        spec = parse_spec(text, source=item.path)
    else:
        spec = _imported_spec(item.source or {})
        digest = content_digest(item)
    if options.min_damping is not None:
        spec = spec.replace("constraints.min_damping_ratio", options.min_damping)
    if options.min_decay is not None:
        spec = spec.replace("constraints.min_decay_rate", options.min_decay)
    ov = item.overrides
    for k, v in (ov.get("constraints") or {}).items():
        if k == "damping_modes":
            data = spec.model_dump(by_alias=True, exclude_none=True)
            data.setdefault("constraints", {})["damping_modes"] = v
            from .spec import Spec

            spec = Spec.from_mapping(data)
        else:
            spec = spec.replace(f"constraints.{k}", v)
    if ov.get("load_scale") is not None:
        spec = spec.scale("scenarios.*.load_scale", float(ov["load_scale"]))
    return spec, digest


def _imported_spec(src: dict):
    from .importers.pandapower import load_net, parse_placements, spec_from_pandapower
    from .spec import Spec

    placements = parse_placements([str(e) for e in src.get("dgs", [])], "dgs")
    source = src["source"]
    net = _NETS.get(source)
    if net is None:
        net = load_net(source)
        if source.startswith("networks:"):
            _NETS[source] = net
    kwargs: dict[str, Any] = {}
    for k in ("m_pu", "n_pu"):
        if k in src:
            kwargs[k] = src[k]
    if "coupling_pu" in src:
        kwargs["coupling_pu"] = tuple(src["coupling_pu"])
    data, _notes = spec_from_pandapower(net, placements, name=src.get("name", "pandapower-feeder"), **kwargs)
    if src.get("scenarios"):
        data["scenarios"] = src["scenarios"]
    return Spec.from_mapping(data, "imported spec")


def screen_item(item: Item, options: Options) -> dict:
    """Evaluate one item: ``{"rows", "digest", "seconds", "cpu_seconds", "cacheable"}``; never raises for bad input.

    The rows are those of :func:`check_rows` (one per scenario), or one ``error`` row where the spec
    cannot be read. ``digest`` is the content digest of what was read (``None`` where nothing was);
    ``cacheable`` is false for an internal error (retried by the next run).
    """
    import warnings

    t0, c0 = time.perf_counter(), time.process_time()
    digest = None
    cacheable = True
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:   # into the rows, not onto a worker's stderr
            warnings.simplefilter("always")
            spec, digest = load_item(item, options)
            model = item.overrides.get("model") or options.model
            rows = check_rows(item.label, spec, model, options)
    except SpecError as exc:
        rows = [error_row(item.label, exc.one_line())]
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        rows = [error_row(item.label, " ".join(str(exc).split()), status="infeasible")]
    except Exception as exc:  # noqa: BLE001 - per-spec isolation: one broken spec never stops the screen
        rows = [error_row(item.label, f"internal error ({type(exc).__name__}: {' '.join(str(exc).split())})")]
        cacheable = False           # retried by the next run (it may be the machine, not the spec)
    if item.overrides:              # a manifest row may list one file twice with different overrides
        for r in rows:
            r["overrides"] = json.dumps(item.overrides, sort_keys=True)
    said = list(dict.fromkeys(f"{w.category.__name__}: {' '.join(str(w.message).split())}" for w in caught))
    if said:
        for r in rows:
            r["warnings"] = "; ".join(said[:5]) + (f"; and {len(said) - 5} more" if len(said) > 5 else "")
    return {"rows": rows, "digest": digest, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0, "cacheable": cacheable and digest is not None}


def error_row(label: str, message: str, status: str = "error", scenario: str | None = None) -> dict:
    """The row of an item (or a scenario) without a verdict (``pass`` empty; infeasible: false)."""
    return {"spec": label, "scenario": scenario, "pass": False if status == "infeasible" else None,
            "status": status, "error": message}


def check_rows(label: str, spec, model: str | None, options: Options) -> list[dict]:
    """One row per scenario from :func:`lvmg_design.check.check` (and the design, if asked).

    Where no operating point exists in some scenario, every scenario is checked on its own (the
    spec with that one scenario: the same verdict and factors, as those are per scenario) so that
    the feasible scenarios keep their verdict and the others say ``infeasible``.
    """
    from .check import check

    def one(sp):
        return check(sp, model=model, equilibrium=options.equilibrium, factors=options.factors)

    try:
        results: list[tuple[str | None, Any]] = [(None, one(spec))]
    except (InfeasibleOperatingPoint, SolverFailure) as whole:
        if len(spec.scenarios) == 1:
            results = [(spec.scenarios[0].name, whole)]
        else:
            results = []
            for sc in spec.scenarios:
                try:
                    results.append((None, one(spec.model_copy(update={"scenarios": [sc]}))))
                except (InfeasibleOperatingPoint, SolverFailure) as exc:
                    results.append((sc.name, exc))
    rows = []
    for failed, res in results:
        if failed is not None:
            rows.append(error_row(label, " ".join(str(res).split()), status="infeasible", scenario=failed))
            continue
        rows += _verdict_rows(label, spec, res)
    if options.design:
        extra = _design_columns(spec, model, options)
        for r in rows:
            r.update(extra)
    return rows


def _verdict_rows(label: str, spec, result) -> list[dict]:
    from .constraints import relative_margins

    out = []
    units = sum(d.count for d in spec.dgs)
    for verdict in result.scenarios:
        c = verdict.check
        rel = relative_margins(c.margins, spec.constraints)
        row: dict[str, Any] = {
            "spec": label, "scenario": verdict.name, "pass": bool(verdict.passed), "status": "ok", "error": None,
            "name": spec.name, "model": result.analysis.model, "DGs (-)": units,
            "equilibrium": result.analysis.equilibrium_method,
            "binding": c.binding, "violations": ", ".join(c.violations),
            "relative margin (-)": float(min(rel.values())) if rel else None,
            "critical Re λ (1/s)": float(c.critical["re"]), "critical Im λ (rad/s)": float(c.critical["im"]),
            "critical ζ (-)": float(c.critical["damping_ratio"]),
            "critical f (Hz)": abs(float(c.critical["im"])) / (2 * math.pi),
        }
        for k in ("decay (1/s)", "damping (-)", "frequency (rad/s)", "voltage (V)"):
            v = c.margins.get(k)
            row[f"margin {k}"] = None if v is None else float(v)
        for k, f in verdict.factors.items():
            row[k] = f.value
            row[f"{k.split(' ')[0]} binds on"] = f.binding or (f.note or None)
        row["binding mode's dominant states"] = ", ".join(verdict.binding_states)
        out.append(row)
    return out


def _design_columns(spec, model: str | None, options: Options) -> dict:
    from .design import max_droop, min_z

    fn = min_z if options.design == "min-Z" else max_droop
    try:
        res = fn(spec, model=model, equilibrium=options.equilibrium)
    except (InfeasibleOperatingPoint, SolverFailure) as exc:
        return {"design": options.design, "design status": "failed", "design reason": " ".join(str(exc).split())}
    out: dict[str, Any] = {"design": options.design, "design status": res.status,
                           "design reason": " ".join(str(res.reason).split()) if res.reason else None}
    counts = {d.name: d.count for d in spec.dgs}
    if options.design == "min-Z":
        out["design ΣZ (ohm)"] = (float(sum(counts.get(d["name"], 1) * d["Z"] for d in res.dgs))
                                if res.ok and res.dgs else None)
    else:
        factor = res.scale
        if factor is None and res.ok and res.dgs:
            given = {d.name: d.m for d in spec.dgs}
            factor = min(d["m"] / given[d["name"]] for d in res.dgs if given.get(d["name"]))
        out["design droop factor (-)"] = float(factor) if res.ok and factor is not None else None
    return out


# -- the table --------------------------------------------------------------------------------------


def sort_key(row: dict) -> tuple:
    """Worst first: no verdict (error, timeout), infeasible, failing, passing; then the smallest
    relative margin; then the spec and scenario (a stable, total order: the same rows, the same table)."""
    status = row.get("status") or "error"
    rank = STATUSES.index(status) if status in STATUSES else 0
    if status == "ok":
        rank += 0 if row.get("pass") is False else 1
    rel = row.get("relative margin (-)")
    rel = math.inf if rel is None or (isinstance(rel, float) and math.isnan(rel)) else rel
    return (rank, rel, str(row.get("spec")), str(row.get("scenario") or ""), str(row.get("overrides") or ""))


def worst_first(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=sort_key)


def failed(row: dict) -> bool:
    """The row makes the command exit 1: no pass, or the design asked for is not verified."""
    if row.get("status") != "ok" or row.get("pass") is not True:
        return True
    return row.get("design status") is not None and row["design status"] not in ("solved", "feasible")


def summary(rows: list[dict], items: int) -> dict:
    """Counts of a finished screen (the JSON summary's core)."""
    by_status = {s: 0 for s in STATUSES}
    for r in rows:
        by_status[r.get("status") or "error"] = by_status.get(r.get("status") or "error", 0) + 1
    specs_failed = {r["spec"] for r in rows if failed(r)}
    rel = [r["relative margin (-)"] for r in rows if r.get("relative margin (-)") is not None]
    return {
        "specs": items, "rows": len(rows),
        "passed_rows": sum(1 for r in rows if r.get("pass") is True),
        "failed_rows": sum(1 for r in rows if r.get("pass") is False),
        "statuses": by_status, "specs_failed": len(specs_failed),
        "pass": not specs_failed,
        "worst_relative_margin": min(rel) if rel else None,
    }
