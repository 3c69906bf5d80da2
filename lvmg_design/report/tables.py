"""The tables of a report: Inputs (from the spec schema), the result's own tables, Meta.

Sheet names follow Excel's rules (at most 31 characters, none of ``[]:*?/\\``, unique regardless
of case); every table keeps the units in its headers.
"""

from __future__ import annotations

import hashlib
import json
import platform
import re
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

from ..perunit import basis_line
from ..spec import Spec, input_rows

EXCEL_SHEET_MAX = 31
_BAD_SHEET_CHARS = re.compile(r"[\[\]:*?/\\]")


def sheet_name(name: str, used: set[str]) -> str:
    """``name`` made a valid, unique Excel sheet name (``used`` holds lower-case names taken)."""
    base = _BAD_SHEET_CHARS.sub("_", str(name)).strip("'") or "Sheet"
    base = base[:EXCEL_SHEET_MAX]
    out, k = base, 2
    while out.lower() in used:
        suffix = f" ({k})"
        out = base[: EXCEL_SHEET_MAX - len(suffix)] + suffix
        k += 1
    used.add(out.lower())
    return out


def spec_hash(spec: Spec) -> str:
    """SHA-256 of the validated spec (canonical JSON, SI values): the same design, the same hash."""
    doc = spec.model_dump(mode="json", by_alias=True)
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def inputs_table(spec: Spec):
    """Every spec field with its value, unit and description (:func:`lvmg_design.spec.input_rows`)."""
    import pandas as pd

    rows = []
    for r in input_rows(spec):
        value = r["value"]
        if isinstance(value, list | tuple | dict):
            value = json.dumps(value)
        rows.append({"field": r["field"], "value": value, "unit": r["unit"], "description": r["description"]})
    return pd.DataFrame(rows, columns=["field", "value", "unit", "description"])


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def _flatten(prefix: str, value: Any, out: list[tuple[str, Any]]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list | tuple):
        out.append((prefix, json.dumps(value, default=str)))
    else:
        out.append((prefix, value))


def meta_table(spec: Spec, command: str, meta: dict | None = None, date: datetime | None = None):
    """Provenance: tool and library versions, command, spec name and hash, date, solver statistics."""
    import pandas as pd

    date = date or datetime.now(UTC)
    rows: list[tuple[str, Any]] = [
        ("tool", "lvmg-design"),
        ("tool version", _version("lvmg-design")),
        ("command", command),
        ("spec name", spec.name),
        ("spec hash (sha256)", spec_hash(spec)),
        ("date (UTC)", date.strftime("%Y-%m-%dT%H:%M:%SZ")),
        ("python", platform.python_version()),
        ("voltage basis", basis_line(spec.system.phases, spec.system.nominal_voltage)),
    ]
    rows += [(f"{lib} version", _version(lib)) for lib in ("numpy", "scipy", "casadi", "pandas")]
    if meta:
        flat: list[tuple[str, Any]] = []
        _flatten("", meta, flat)
        rows += flat
    return pd.DataFrame(rows, columns=["key", "value"])


def report_tables(spec: Spec, result: Any, command: str, meta: dict | None = None,
                  date: datetime | None = None) -> dict:
    """Inputs (and ``GFL units`` where the spec has grid-following units), then ``result.tables()`` in its
    order, then Meta; names valid for Excel.

    Generic over the result: any object with ``tables() -> dict[str, DataFrame]`` (analysis,
    check, sweep, design) reports the same way.
    """
    used: set[str] = set()
    out = {sheet_name("Inputs", used): inputs_table(spec)}
    if getattr(spec, "gfls", None):      # the grid-following fleet every command assumed (lvmg_design.gfl_tables)
        from ..gfl_tables import spec_frame

        out[sheet_name("GFL units", used)] = spec_frame(spec)
    for name, frame in result.tables().items():
        out[sheet_name(name, used)] = frame
    out[sheet_name("Meta", used)] = meta_table(spec, command, meta, date)
    return out
