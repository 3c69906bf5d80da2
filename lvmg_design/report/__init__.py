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

Writing is atomic per artefact: everything is rendered into a staging folder next to the target
first; only when all of it exists is it renamed into place (``os.replace`` for files, a swap for
folders), so a failed run never leaves a half report and an existing report is replaced only by a
complete one.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError

SUFFIXES = (".xlsx", ".md", ".csv")
DEFAULT_ROOT = Path("reports")


@dataclass(frozen=True)
class Target:
    kind: str          # "xlsx" | "md" | "csv" | "folder"
    path: Path         # the file, the csv folder, or the folder receiving all forms


def slug(name: str) -> str:
    """A file-system safe form of a spec name."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "report"


def resolve(path: str | os.PathLike, spec_name: str) -> Target:
    """Where ``--report PATH`` writes; ``SpecError`` naming ``--report`` for an unknown suffix."""
    text = os.fspath(path)
    if text == "default":
        return Target("folder", DEFAULT_ROOT / slug(spec_name))
    if not text.strip():
        raise SpecError([("path", "empty path")])
    p = Path(text)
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
    parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=parent, prefix=".lvmg-report-") as tmp:
        stage = Path(tmp)
        plot_dir = stage / "plots"
        plot_dir.mkdir()
        plots = render_plots(tables, spec, plot_dir)
        staged: list[tuple[Path, Path]] = []     # (staged, final), committed in this order

        def add_md(final: Path) -> None:
            stem = final.stem
            links = []
            for plot in plots:
                name = f"{stem}_{plot.path.name}"
                shutil.copyfile(plot.path, stage / name)
                staged.append((stage / name, final.parent / name))
                links.append((plot, name))
            summary = result.summary() if hasattr(result, "summary") else None
            text = render_md(f"{spec.name}: {verb}", result.to_dict(), tables, links, summary)
            (stage / final.name).write_text(text, encoding="utf-8")
            staged.append((stage / final.name, final))      # the md last: it links the PNGs

        def add_xlsx(final: Path) -> None:
            write_xlsx(stage / final.name, tables, plots)
            staged.insert(0, (stage / final.name, final))

        def add_csv(final: Path) -> None:
            write_csv_dir(stage / final.name, tables, plots)
            staged.insert(0, (stage / final.name, final))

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
        for src, final in staged:
            _commit(src, final, stage)
    return [final for _, final in staged]


def _commit(src: Path, final: Path, stage: Path) -> None:
    """Move a complete artefact into place: ``os.replace`` for files, a swap for folders."""
    if src.is_dir():
        if final.exists():
            old = stage / f"old-{final.name}"
            os.replace(final, old)       # the stage is deleted afterwards, with the old folder
        os.replace(src, final)
    else:
        os.replace(src, final)
