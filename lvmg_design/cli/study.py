"""``lvmg-design study``: Monte Carlo over the spec's tolerances."""

from __future__ import annotations

import click

from ..errors import SpecError
from .common import (
    EQUILIBRIUM_CHOICES,
    MODEL_CHOICES,
    check_report_target,
    emit_json_stream,
    flags,
    load,
    output_options,
    progress_bar,
    report_option,
    spec_argument,
)

#: rows of the per-sample table rendered at a time in ``--json``
ROWS_PER_CHUNK = 5000


@click.command()
@spec_argument
@click.option("--samples", type=click.IntRange(min=1), required=True, help="Number of Monte Carlo samples.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the draw (fixed seed, same numbers).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask scheduler address (tcp://host:8786); default: batches on this machine.")
@click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
              help="Equilibrium of the simplified model (overrides analysis.equilibrium).")
@click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
              help="Model fidelity (overrides analysis.model); network models are evaluated per sample.")
@report_option
@output_options
def study(spec: str, samples: int, seed: int, scheduler: str | None, equilibrium: str | None,
          model: str | None, report: str | None, as_json: bool) -> None:
    """Monte Carlo over the spec's tolerances: probability of meeting the constraints, worst case."""
    from ..study import run_study

    sp = load(spec)
    check_report_target(report, sp)
    with progress_bar(as_json, total=samples, unit="sample", desc="study") as bar, \
            flags(samples="--samples", scheduler="--scheduler", model="--model"):
        result = run_study(sp, samples, seed=seed, scheduler=scheduler, equilibrium=equilibrium,
                           progress=bar.update if bar else None, model=model)
    if report:
        try:
            from ..report import write_report
        except ImportError:
            raise SpecError([("--report", "the report writer is not available in this version")],
                            source="option") from None
        with flags(path="--report"):
            write_report(report, sp, result, "study", {"samples": samples, "seed": seed})
    if as_json:
        # the per-sample table streamed in batches: the memory stays that of one batch, not of a
        # million-row document (measured: 100000 samples as one document peaked at 0.79 GB)
        doc = result.to_dict(per_sample=False)
        if sp.gfls:                      # the grid-following fleet the study assumed (lvmg_design.gfl_tables)
            from ..gfl_tables import spec_rows

            doc.setdefault("gfls", spec_rows(sp))
        emit_json_stream(doc, "table",
                         (result.rows(i, i + ROWS_PER_CHUNK) for i in range(0, result.samples, ROWS_PER_CHUNK)))
        return
    from .. import _signals

    _signals.checkpoint()
    from ..gfl_tables import spec_lines

    head, _, rest = result.text().partition("\n")          # after the title line
    click.echo("\n".join([head, *spec_lines(sp, indent=""), *([rest] if rest else [])]))
