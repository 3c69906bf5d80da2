"""PNG plots of a simulation: frequency and active power of every DG versus time.

The classic figure of droop-controlled microgrids. Several results (e.g. one per model
fidelity) can be overlaid: colours mark DGs, line styles mark models.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

STYLES = ("-", "--", ":", "-.")


def plot_simulation(results, path: str | Path, title: str | None = None, dpi: int = 110,
                    per_unit: bool = True) -> Path:
    """Write the frequency (Hz) and active power of every DG versus time (s) to ``path``.

    Parameters
    ----------
    results
        One :class:`lvmg_design.simulate.SimulationResult` or a sequence of them (overlaid,
        one line style per result, labelled by model).
    path
        PNG file to write.
    per_unit
        P per unit of each DG's rating (default; watts where a DG has no rating), ``False``: watts.
        A tripped unit is drawn dashed after its trip and left out of the autoscale
        (:func:`lvmg_design.report.plots.draw_response`).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plots import draw_response

    if not isinstance(results, Sequence):
        results = [results]
    fig = Figure(figsize=(7.5, 5.2))
    FigureCanvasAgg(fig)
    ax_f, ax_p = fig.subplots(2, 1, sharex=True)
    colours = [f"C{i}" for i in range(10)]
    pu = per_unit and all(r.per_unit_ok for r in results)
    series = []
    for k, r in enumerate(results):
        style = STYLES[k % len(STYLES)]
        suffix = f" ({r.model})" if len(results) > 1 else ""
        for j, unit in enumerate(r.units):
            series.append({"label": f"{unit}{suffix}", "t": r.t, "f": r.w[:, j] / (2 * math.pi), "P": r.P[:, j],
                           "online": r.online[:, j], "rating": r.ratings[j] if pu else None,
                           "color": colours[j % len(colours)], "style": style})
    draw_response(ax_f, ax_p, series, pu)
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
    if len(results) > 1:      # one column per model, clear of the drop after the event
        ax_f.legend(fontsize=7.5, ncol=len(results), loc="upper right")
    else:
        ax_f.legend(fontsize=8, ncol=min(4, len(series)), loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path
