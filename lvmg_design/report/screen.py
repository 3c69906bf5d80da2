"""What ``lvmg-design screen`` writes: the summary table, the margin plot, and the result journal.

- :func:`write_table`: one row per spec and scenario, worst first, as ``.xlsx`` (sheets Screen,
  Summary, Meta, the margin plot embedded), ``.csv`` (one file: the Screen table), ``.parquet``
  (the Screen table; needs ``pyarrow``) or ``.md`` (the counts and the worst rows, for people).
  Written atomically: a temporary file beside the target, then one rename (the old table, or the
  whole new one).
- :func:`margin_plot`: the distribution of the smallest relative margin per scenario row, passing
  and failing rows stacked, rows without a verdict counted in the legend (PNG beside the table).
- :class:`Journal`: the cache of finished specs, one JSON line per spec appended (and flushed)
  as soon as the spec is done, keyed by :func:`lvmg_design.screen.item_key`. An interrupted or
  killed screen keeps every line written; a torn last line (SIGKILL mid-write) is skipped on
  reading. A lock file keeps two screens off one cache folder at a time.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from ..errors import SpecError

TABLE_SUFFIXES = (".xlsx", ".csv", ".parquet", ".md")
#: the table's columns in order (more may follow: the design's)
COLUMNS = (
    "spec", "scenario", "pass", "status", "error", "name", "model", "DGs (-)", "equilibrium", "overrides",
    "binding", "violations", "relative margin (-)",
    "critical Re λ (1/s)", "critical Im λ (rad/s)", "critical ζ (-)", "critical f (Hz)",
    "margin decay (1/s)", "margin damping (-)", "margin frequency (rad/s)", "margin voltage (V)",
    "Z factor (-)", "Z binds on", "m factor (-)", "m binds on", "binding mode's dominant states", "warnings",
)
DESIGN_COLUMNS = ("design", "design status", "design ΣZ (ohm)", "design droop factor (-)", "design reason")


def check_target(path: str) -> Path:
    """``SpecError`` naming ``--out`` unless ``path`` ends in a table suffix and can be written."""
    from ..safety import check_report_target

    p = Path(path)
    if p.suffix.lower() not in TABLE_SUFFIXES:
        raise SpecError([("--out", f"give a .xlsx, .csv, .parquet or .md file, got {path!r}")])
    if p.is_dir():
        raise SpecError([("--out", f"{path} is a folder")])
    if p.suffix.lower() == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise SpecError([("--out", "writing .parquet needs pyarrow "
                                       "(pip install 'lvmg-design[parquet]')")]) from None
    check_report_target(p, "--out")
    return p


def frame(rows: list[dict]):
    """The rows as a DataFrame with the columns in :data:`COLUMNS` order (design columns after)."""
    import pandas as pd

    cols = list(COLUMNS)
    if any("design" in r for r in rows):
        cols += list(DESIGN_COLUMNS)
    extra = sorted({k for r in rows for k in r} - set(cols))
    df = pd.DataFrame.from_records(rows, columns=cols + extra)
    df["pass"] = df["pass"].astype("boolean")           # true / false / empty (no verdict)
    df["DGs (-)"] = df["DGs (-)"].astype("Int64")
    for c in cols + extra:
        if c.endswith(")") and c not in ("DGs (-)",) and df[c].dtype == object:
            df[c] = pd.to_numeric(df[c], errors="coerce")
    return df


def _atomic(target: Path, write) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + target.suffix, dir=target.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)            # as an ordinary new file (mkstemp makes it 0600)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return target


def plot_path(out: Path) -> Path:
    return out.with_name(f"{out.stem}_margins.png")


def write_table(out: Path, rows: list[dict], summary: dict, meta: dict) -> list[Path]:
    """Write the table (and its margin plot, beside it) atomically; return what was written."""
    import pandas as pd

    df = frame(rows)
    png = _atomic(plot_path(out), lambda p: margin_plot(rows, p))
    kind = out.suffix.lower()
    if kind == ".csv":
        _atomic(out, lambda p: df.to_csv(p, index=False))
    elif kind == ".parquet":
        _atomic(out, lambda p: df.to_parquet(p, index=False))
    elif kind == ".md":
        _atomic(out, lambda p: p.write_text(markdown(df, summary, meta, png.name), encoding="utf-8"))
    else:
        def xlsx(p: Path) -> None:
            from .excel import write_xlsx
            from .plots import Plot

            flat = {k: (json.dumps(v) if isinstance(v, dict | list) else v) for k, v in summary.items()}
            tables = {"Screen": df, "Summary": pd.DataFrame([flat]),
                      "Meta": pd.DataFrame([{"key": k, "value": str(v)} for k, v in meta.items()])}
            write_xlsx(p, tables, [Plot("margins", png, "Summary", "relative margin distribution")])

        _atomic(out, xlsx)
    return [out, png]


def markdown(df, summary: dict, meta: dict, png: str) -> str:
    """A Markdown summary: the counts, the worst rows (the short columns), the margin plot."""
    from .markdown import MAX_ROWS, cell, md_table

    short = [c for c in ("spec", "scenario", "pass", "status", "binding", "relative margin (-)",
                         "critical ζ (-)", "Z factor (-)", "m factor (-)", "error") if c in df.columns]
    lines = [f"# screen: {summary.get('specs')} specs", ""]
    lines += [f"- **{k}**: {cell(v)}" for k, v in summary.items()
              if isinstance(v, bool | int | float | str) and k != "command"]
    lines += [f"- **{k}**: {cell(v)}" for k, v in meta.items() if v is not None]
    lines += ["", f"## The {min(MAX_ROWS, len(df))} worst rows", "", md_table(df[short]), "",
              "## Margin distribution", "", f"![relative margin distribution]({png})", ""]
    return "\n".join(lines)


def margin_plot(rows: list[dict], path: Path) -> Path:
    """Histogram of the smallest relative margin per row (pass / fail), no-verdict rows counted."""
    import numpy as np

    from .plots import DPI, new_figure

    rel = np.array([r["relative margin (-)"] for r in rows if r.get("relative margin (-)") is not None
                    and r.get("status") == "ok"], dtype=float)
    ok = np.array([bool(r.get("pass")) for r in rows if r.get("relative margin (-)") is not None
                   and r.get("status") == "ok"], dtype=bool)
    fig = new_figure(7.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    finite = rel[np.isfinite(rel)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        if lo == hi:
            lo, hi = lo - 0.5, hi + 0.5
        bins = np.linspace(lo, hi, 41)
        ax.hist([rel[ok & np.isfinite(rel)], rel[~ok & np.isfinite(rel)]], bins=bins, stacked=True,
                color=["tab:green", "tab:red"], label=[f"pass ({int(ok.sum())})", f"fail ({int((~ok).sum())})"])
    ax.axvline(0.0, color="black", lw=1.0)
    others = {s: sum(1 for r in rows if r.get("status") == s) for s in ("infeasible", "error", "timeout")}
    note = ", ".join(f"{v} {k}" for k, v in others.items() if v)
    ax.plot([], [], " ", label=f"no margin: {note}" if note else "every row has a margin")
    ax.set_xlabel("smallest relative margin per scenario (-)   (< 0: a constraint fails)")
    ax.set_ylabel("rows (spec × scenario)")
    ax.set_title(f"screen: {len(rows)} rows")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=DPI, format="png")
    return path


class Journal:
    """The result cache of a screen: ``journal.jsonl`` in ``folder`` (module docstring)."""

    NAME = "journal.jsonl"

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.folder / "lock", "a+")  # noqa: SIM115 - held for the object's life
        except OSError as exc:
            raise SpecError([("--cache", f"cannot use {self.folder} ({exc.strerror or exc})")]) from None
        try:
            import fcntl

            fcntl.flock(self._lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:
            pass
        except OSError:
            self._lock.close()
            raise SpecError([("--cache", f"{self.folder} is in use by another screen; wait for it, or give "
                                         "another --cache")]) from None
        self.path = self.folder / self.NAME
        self.lines = 0
        self._fh = None

    def load(self) -> dict[str, dict]:
        """Every record by key (the last one of a key wins); unreadable lines are skipped."""
        out: dict[str, dict] = {}
        self.lines = 0
        try:
            with open(self.path, encoding="utf-8") as fh:
                for line in fh:
                    self.lines += 1
                    try:
                        rec = json.loads(line)
                    except ValueError:
                        continue                  # a torn last line of a killed run
                    if isinstance(rec, dict) and "key" in rec and isinstance(rec.get("rows"), list):
                        out[rec["key"]] = rec
        except FileNotFoundError:
            pass
        return out

    def append(self, key: str, record: dict[str, Any]) -> None:
        """Add one finished spec (one line, flushed to the OS at once)."""
        if self._fh is None:
            self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        self._fh.write(json.dumps({"key": key, **record}, allow_nan=True, default=str) + "\n")
        self._fh.flush()
        self.lines += 1

    def compact(self, records: dict[str, dict]) -> None:
        """Rewrite the journal with one line per key (atomically), when duplicates make up half of it."""
        if self.lines <= 2 * max(len(records), 1):
            return
        self.close_file()

        def write(p: Path) -> None:
            with open(p, "w", encoding="utf-8") as fh:
                for rec in records.values():
                    fh.write(json.dumps(rec, allow_nan=True, default=str) + "\n")

        _atomic(self.path, write)
        self.lines = len(records)

    def close_file(self) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.flush()
                os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def close(self) -> None:
        self.close_file()
        with contextlib.suppress(OSError):
            self._lock.close()
