"""The report as one Excel workbook (pandas + openpyxl): a sheet per table, plots embedded."""

from __future__ import annotations

from pathlib import Path

from .plots import Plot

_MAX_WIDTH = 60


def write_xlsx(path: Path, tables: dict, plots: list[Plot]) -> None:
    """Write ``tables`` (sheet -> DataFrame) to ``path``; each plot sits right of its source table."""
    import pandas as pd
    from openpyxl.drawing.image import Image
    from openpyxl.utils import get_column_letter

    with pd.ExcelWriter(path, engine="openpyxl") as writer:
        for name, frame in tables.items():
            frame.to_excel(writer, sheet_name=name, index=False)
            ws = writer.sheets[name]
            ws.freeze_panes = "A2"
            for j, col in enumerate(frame.columns, start=1):
                cells = [str(col)] + [_shown(v) for v in frame[col].head(200)]
                width = min(max(len(c) for c in cells) + 2, _MAX_WIDTH)
                ws.column_dimensions[get_column_letter(j)].width = width
        row = {}
        for plot in plots:
            if plot.sheet not in writer.sheets:
                continue
            ws = writer.sheets[plot.sheet]
            img = Image(str(plot.path))
            scale = 640 / img.width
            img.width, img.height = int(img.width * scale), int(img.height * scale)
            col = get_column_letter(len(tables[plot.sheet].columns) + 2)
            r = row.get(plot.sheet, 2)
            ws.add_image(img, f"{col}{r}")
            row[plot.sheet] = r + int(img.height / 20) + 2      # ~20 px per default row


def _shown(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)
