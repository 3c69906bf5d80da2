"""``lvmg-design import-pandapower``: a spec from a pandapower net."""

from __future__ import annotations

import click

from ..errors import SpecError
from .common import emit_json, output_options


@click.command("import-pandapower")
@click.argument("source")
@click.option("--dg", "dg", multiple=True, required=True,
              help="BUS:RATING, e.g. 'Bus R11:50 kVA' (repeat for every DG; BUS is a bus name or index).")
@click.option("--name", default="pandapower-feeder", show_default=True, help="Spec name.")
@click.option("--m-pu", type=float, default=0.01, show_default=True,
              help="Frequency droop: per-unit drop of w_n at rated power.")
@click.option("--n-pu", type=float, default=0.05, show_default=True,
              help="Voltage droop: per-unit drop of V_n at rated reactive power.")
@click.option("--coupling-pu", default="0.02,0.1", show_default=True,
              help="Coupling r,x in per unit of each DG's base impedance p·V_n²/S.")
@click.option("--scenario", "scenario", multiple=True,
              help="NAME=LOAD_SCALE operating scenario (repeat; default one nominal scenario).")
@click.option("--loads", "loads", type=click.Choice(["impedance", "net"]), default="impedance", show_default=True,
              help="impedance: constant-impedance loads; net: the net's const_z/const_i percent (rest "
                   "constant power, as pandapower's power flow).")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write the spec YAML here (default: print it).")
@output_options
def import_pandapower(source: str, dg: tuple[str, ...], name: str, m_pu: float, n_pu: float,
                      coupling_pu: str, scenario: tuple[str, ...], loads: str, out: str | None,
                      as_json: bool) -> None:
    """Turn a pandapower net (JSON file, or networks:FUNCTION) into a spec with DGs at named buses."""
    from ..limits import check_flags

    check_flags()           # --m-pu, --n-pu ranges and the --out path, before any work
    from ..importers.pandapower import load_net, parse_placements, rating_warnings, spec_from_pandapower
    from ..report.spec_file import spec_yaml, write_spec_file
    from ..spec import parse_spec

    placements = parse_placements(list(dg), "--dg")
    try:
        r_pu, x_pu = (float(v) for v in coupling_pu.split(","))
    except ValueError:
        raise SpecError([("--coupling-pu", f"expected r,x (two numbers), got {coupling_pu!r}")]) from None
    scenarios = []
    for i, item in enumerate(scenario):
        label, sep, value = item.partition("=")
        try:
            scenarios.append({"name": label.strip(), "load_scale": float(value)})
        except ValueError:
            raise SpecError([(f"--scenario[{i}]", f"expected NAME=LOAD_SCALE, got {item!r}")]) from None
        if not sep or not label.strip():
            raise SpecError([(f"--scenario[{i}]", f"expected NAME=LOAD_SCALE, got {item!r}")])
    net = load_net(source)
    data, notes = spec_from_pandapower(net, placements, name=name, m_pu=m_pu, n_pu=n_pu,
                                       coupling_pu=(r_pu, x_pu), loads=loads)
    if scenarios:
        data["scenarios"] = scenarios
    text = spec_yaml(data, [])
    parse_spec(text, source="imported spec")          # the result must be a valid spec
    import shlex

    argv = ["lvmg-design", "import-pandapower", source, *[a for d in dg for a in ("--dg", d)],
            "--name", name, "--m-pu", str(m_pu), "--n-pu", str(n_pu), "--coupling-pu", coupling_pu,
            *[a for sc in scenario for a in ("--scenario", sc)], *(["--loads", loads] if loads != "impedance" else [])]
    warnings = rating_warnings(data)
    for w in warnings:
        click.echo(f"lvmg-design: warning: {w}", err=True)
    header = "".join(f"# warning: {w}\n" for w in warnings) + "".join(f"# note: {n}\n" for n in notes)
    header = f"# imported from pandapower by: {shlex.join(argv)}\n" + header
    if out:
        try:
            write_spec_file(out, header + text)        # atomic: the old file or the whole new one
        except OSError as exc:
            raise SpecError([("--out", f"cannot write {out} ({exc.strerror})")]) from None
    if as_json:
        emit_json({"spec": data, "notes": notes, "warnings": warnings, "written": out})
    elif out:
        click.echo(f"wrote {out}: {len(data['dgs'])} DGs, {len(data['loads'])} loads, {len(data['lines'])} lines")
        for n in notes:
            click.echo(f"note: {n}")
    else:
        click.echo(header + text, nl=False)
