"""Options and helpers every command shares (one definition of each)."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click

from ..errors import SpecError

MODEL_CHOICES = ["simplified", "network-static", "network-dynamic", "detailed"]
EQUILIBRIUM_CHOICES = ["auto", "analytic", "exact"]


class Failed(Exception):
    """A command finished with a negative answer (exit 1) after printing it."""


@contextmanager
def flags(**names: str) -> Iterator[None]:
    """Errors of the library call inside name its parameters; show them as these flags."""
    try:
        yield
    except SpecError as exc:
        raise exc.with_flags(names) from None


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    return obj


def emit_json(doc: dict) -> None:
    """One JSON document on stdout, nothing else there (never after an interrupt)."""
    from .. import _signals

    _signals.checkpoint()
    click.echo(json.dumps(_jsonable(doc), indent=2, allow_nan=False))


def emit_json_stream(doc: dict, key: str, chunks) -> None:
    """``doc`` with ``doc[key]`` = the concatenated lists of ``chunks``, as one JSON document on stdout,
    written chunk by chunk (memory of one chunk; the same document as :func:`emit_json` would print,
    up to white space)."""
    from .. import _signals

    _signals.checkpoint()
    head = json.dumps(_jsonable(doc), indent=2, allow_nan=False)
    out = sys.stdout
    out.write(head[:-2] + (",\n" if doc else "\n") + f'  {json.dumps(key)}: [')
    first = True
    for rows in chunks:
        _signals.checkpoint()
        text = ",\n    ".join(json.dumps(_jsonable(r), allow_nan=False) for r in rows)
        if text:
            out.write(("\n    " if first else ",\n    ") + text)
            first = False
    out.write("\n  ]\n}\n")
    out.flush()


def load(spec_path: str, overrides: dict[str, Any] | None = None):
    """Load the spec and apply CLI overrides (``--min-damping`` and the like)."""
    from ..spec import load_spec

    spec = load_spec(spec_path)
    for path, value in (overrides or {}).items():
        if value is not None:
            try:
                spec = spec.replace(path, value)
            except SpecError as exc:
                raise SpecError(exc.problems, source="option") from None
    from ..limits import before_work

    before_work(spec)       # option ranges, work budgets, --report/--plot/--out paths: exit 2 before work
    from ..models.gfl import require_grid_forming

    require_grid_forming(spec, spec.scenarios[0].name)   # GFL units alone: no operating point, exit 1
    return spec


def spec_argument(f: Callable) -> Callable:
    return click.argument("spec", type=click.Path(dir_okay=False))(f)


def model_options(f: Callable) -> Callable:
    f = click.option("--equilibrium", type=click.Choice(EQUILIBRIUM_CHOICES), default=None,
                     help="Equilibrium of the simplified model (overrides analysis.equilibrium).")(f)
    f = click.option("--model", type=click.Choice(MODEL_CHOICES), default=None,
                     help="Model fidelity (overrides analysis.model).")(f)
    return f


def output_options(f: Callable) -> Callable:
    f = click.option("--json", "as_json", is_flag=True,
                     help="Print one JSON document on stdout and nothing else.")(f)
    return f


REPORT_HELP = ("Also write a report: X.xlsx, X.md (+ PNGs), X.csv (a folder of CSV files), a folder, or "
               "'default' (reports/<spec name>/ with all three forms).")


def report_option(f: Callable) -> Callable:
    return click.option("--report", default=None, metavar="PATH", help=REPORT_HELP)(f)


def check_report_target(report: str | None, spec) -> None:
    """Validate ``--report`` before any computation (a bad suffix exits 2 at once)."""
    if report is not None:
        from ..report import resolve

        with flags(path="--report"):
            resolve(report, spec.name)


def command_line() -> str:
    """The command as typed (reconstructed from the click context), for the report's Meta."""
    import shlex

    ctx = click.get_current_context()
    parts = [ctx.command_path]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if isinstance(param, click.Argument):
            parts.append(shlex.quote(str(value)))
        elif value is None or value is False or value == param.default:
            continue
        elif param.is_flag:
            parts.append(param.opts[0])
        else:
            parts += [param.opts[0], shlex.quote(str(value))]
    return " ".join(parts)


def write_requested_report(report: str | None, spec, result, as_json: bool, meta: dict | None = None,
                  announce: bool = True) -> str | None:
    """Write the report; print (or, with ``announce=False``, return) the ``report: ...`` line."""
    if report is None:
        return None
    from ..report import write_report

    with flags(path="--report"):
        written = write_report(report, spec, result, command_line(), meta)
    if as_json:
        return None
    shown = sorted({str(p) for p in written if not str(p).endswith(".png")})
    line = f"report: {', '.join(shown)}"
    if announce:
        click.echo(line)
    return line


def _override(spec, option: str, path: str, value: Any):
    """``spec`` with ``path`` set from a command-line option; errors name the option and the field
    (``--min-damping: constraints.min_damping_ratio: ...``, the same in every command)."""
    if value is None:
        return spec
    try:
        return spec.replace(path, value)
    except SpecError as exc:
        raise SpecError([(option, "; ".join(f"{p}: {m}" if p else m for p, m in exc.problems))]) from None


def constraint_options(f: Callable) -> Callable:
    """``--min-damping`` and ``--min-decay``: the constraint floors, overriding the spec."""
    f = click.option("--min-decay", type=float, default=None, metavar="SIGMA",
                     help="Minimum decay rate in 1/s: Re λ <= -SIGMA (overrides constraints.min_decay_rate).")(f)
    f = click.option("--min-damping", type=float, default=None, metavar="ZETA",
                     help="Minimum damping ratio (overrides constraints.min_damping_ratio).")(f)
    return f


def with_constraints(spec, min_damping: float | None, min_decay: float | None):
    """``spec`` with the ``--min-damping`` / ``--min-decay`` overrides applied."""
    spec = _override(spec, "--min-damping", "constraints.min_damping_ratio", min_damping)
    return _override(spec, "--min-decay", "constraints.min_decay_rate", min_decay)


@contextmanager
def progress_bar(as_json: bool, **tqdm_args: Any) -> Iterator[Any]:
    """A tqdm bar on stderr when it is a terminal and the output is not JSON; else ``None``."""
    bar = None
    if not as_json and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(file=sys.stderr, **tqdm_args)
    try:
        yield bar
    finally:
        if bar is not None:
            bar.close()


def show(result, as_json: bool, spec=None) -> None:
    """The result on stdout: its JSON document, or its text (:mod:`lvmg_design.text`); nothing is claimed
    after an interrupt (:func:`lvmg_design._signals.checkpoint`).

    ``spec``: where it has grid-following units, the JSON gains ``gfls`` (the fleet the result assumed,
    :func:`lvmg_design.gfl_tables.spec_rows`) and the text its ``GFL units`` block.
    """
    from .. import _signals

    _signals.checkpoint()
    gfls = spec is not None and bool(getattr(spec, "gfls", None))
    if as_json:
        doc = result.to_dict()
        if gfls and isinstance(doc, dict) and "gfls" not in doc:
            from ..gfl_tables import spec_rows

            doc["gfls"] = spec_rows(spec)
        emit_json(doc)
    else:
        text = result.text()
        if gfls:
            from ..gfl_tables import spec_lines

            head, _, rest = text.partition("\n")          # after the title line, before the verdict
            text = "\n".join([head, *spec_lines(spec, indent=""), *([rest] if rest else [])])
        click.echo(text)
