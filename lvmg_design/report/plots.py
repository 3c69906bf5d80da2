"""Plots of a report as PNG (matplotlib's object API on the Agg canvas: no display needed).

Chosen from the tables by name, so any result that provides them gets the plots:

- ``Modes`` (columns ``scenario``, ``Re λ (1/s)``, ``Im λ (rad/s)``): the eigenvalue map with
  damping-ratio lines and the region that violates the constraints shaded;
- ``Sweep eigenvalues`` (first column the swept parameter): the root locus coloured by the swept
  value;
- ``Sweep`` (first column the swept parameter, ``critical Re λ (1/s)``,
  ``min damping ratio ζ (-)``) with ``Crossings``: spectral abscissa and smallest damping ratio
  against the swept value, the located crossings marked;
- ``Simulation`` (``time (s)``, ``DG``, ``frequency (Hz)``, ``P (W)``) with ``Events``: the
  frequency and active power of every DG versus time, P per unit of each DG's rating where the
  table has ``P (pu of rating)`` (``plot_units: si`` in Meta: watts); a tripped unit drawn dashed
  and left out of the autoscale;
- ``Trade-off`` (``droop factor (-)``, ``sum Z of the varied DGs (ohm)``, ``min damping ratio ζ_min (-)``):
  the min-Z boundary against the droop factor, one curve per damping floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RE, IM, ZETA = "Re λ (1/s)", "Im λ (rad/s)", "damping ratio ζ (-)"
ZETA_LINES = (0.1, 0.2, 0.3, 0.5, 0.7)
SHADE = dict(color="tab:red", alpha=0.12, lw=0)
DPI = 110


@dataclass(frozen=True)
class Plot:
    name: str          # file stem, e.g. "eigenvalues"
    path: Path         # the PNG written
    sheet: str         # the table it is drawn from (the xlsx embeds it there)
    caption: str


def new_figure(width: float = 7.0, height: float = 5.0, rows: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _floors(sigma: float, zeta_min: float) -> str:
    """The violated region in words: ``Re λ > −σ_min`` or ``ζ < ζ_min``."""
    out = f"Re λ > −{sigma:g} 1/s" if sigma > 0 else "Re λ ≥ 0"
    return out + (f" or ζ < {zeta_min:g}" if zeta_min > 0 else "")


def _limits(re: np.ndarray, im: np.ndarray, sigma: float) -> tuple[float, float, float]:
    """Axis limits that show every eigenvalue, the imaginary axis and the decay floor."""
    left = min(float(np.min(re)), -sigma, 0.0)
    right = max(float(np.max(re)), 0.0)
    span = max(right - left, 1e-9)
    x0, x1 = left - 0.08 * span, right + max(0.08 * span, 0.05 * span + 1e-9)
    y = max(float(np.max(np.abs(im))) if im.size else 0.0, 0.25 * span)
    return x0, x1, 1.15 * y


def _constraint_region(ax, x0: float, x1: float, y: float, sigma: float, zeta_min: float) -> None:
    """Shade where ``Re λ > −σ_min`` or ``ζ < ζ_min``; draw damping-ratio lines; fix the limits."""
    for k, z in enumerate(ZETA_LINES):
        t = math.sqrt(1 - z * z) / z               # |Im| / |Re| on the line ζ = z
        xe = max(x0, -y / t)
        ax.plot([0, xe], [0, -xe * t], color="0.6", lw=0.7, ls="--", zorder=1)
        ax.plot([0, xe], [0, xe * t], color="0.6", lw=0.7, ls="--", zorder=1)
        # labels alternate between the upper and the lower end of the lines, so they do not crowd
        ye = -xe * t if k % 2 == 0 else xe * t
        at_left = xe <= x0
        ax.annotate(f"ζ = {z:g}", (xe, ye), fontsize=7, color="0.35", ha="left" if at_left else "center",
                    va="top" if ye > 0 else "bottom", xytext=(3 if at_left else 0, -3 if ye > 0 else 3),
                    textcoords="offset points",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax.axvspan(-sigma, x1, **SHADE, zorder=0,
               label=f"violates the constraints ({_floors(sigma, zeta_min)})")
    if zeta_min > 0:
        t = math.sqrt(1 - zeta_min**2) / zeta_min
        x = np.linspace(x0, -sigma, 200)
        ax.fill_between(x, np.minimum(-x * t, y), y, **SHADE, zorder=0)
        ax.fill_between(x, -y, np.maximum(x * t, -y), **SHADE, zorder=0)
        ax.plot(x, -x * t, color="tab:red", lw=1.0, zorder=1)
        ax.plot(x, x * t, color="tab:red", lw=1.0, zorder=1)
    ax.axvline(-sigma, color="tab:red", lw=1.0, zorder=1)
    ax.axhline(0, color="0.3", lw=0.6, zorder=1)
    ax.axvline(0, color="0.3", lw=0.6, zorder=1)
    ax.set_xlim(x0, x1)
    ax.set_ylim(-y, y)
    ax.set_xlabel("Re λ (1/s)")
    ax.set_ylabel("Im λ (rad/s)")
    ax.grid(True, color="0.92", lw=0.5)


def slow_cutoff(spec) -> float:
    """Decay rate (1/s) that separates the slow modes from the fast ones in the plots.

    Ten times the largest power-filter cut-off ``w_f``: the droop and filter modes (the ones the
    constraints are about) decay at most a few ``w_f``, while the line, load and coupling current
    modes of the network models decay at ``R/L`` (hundreds to 1e12 1/s).
    """
    return 10.0 * max(float(spec.w_f(d)) for d in spec.dgs)


def _fast_axis(ax, cut: float, re: np.ndarray, im: np.ndarray) -> None:
    """The panel of fast modes: ``−Re λ`` on a log axis (they span decades), ``Im λ`` linear."""
    ax.set_xscale("log")
    ax.set_xlabel("−Re λ (1/s, log scale)")
    ax.set_ylabel("Im λ (rad/s)")
    ax.grid(True, color="0.92", lw=0.5, which="both")
    zeta = float(np.min(-re / np.hypot(re, im))) if re.size else float("nan")
    ax.set_title(f"fast modes: −Re λ > {cut:.4g} 1/s\n(smallest ζ {zeta:.3f})", fontsize=8)


def _panels(re: np.ndarray, cut: float | None, width: float, height: float):
    """One axis, or a main axis (slow modes) and a fast-mode panel when some ``−Re λ > 10·cut``."""
    fast = np.zeros(re.shape, bool) if cut is None else (-re > cut)
    if fast.any() and float(np.max(-re)) <= 10 * cut:
        fast[:] = False           # no mode far out (within a decade of the cut): one panel shows all
    fig = new_figure(width * (1.35 if fast.any() else 1.0), height)
    if fast.any():
        ax, ax_fast = fig.subplots(1, 2, width_ratios=[2.2, 1])
    else:
        ax, ax_fast = fig.add_subplot(), None
    return fig, ax, ax_fast, fast


def eigenvalue_map(modes, sigma: float, zeta_min: float, title: str, path: Path, cut: float | None = None) -> Path:
    """Eigenvalues of the reduced model of every scenario (conjugates mirrored from ``Modes``).

    With ``cut`` (:func:`slow_cutoff`), the main panel shows the modes with ``−Re λ <= cut`` (the
    droop and filter modes with the constraint region) and a second panel the faster ones on a
    log axis, so a 1e12 1/s line mode does not squash the modes that matter at the origin.
    """
    re_all = modes[RE].to_numpy(float)
    fig, ax, ax_fast, fast = _panels(re_all, cut, 7.0, 5.0)
    slow = ~fast
    im_col = modes[IM].to_numpy(float)
    im_all = np.concatenate([im_col[slow], -im_col[slow]])
    x0, x1, y = _limits(re_all[slow], im_all, sigma)
    _constraint_region(ax, x0, x1, y, sigma, zeta_min)
    markers = "x+*1234"
    for k, (name, grp) in enumerate(modes.groupby("scenario", sort=False)):
        re, im = grp[RE].to_numpy(float), grp[IM].to_numpy(float)
        re, im = np.concatenate([re, re[im > 0]]), np.concatenate([im, -im[im > 0]])
        f = fast.any() and cut is not None
        sel = (-re <= cut) if f else np.ones(re.shape, bool)
        ax.scatter(re[sel], im[sel], marker=markers[k % len(markers)], s=50, linewidths=1.5, color=f"C{k}",
                   zorder=3, label=f"scenario {name}")
        if f and ax_fast is not None:
            ax_fast.scatter(-re[~sel], im[~sel], marker=markers[k % len(markers)], s=40, linewidths=1.2,
                            color=f"C{k}", zorder=3)
    if ax_fast is not None:
        _fast_axis(ax_fast, cut, re_all[fast], im_col[fast])
        ax.set_title(f"slow modes (droop and filters): −Re λ ≤ {cut:.4g} 1/s", fontsize=9)
        fig.suptitle(title, fontsize=10)
    else:
        ax.set_title(title, fontsize=10)
    fig.legend(loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    fig.savefig(path, dpi=DPI)
    return path


def root_locus(eig, sigma: float, zeta_min: float, log: bool, title: str, path: Path,
               cut: float | None = None) -> Path:
    """Every eigenvalue at every grid point, coloured by the swept value (fast modes apart, as above)."""
    from matplotlib.colors import LogNorm, Normalize

    xcol = eig.columns[0]
    re, im, v = eig[RE].to_numpy(float), eig[IM].to_numpy(float), eig[xcol].to_numpy(float)
    fig, ax, ax_fast, fast = _panels(re, cut, 7.5, 5.0)
    slow = ~fast
    x0, x1, y = _limits(re[slow], im[slow], sigma)
    _constraint_region(ax, x0, x1, y, sigma, zeta_min)
    norm = LogNorm(v.min(), v.max()) if log else Normalize(v.min(), v.max())
    sc = ax.scatter(re[slow], im[slow], c=v[slow], cmap="viridis", norm=norm, s=12, zorder=3)
    first, last = (v == v.min()) & slow, (v == v.max()) & slow
    ax.scatter(re[first], im[first], marker="o", s=60, facecolors="none", edgecolors="k", zorder=4,
               label=f"start ({v.min():.4g})")
    ax.scatter(re[last], im[last], marker="s", s=60, facecolors="none", edgecolors="k", zorder=4,
               label=f"end ({v.max():.4g})")
    if ax_fast is not None:
        ax_fast.scatter(-re[fast], im[fast], c=v[fast], cmap="viridis", norm=norm, s=10, zorder=3)
        _fast_axis(ax_fast, cut, re[fast], im[fast])
        ax.set_title(f"slow modes (droop and filters): −Re λ ≤ {cut:.4g} 1/s", fontsize=9)
        fig.suptitle(title, fontsize=10)
        fig.colorbar(sc, ax=[ax, ax_fast], label=xcol)
    else:
        fig.colorbar(sc, ax=ax, label=xcol)
        ax.set_title(title, fontsize=10)
    fig.legend(loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    fig.savefig(path, dpi=DPI)
    return path


def sweep_curves(points, crossings, sigma: float, zeta_min: float, log: bool, title: str, path: Path) -> Path:
    """Spectral abscissa and smallest damping ratio against the swept value, crossings marked."""
    xcol = points.columns[0]
    ok = points[points["feasible"].astype(bool)]
    x = ok[xcol].to_numpy(float)
    fig = new_figure(7.0, 5.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    a = ok["critical Re λ (1/s)"].to_numpy(float)
    z = ok["min damping ratio ζ (-)"].to_numpy(float)
    ax1.plot(x, a, "o-", ms=3, color="C0", label="spectral abscissa max Re λ")
    ax2.plot(x, z, "o-", ms=3, color="C1", label="smallest damping ratio ζ")
    for ax, lim, vals in ((ax1, -sigma, a), (ax2, zeta_min, z)):
        lo, hi = float(np.min(vals)), float(np.max(vals))
        pad = 0.08 * max(hi - lo, 1e-9)
        lo, hi = min(lo, lim) - pad, max(hi, lim) + pad
        if ax is ax1:
            ax.axhspan(lim, max(hi, lim), **SHADE, label=f"violated ({_floors(sigma, 0.0)})")
        else:
            ax.axhspan(min(lo, lim), lim, **SHADE, label=f"violated (ζ < {zeta_min:g})")
        ax.axhline(lim, color="tab:red", lw=1.0)
        ax.set_ylim(lo, hi)
        ax.grid(True, color="0.92", lw=0.5)
    for i, row in enumerate(crossings.itertuples(index=False)):
        v = float(row[0])
        for ax in (ax1, ax2):
            ax.axvline(v, color="k", ls=":", lw=1.0, label=None)
        ax1.annotate(f"{v:.5g}\n{row[1]} → {row[2]}", (v, 0.95), xycoords=("data", "axes fraction"),
                     fontsize=7, ha="left", va="top", xytext=(3, -2 - 18 * (i % 3)), textcoords="offset points")
    if log:
        ax2.set_xscale("log")
    ax1.set_ylabel("max Re λ (1/s)")
    ax2.set_ylabel("min ζ (-)")
    ax2.set_xlabel(xcol)
    ax1.legend(loc="best", fontsize=8, framealpha=0.9)
    ax2.legend(loc="best", fontsize=8, framealpha=0.9)
    ax1.set_title(title, fontsize=10)
    fig.savefig(path, dpi=DPI)
    return path


_BIND_MARKERS = ("s", "^", "D", "v", "P", "*")


def _binding_label(what: str, rows) -> str:
    """Legend text of the points a constraint binds at: the field, and the nodes / DGs named there."""
    short = str(what).replace("constraints.", "")
    where = []
    if "binds at" in rows:
        for t in rows["binds at"].dropna():
            head = str(t).split(" voltage")[0].split(" loading")[0] if t else ""
            if head and head not in where and len(head) < 40 and not head.startswith(("mode", "frequency", "load")):
                where.append(head)
    return f"{short} binds" + (f" ({', '.join(where[:3])})" if where else "")


def tradeoff_curve(points, title: str, path: Path) -> Path:
    """The min-Z boundary against the droop factor (one curve per damping floor); below: infeasible."""
    fig = new_figure(7.0, 4.8)
    ax = fig.subplots()
    xcol, ycol, zcol = "droop factor (-)", "sum Z of the varied DGs (ohm)", "min damping ratio ζ_min (-)"
    for i, (zeta, grp) in enumerate(points.groupby(zcol, sort=True)):
        ok = grp[grp[ycol].notna()].sort_values(xcol)
        x, y = ok[xcol].to_numpy(float), ok[ycol].to_numpy(float)
        ax.plot(x, y, "o-", ms=4, color=f"C{i}", label=f"min-Z boundary, ζ ≥ {zeta:g}")
        if i == 0 and len(x):
            ax.fill_between(x, 0, y, **SHADE, label=f"below the ζ ≥ {zeta:g} boundary: a constraint violated")
        if "binding" in ok:          # which limit binds at each point: one marker per constraint
            for j, (what, b) in enumerate(ok.groupby(ok["binding"].fillna("?"), sort=True)):
                ax.plot(b[xcol].to_numpy(float), b[ycol].to_numpy(float), _BIND_MARKERS[j % len(_BIND_MARKERS)],
                        ms=8, mfc="none", color=f"C{i}", label=f"ζ ≥ {zeta:g}: {_binding_label(what, b)}")
        bad = grp[grp[ycol].isna()]
        if len(bad):
            ax.plot(bad[xcol].to_numpy(float), np.zeros(len(bad)), "x", color=f"C{i}",
                    label=f"no design (ζ ≥ {zeta:g})")
    ax.set_xlabel("droop factor (× the spec's droop gains)")
    ax.set_ylabel("Σ Z of the varied DGs (ohm)")
    ax.set_ylim(bottom=0)
    ax.grid(True, color="0.92", lw=0.5)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(title, fontsize=10)
    fig.savefig(path, dpi=DPI)
    return path


def _is_log_grid(values: np.ndarray) -> bool:
    """A geometric grid (``--log``): positive, equal ratios, unequal differences."""
    v = np.unique(values)
    if v.size < 3 or np.any(v <= 0):
        return False
    r, d = np.diff(np.log(v)), np.diff(v)
    return bool(np.allclose(r, r[0], rtol=1e-6) and not np.allclose(d, d[0], rtol=1e-6))


def _autoscale(ax, values: list[np.ndarray], pad: float = 0.06) -> None:
    """Y limits from ``values`` only (the online parts of the curves), padded."""
    v = np.concatenate([np.asarray(x, float).ravel() for x in values]) if values else np.array([])
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo if hi > lo else max(abs(hi), 1e-9) * 1e-3
    ax.set_ylim(lo - pad * span, hi + pad * span)


def draw_response(ax_f, ax_p, series: list[dict], per_unit: bool) -> None:
    """Frequency (Hz) and active power of every unit on two axes.

    ``series``: per unit ``label``, ``t`` (s), ``f`` (Hz), ``P`` (W), ``online`` (bool per
    sample), ``rating`` (VA or None), ``color``, ``style``. ``per_unit``: P in per unit of the
    unit's rating (else W). A unit that goes offline (tripped) is drawn thin and dashed after
    the trip and left out of the autoscale, so its drifting frequency does not flatten the others.
    """
    f_on, p_on = [], []
    for s in series:
        t, f, on = np.asarray(s["t"]), np.asarray(s["f"]), np.asarray(s["online"], bool)
        P = np.asarray(s["P"]) / s["rating"] if per_unit else np.asarray(s["P"])
        label = s["label"] + ("" if on.all() else " (tripped)")
        f_line, p_line = np.where(on, f, np.nan), np.where(on, P, np.nan)
        ax_f.plot(t, f_line, s["style"], color=s["color"], lw=1.3, label=label)
        ax_p.plot(t, p_line, s["style"], color=s["color"], lw=1.3, label=label)
        if not on.all():
            # offline part: drawn (thin, dashed) from the last online sample on, not autoscaled
            k = max(int(np.argmin(on)) - 1, 0)
            ax_f.plot(t[k:], f[k:], "--", color=s["color"], lw=0.8, alpha=0.7, scalex=False, scaley=False)
            ax_p.plot(t[k:], P[k:], "--", color=s["color"], lw=0.8, alpha=0.7, scalex=False, scaley=False)
        f_on.append(f[on])
        p_on.append(P[on])
    _autoscale(ax_f, f_on)
    _autoscale(ax_p, p_on)
    ax_f.set_ylabel("frequency (Hz)")
    ax_f.ticklabel_format(axis="y", useOffset=False)
    ax_p.set_ylabel("P (pu of the DG's rating)" if per_unit else "P (W)")
    ax_p.set_xlabel("time (s)")


def time_response(frame, events, title: str, path: Path, per_unit: bool | None = None) -> Path:
    """Frequency (Hz) and active power of every DG versus time (s), events dotted.

    ``per_unit``: P per unit of each DG's rating (default where the table has ``P (pu of
    rating)``, i.e. every DG has a rating), ``False``: watts.
    """
    fig = new_figure(7.5, 5.2)
    ax_f, ax_p = fig.subplots(2, 1, sharex=True)
    pu = "P (pu of rating)" in frame.columns if per_unit is None else per_unit and "P (pu of rating)" in frame.columns
    series = []
    for j, (unit, rows) in enumerate(frame.groupby("DG", sort=False)):
        P = rows["P (W)"].to_numpy(float)
        rating = None
        if pu:
            with np.errstate(invalid="ignore", divide="ignore"):     # P = 0 offline: 0/0, left out
                ratio = P / rows["P (pu of rating)"].to_numpy(float)
            rating = float(np.nanmedian(np.where(np.isfinite(ratio), ratio, np.nan)))
        online = rows["online (-)"].to_numpy(bool) if "online (-)" in rows else np.ones(len(rows), bool)
        series.append({"label": str(unit), "t": rows["time (s)"].to_numpy(float),
                       "f": rows["frequency (Hz)"].to_numpy(float), "P": P, "online": online,
                       "rating": rating, "color": f"C{j % 10}", "style": "-"})
    draw_response(ax_f, ax_p, series, pu)
    times = sorted(set(events["time (s)"])) if events is not None and len(events) else []
    for ax in (ax_f, ax_p):
        for t in times:
            ax.axvline(t, color="0.5", lw=0.8, ls=":")
        ax.grid(True, alpha=0.3)
    ax_f.set_title(title, fontsize=9)
    ax_f.legend(fontsize=8, ncol=min(4, max(1, len(series))), loc="best")
    fig.savefig(path, dpi=DPI)
    return path


def render_plots(tables: dict, spec, outdir: Path) -> list[Plot]:
    """Write every plot the tables allow into ``outdir``; return them in report order."""
    c = spec.constraints
    sigma, zeta_min = c.min_decay_rate, c.min_damping_ratio
    outdir = Path(outdir)
    plots: list[Plot] = []
    modes = tables.get("Modes")
    if modes is not None and len(modes) and {"scenario", RE, IM} <= set(modes.columns):
        p = eigenvalue_map(modes, sigma, zeta_min,
                           f"{spec.name}: eigenvalues of the reduced model (structural zero omitted)",
                           outdir / "eigenvalues.png", cut=slow_cutoff(spec))
        plots.append(Plot("eigenvalues", p, "Modes", "Eigenvalue map with damping-ratio lines; "
                          "shaded: the region that violates the constraints"))
    eig = tables.get("Sweep eigenvalues")
    if eig is not None and len(eig):
        log = _is_log_grid(eig.iloc[:, 0].to_numpy(float))
        p = root_locus(eig, sigma, zeta_min, log, f"{spec.name}: root locus over {eig.columns[0]}",
                       outdir / "root_locus.png", cut=slow_cutoff(spec))
        plots.append(Plot("root_locus", p, "Sweep eigenvalues", "Root locus coloured by the swept value; "
                          "shaded: the region that violates the constraints"))
    points = tables.get("Sweep")
    if points is not None and len(points) and "critical Re λ (1/s)" in points.columns:
        import pandas as pd

        crossings = tables.get("Crossings")
        if crossings is None:
            crossings = pd.DataFrame(columns=[points.columns[0], "from", "to"])
        log = _is_log_grid(points.iloc[:, 0].to_numpy(float))
        p = sweep_curves(points, crossings, sigma, zeta_min, log,
                         f"{spec.name}: stability over {points.columns[0]}", outdir / "stability.png")
        plots.append(Plot("stability", p, "Sweep", "Spectral abscissa and smallest damping ratio against the "
                          "swept value; dotted: located crossings"))
    trade = tables.get("Trade-off")
    if trade is not None and len(trade):
        p = tradeoff_curve(trade, f"{spec.name}: smallest coupling impedance against the droop gain",
                           outdir / "tradeoff.png")
        plots.append(Plot("tradeoff", p, "Trade-off", "Min-Z boundary over the droop factor: each point a "
                          "verified min-Z design; shaded: too little coupling for that droop"))
    sim = tables.get("Simulation")
    if sim is not None and len(sim) and {"time (s)", "DG", "frequency (Hz)", "P (W)"} <= set(sim.columns):
        meta = tables.get("Meta")
        units = dict(zip(meta["key"], meta["value"], strict=True)).get("plot_units") if meta is not None else None
        p = time_response(sim, tables.get("Events"), f"{spec.name}: nonlinear time response",
                          outdir / "time_response.png", per_unit=None if units is None else units == "pu")
        plots.append(Plot("time_response", p, "Simulation", "Frequency and active power of every DG; "
                          "dotted: events"))
    return plots
