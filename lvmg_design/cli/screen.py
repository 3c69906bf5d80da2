"""``lvmg-design screen``: the ``check`` of many specs (folders, globs, manifests), one table, worst first."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..errors import SpecError
from .common import EQUILIBRIUM_CHOICES, MODEL_CHOICES, emit_json, progress_bar

#: rows of the worst end of the table shown in the text summary and the JSON ``worst`` list
SHOWN = 10
DEFAULT_CACHE = ".lvmg-screen-cache"


def default_cache(out: str | None) -> Path:
    """Beside the output: ``.<out name>.cache/``; without ``--out``: ``.lvmg-screen-cache/`` here."""
    if out is None:
        return Path(DEFAULT_CACHE)
    p = Path(out)
    return p.with_name(f".{p.name}.cache")


@click.command()
@click.argument("inputs", nargs=-1, metavar="INPUT...")
@click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
              help="Model fidelity for every spec (overrides analysis.model; a manifest row's model wins).")
@click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
              help="Equilibrium of the simplified model (overrides analysis.equilibrium).")
@click.option("--min-damping", type=float, default=None, metavar="ZETA",
              help="Minimum damping ratio for every spec (overrides constraints.min_damping_ratio).")
@click.option("--min-decay", type=float, default=None, metavar="SIGMA",
              help="Minimum decay rate in 1/s for every spec (overrides constraints.min_decay_rate).")
@click.option("--design", type=click.Choice(["min-Z", "max-droop"]), default=None,
              help="Also design every spec: status and sum of Z (min-Z) or droop factor (max-droop).")
@click.option("--factors/--no-factors", default=True, show_default=True,
              help="Locate the Z and m factors (check's margins along the coupling and droop directions; "
                   "about 18 analyses per scenario each). --no-factors: verdict, margins, critical mode only.")
@click.option("--out", "--report", "out", default=None, metavar="PATH",
              help="Write the table: X.xlsx, X.csv (one file), X.parquet, or X.md (the counts and the worst "
                   "rows); the margin plot X_margins.png beside. --report is the same option.")
@click.option("--cache", "cache", default=None, metavar="DIR",
              help="Result cache and journal (default: .<out name>.cache beside --out, else ./.lvmg-screen-cache).")
@click.option("--workers", type=int, default=None, metavar="N",
              help="Worker processes on this machine (default: the CPU count).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:8786): run on that cluster instead of local workers.")
@click.option("--spec-timeout", type=float, default=None, metavar="SECONDS",
              help="Time budget per spec; a spec over it is stopped (its worker killed) and marked timeout.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON summary on stdout and nothing else.")
def screen(inputs: tuple[str, ...], model: str | None, equilibrium: str | None, min_damping: float | None,
           min_decay: float | None, design: str | None, factors: bool, out: str | None, cache: str | None,
           workers: int | None, scheduler: str | None, spec_timeout: float | None, as_json: bool) -> None:
    """Check many fleets at once: one row per spec and scenario, worst first (exit 1: any fails).

    INPUT is a folder (every .yaml/.yml below it), a quoted glob ('feeders/**/*.yaml'), a spec
    file, or a manifest (.csv, or .yaml with a 'specs:' list) naming spec files or pandapower
    sources with DG connection requests, with per-row overrides (load_scale, constraints, model).
    Results are cached by content: a re-run computes only new or edited specs.
    """
    import os

    from ..limits import params_from_click
    from ..report.screen import Journal, check_target, write_table
    from ..safety import check_options
    from ..screen import Options, collect, failed, package_version, summary
    from ..screen_pool import run_screen

    if not inputs:
        raise SpecError([("INPUT", "name at least one folder, glob, manifest or spec file")])
    check_options(params_from_click()[0])           # --min-damping / --min-decay ranges
    if workers is not None and workers < 1:
        raise SpecError([("--workers", f"must be at least 1, got {workers}")])
    if workers is not None and scheduler is not None:
        raise SpecError([("--workers", "give --workers or --scheduler, not both (Dask has its own workers)")])
    if spec_timeout is not None and not (spec_timeout > 0 and spec_timeout < 1e7):
        raise SpecError([("--spec-timeout", f"must be a positive number of seconds, got {spec_timeout}")])
    target = check_target(out) if out is not None else None
    cache_dir = Path(cache) if cache is not None else default_cache(out)
    if cache_dir.exists() and not cache_dir.is_dir():
        raise SpecError([("--cache", f"{cache_dir} exists and is not a folder")])
    items = collect(list(inputs))
    options = Options(model=model, equilibrium=equilibrium, min_damping=min_damping, min_decay=min_decay,
                      design=design, factors=factors)
    n_workers = workers or os.cpu_count() or 1
    if not as_json:
        from tqdm import tqdm

        tqdm.monitor_interval = 0        # no monitor thread: the local workers are forked from a one-thread process
    journal = Journal(cache_dir)
    t0 = time.perf_counter()
    try:
        records = journal.load()
        with progress_bar(as_json, total=len(items), unit="spec", desc="screen") as bar:
            outcome = run_screen(items, options, cached=records, record=journal.append, workers=n_workers,
                                 scheduler=scheduler, timeout=spec_timeout,
                                 progress=bar.update if bar else None)
        journal.compact(journal.load())
    finally:
        journal.close()
    seconds = time.perf_counter() - t0
    rows = outcome.rows
    doc = summary(rows, len(items))
    doc.update({
        "command": "screen", "model": model, "design": design, "factors": factors,
        "computed": outcome.computed, "cached": outcome.cached, "unreadable": outcome.unreadable,
        "seconds": seconds, "specs_per_second": outcome.computed / seconds if outcome.computed and seconds else None,
        "workers": None if scheduler else n_workers, "scheduler": scheduler, "spec_timeout": spec_timeout,
        "cache": str(cache_dir), "out": str(target) if target else None, "plot": None,
    })
    if target is not None:
        meta = {"command": "lvmg-design screen " + " ".join(inputs), "version": package_version(),
                "model": model, "equilibrium": equilibrium, "design": design, "factors": factors,
                "min_damping": min_damping, "min_decay": min_decay,
                "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
        try:
            written = write_table(target, rows, {k: v for k, v in doc.items() if k != "worst"}, meta)
        except OSError as exc:
            raise SpecError([("--out", f"cannot write {target} ({exc.strerror or exc})")]) from None
        doc["plot"] = str(written[1])
    doc["worst"] = rows[:SHOWN]
    doc["failed_specs"] = sorted({r["spec"] for r in rows if failed(r)})
    if target is None:
        doc["table"] = rows
    if as_json:
        emit_json(doc)
    else:
        click.echo(_text(doc, rows))
    if not doc["pass"]:
        from .common import Failed

        raise Failed


def _text(doc: dict, rows: list[dict]) -> str:
    st = doc["statuses"]
    lines = [f"screened {doc['specs']} specs ({doc['rows']} rows): {doc['passed_rows']} pass, "
             f"{doc['failed_rows']} fail (of which {st.get('infeasible', 0)} infeasible), "
             f"{st.get('error', 0)} error, {st.get('timeout', 0)} timeout",
             f"computed {doc['computed']}, from the cache {doc['cached']} ({doc['cache']}); "
             f"{doc['seconds']:.1f} s" + (f", {doc['specs_per_second']:.1f} specs/s computed"
                                          if doc["specs_per_second"] else "")]
    shown = [r for r in rows[:SHOWN]]
    if shown:
        lines.append("worst first:")
        for r in shown:
            verdict = {True: "pass", False: "FAIL"}.get(r.get("pass"), "-")
            rel = r.get("relative margin (-)")
            what = r.get("error") or (f"binding {r.get('binding')}, relative margin {rel:.3g}" if rel is not None
                                      else f"binding {r.get('binding')}")
            lines.append(f"  {verdict:4} {r.get('status'):10} {r['spec']} [{r.get('scenario') or '-'}]: {what}")
    if doc.get("out"):
        lines.append(f"table: {doc['out']}; margin plot: {doc['plot']}")
    lines.append("all specs pass" if doc["pass"] else f"{doc['specs_failed']} spec(s) do not pass")
    return "\n".join(lines)
