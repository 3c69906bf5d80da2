"""``lvmg-design simulate``."""

from __future__ import annotations

import click

from ..errors import SpecError
from .common import (
    MODEL_CHOICES,
    check_report_target,
    flags,
    load,
    output_options,
    progress_bar,
    report_option,
    show,
    spec_argument,
    write_requested_report,
)

#: the library's parameter names -> this command's flags (errors name the flags)
SIMULATE_FLAGS = {"events": "--event", "t_end": "--t-end", "dt": "--dt", "rtol": "--rtol", "atol": "--atol",
                  "scenario": "--scenario", "model": "--model"}


@click.command()
@spec_argument
@click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
              help="Model fidelity (overrides analysis.model).")
@click.option("--scenario", default=None, help="Scenario to start from (default: the first).")
@click.option("--t-end", "t_end", type=float, default=1.0, show_default=True, help="End time (s).")
@click.option("--event", "events", multiple=True, metavar='"t=T KEY=VALUE ..."',
              help="Event, repeatable: t=0.5 with load_scale=1.2, a spec path (dgs.DG1.m=0.006, "
                   "dgs.DG2.coupling.L=2mH, loads.load1.R=30) or trip=DG2.")
@click.option("--dt", type=float, default=1e-3, show_default=True, help="Output step (s).")
@click.option("--rtol", type=float, default=1e-10, show_default=True, help="CVODES relative tolerance.")
@click.option("--atol", type=float, default=1e-10, show_default=True, help="CVODES absolute tolerance.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write the frequency and active power of every DG versus time to this PNG.")
@click.option("--plot-units", type=click.Choice(["pu", "si"]), default="pu", show_default=True,
              help="P in the plots: per unit of each DG's rating (watts where a DG has none) or SI (W).")
@output_options
@report_option
def simulate(spec: str, model: str | None, scenario: str | None, t_end: float, events: tuple[str, ...],
             dt: float, rtol: float, atol: float, plot_path: str | None, plot_units: str, as_json: bool,
             report: str | None) -> None:
    """Nonlinear time-domain response from the equilibrium, with events; fitted mode vs eigenvalue."""
    from ..simulate import simulate as run

    if plot_path is not None and not plot_path.lower().endswith(".png"):
        raise SpecError([("--plot", f"expected a .png file, got {plot_path!r}")])
    s = load(spec)
    check_report_target(report, s)
    with progress_bar(as_json, total=t_end, unit="s", desc="simulate", leave=False,
                      bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s") as bar, flags(**SIMULATE_FLAGS):

        def progress(t: float) -> None:
            if bar is not None:
                bar.update(t - bar.n)

        result = run(s, model=model, scenario=scenario, events=events, t_end=t_end, dt=dt,
                     rtol=rtol, atol=atol, progress=progress)
    if plot_path is not None:
        from ..report.simulation_plots import plot_simulation

        try:
            plot_simulation(result, plot_path, per_unit=plot_units == "pu")
        except OSError as exc:
            raise SpecError([("--plot", f"cannot write {plot_path!r}: {exc.strerror or exc}")]) from None
    show(result, as_json, s)
    write_requested_report(report, s, result, as_json, meta={"plot_units": plot_units})
