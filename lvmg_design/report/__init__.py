"""Reports of any result: ``.xlsx`` workbook, folder of ``.csv`` files, ``.md`` summary with PNGs.

``write_report(path, spec, result, command, meta=None)`` works for every result that has
``to_dict()`` and ``tables() -> dict[str, DataFrame]`` (analysis, check, sweep, design): the
sheets are Inputs (every spec field with unit), the result's tables in their order, Meta
(versions, command, spec hash, date, solver statistics from ``meta``). Plots are chosen from the
tables (:mod:`lvmg_design.report.plots`).

Where the report goes (``path``):

- ``X.xlsx``: one workbook, plots embedded beside the table they are drawn from;
- ``X.md``: the Markdown summary, its PNGs beside it as ``X_<plot>.png``;
- ``X.csv``: a folder ``X.csv/`` with one ``<sheet>.csv`` per table and the PNGs;
- ``default``: the folder ``reports/<spec name>/``; any other existing folder, a path ending in
  ``/`` or a path without suffix ``D``: the folder ``D/<spec name>/``. A folder receives all three
  forms, named after the command: ``<command>.xlsx``, ``<command>.md`` (+ PNGs) and
  ``<command>_csv/``.

Writing is atomic as a set (:mod:`lvmg_design.report.atomic`): everything is rendered into a
staging folder next to the target first; only when all of it exists is it journalled and swapped
into place with interrupts held back, the old artefacts kept until the new set is in and restored
on an error. A failed or interrupted run never leaves a half report, an md beside PNGs of another
run, or a staging folder (one left by SIGKILL is finished or removed by the next report write).
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError
from .atomic import Staging

SUFFIXES = (".xlsx", ".md", ".csv")
DEFAULT_ROOT = Path("reports")


@dataclass(frozen=True)
class Target:
    kind: str          # "xlsx" | "md" | "csv" | "folder"
    path: Path         # the file, the csv folder, or the folder receiving all forms


#: longest slug kept whole; a longer spec name is cut and given a hash of the whole name (a file name
#: may have 255 bytes on common file systems, and the report adds its own names inside the folder)
SLUG_MAX = 96


def slug(name: str) -> str:
    """A file-system safe form of a spec name (at most :data:`SLUG_MAX` characters)."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "report"
    if len(out) > SLUG_MAX:
        import hashlib

        out = out[:SLUG_MAX - 9].rstrip("._-") + "-" + hashlib.sha256(name.encode()).hexdigest()[:8]
    return out


def resolve(path: str | os.PathLike, spec_name: str) -> Target:
    """Where ``--report PATH`` writes; ``SpecError`` naming ``--report`` for an unknown suffix."""
    text = os.fspath(path)
    if text == "default":
        return Target("folder", DEFAULT_ROOT / slug(spec_name))
    if not text.strip():
        raise SpecError([("path", "empty path")])
    p = Path(text)
    from ..safety import check_name_lengths

    check_name_lengths(p, "path")           # before p.exists(): a name too long raises OSError there
    suffix = p.suffix.lower()
    if suffix in SUFFIXES:
        if p.exists() and (p.is_dir() != (suffix == ".csv")):
            what = "a folder" if p.is_dir() else "a file"
            raise SpecError([("path", f"{text} exists and is {what}")])
        return Target(suffix[1:], p)
    if p.is_dir() or text.endswith(("/", os.sep)) or not suffix:
        if p.exists() and not p.is_dir():
            raise SpecError([("path", f"{text} exists and is not a folder")])
        return Target("folder", p / slug(spec_name))
    raise SpecError([("path", f"unknown report type {p.suffix!r}: give a .xlsx, .md or .csv path, "
                      "a folder, or 'default'")])


def write_report(path: str | os.PathLike, spec, result: Any, command: str = "",
                 meta: dict | None = None) -> list[Path]:
    """Write the report of ``result`` to ``path`` (see the module docstring); return what was written.

    Parameters
    ----------
    path
        ``.xlsx``, ``.md``, ``.csv`` (a folder), a folder, or ``default``.
    spec
        The spec the result was computed from (after command-line overrides): Inputs and Meta.
    result
        Any object with ``to_dict()`` and ``tables()``.
    command
        The command line (``lvmg-design check spec.yaml --min-damping 0.1``) for Meta and the title;
        empty (the default, from Python): the title says "report".
    meta
        More provenance for Meta (solver statistics, ...); nested dicts are flattened.
    """
    from .csvdir import write_csv_dir
    from .excel import write_xlsx
    from .markdown import render_md
    from .plots import render_plots
    from .tables import report_tables

    target = resolve(path, spec.name)
    tables = report_tables(spec, result, command, meta)
    words = command.split()
    verb = words[1] if len(words) > 1 and words[0] == "lvmg-design" else (words[0] if words else "report")
    parent = target.path.parent if target.kind != "folder" else target.path
    with Staging(parent) as st:       # the whole set is staged, then swapped in as one (report/atomic.py)
        plot_dir = st.scratch()
        plots = render_plots(tables, spec, plot_dir)

        def add_md(final: Path) -> None:
            stem = final.stem
            links = []
            for plot in plots:
                name = f"{stem}_{plot.path.name}"
                shutil.copyfile(plot.path, st.path(name))
                links.append((plot, name))
            summary = result.summary() if hasattr(result, "summary") else None
            text = render_md(f"{spec.name}: {verb}", result.to_dict(), tables, links, summary)
            st.path(final.name).write_text(text, encoding="utf-8")      # the md last: it links the PNGs

        def add_xlsx(final: Path) -> None:
            write_xlsx(st.path(final.name), tables, plots)

        def add_csv(final: Path) -> None:
            write_csv_dir(st.path(final.name), tables, plots)

        if target.kind == "xlsx":
            add_xlsx(target.path)
        elif target.kind == "md":
            add_md(target.path)
        elif target.kind == "csv":
            add_csv(target.path)
        else:
            add_xlsx(target.path / f"{verb}.xlsx")
            add_csv(target.path / f"{verb}_csv")
            add_md(target.path / f"{verb}.md")
        return st.commit()

