"""The report as a folder of CSV files (one per table, UTF-8, units in the headers) plus the PNGs."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from .plots import Plot


def file_stem(sheet: str) -> str:
    """``Sweep eigenvalues`` -> ``sweep_eigenvalues``."""
    return re.sub(r"[^a-z0-9]+", "_", sheet.lower()).strip("_") or "table"


def write_csv_dir(folder: Path, tables: dict, plots: list[Plot]) -> None:
    """Write every table as ``<sheet>.csv`` and copy every plot into ``folder`` (created)."""
    folder.mkdir(parents=True)
    for name, frame in tables.items():
        frame.to_csv(folder / f"{file_stem(name)}.csv", index=False, encoding="utf-8")
    for plot in plots:
        shutil.copyfile(plot.path, folder / plot.path.name)
