"""PNG plots of a simulation: frequency and active power of every DG versus time.

The classic figure of droop-controlled microgrids. Several results (e.g. one per model
fidelity) can be overlaid: colours mark DGs, line styles mark models.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

STYLES = ("-", "--", ":", "-.")


def plot_simulation(results, path: str | Path, title: str | None = None, dpi: int = 110) -> Path:
    """Write the frequency (Hz) and active power (W) of every DG versus time (s) to ``path``.

    Parameters
    ----------
    results
        One :class:`lvmg_design.simulate.SimulationResult` or a sequence of them (overlaid,
        one line style per result, labelled by model).
    path
        PNG file to write.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not isinstance(results, Sequence):
        results = [results]
    fig = Figure(figsize=(7.5, 5.2))
    FigureCanvasAgg(fig)
    ax_f, ax_p = fig.subplots(2, 1, sharex=True)
    colours = [f"C{i}" for i in range(10)]
    for k, r in enumerate(results):
        style = STYLES[k % len(STYLES)]
        suffix = f" ({r.model})" if len(results) > 1 else ""
        for j, unit in enumerate(r.units):
            c = colours[j % len(colours)]
            ax_f.plot(r.t, r.w[:, j] / (2 * math.pi), style, color=c, lw=1.3, label=f"{unit}{suffix}")
            ax_p.plot(r.t, r.P[:, j], style, color=c, lw=1.3, label=f"{unit}{suffix}")
    events = sorted({e.t for r in results for e in r.events})
    for ax in (ax_f, ax_p):
        for t in events:
            ax.axvline(t, color="0.5", lw=0.8, ls=":")
        ax.grid(True, alpha=0.3)
    first = results[0]
    if first.events:
        what = "; ".join(f"t = {e.t:g} s: {e.describe()}" for e in first.events)
        models = ", ".join(dict.fromkeys(r.model for r in results))
        ax_f.set_title(title or f"{first.name} ({models} model): {what}", fontsize=9)
    elif title:
        ax_f.set_title(title, fontsize=9)
    ax_f.set_ylabel("frequency (Hz)")
    ax_p.set_ylabel("P (W)")
    ax_p.set_xlabel("time (s)")
    ax_f.ticklabel_format(axis="y", useOffset=False)
    if len(results) > 1:      # one column per model, clear of the drop after the event
        ax_f.legend(fontsize=7.5, ncol=len(results), loc="upper right")
    else:
        ax_f.legend(fontsize=8, ncol=min(4, len(ax_f.lines)), loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path
