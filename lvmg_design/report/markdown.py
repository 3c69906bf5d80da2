"""The report as a Markdown summary for people: verdict, tables, linked PNG plots."""

from __future__ import annotations

import math
from typing import Any

from .plots import Plot

MAX_ROWS = 40


def cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def md_table(frame, max_rows: int = MAX_ROWS) -> str:
    """A pipe table of ``frame`` (at most ``max_rows`` rows, then a note)."""
    cols = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for row in frame.head(max_rows).itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    if len(frame) > max_rows:
        lines.append("")
        lines.append(f"*{len(frame) - max_rows} more rows in the xlsx / csv report.*")
    return "\n".join(lines)


def _summary(doc: dict) -> list[str]:
    out = []
    for k, v in doc.items():
        if isinstance(v, bool | int | float | str) and not isinstance(v, dict):
            out.append(f"- **{k}**: {cell(v)}")
    for w in doc.get("warnings", []) or []:
        out.append(f"- warning: {cell(w)}")
    return out


def render_md(title: str, doc: dict, tables: dict, plots: list[tuple[Plot, str]],
              summary: list[str] | None = None) -> str:
    """The Markdown text; ``plots`` pairs each plot with the relative link to its PNG."""
    meta = tables.get("Meta")
    info = dict(zip(meta["key"], meta["value"], strict=True)) if meta is not None else {}
    lines = [f"# {title}", ""]
    if info:
        lines += [f"`{info.get('command', '')}` · {info.get('date (UTC)', '')} · lvmg-design "
                  f"{info.get('tool version', '')} · spec hash `{str(info.get('spec hash (sha256)', ''))[:12]}`", ""]
        if info.get("voltage basis"):
            lines += [f"Basis: {info['voltage basis']}.", ""]
    lines += ["## Summary", "", *_summary(doc), *(f"- {cell(x)}" for x in summary or []), ""]
    by_sheet: dict[str, list[tuple[Plot, str]]] = {}
    for plot, link in plots:
        by_sheet.setdefault(plot.sheet, []).append((plot, link))
    order = [s for s in tables if s not in ("Inputs", "Meta")] + [s for s in ("Inputs", "Meta") if s in tables]
    for sheet in order:
        lines += [f"## {sheet}", ""]
        for plot, link in by_sheet.get(sheet, []):
            lines += [f"![{plot.caption}]({link})", "", f"*{plot.caption}.*", ""]
        frame = tables[sheet]
        lines += [md_table(frame) if len(frame) else "*(empty)*", ""]
    return "\n".join(lines)
