"""Reference tables generated from the code, so that they cannot drift from it.

``spec-keys``
    every key of the spec (``lvmg_design.spec.Spec``, the pydantic schema): path, accepted values
    or type, unit, default and description, read from the same field metadata as the report's
    Inputs sheet.
``cli-reference``
    the ``--help`` text of every ``lvmg-design`` command, from the click group itself.
``public-api``
    the autosummary table of ``lvmg_design.__all__``.
``feature-toctree``
    a toctree of the named pages that exist (the feature pages of other branches).

Two docstring helpers keep the product's docstrings as they are (plain numpydoc written for a
reader of the code, with ``|λ|`` for a modulus):

- ``autodoc-process-docstring``: a ``|`` outside an inline literal is escaped, so that ``|λ|`` reads
  as a modulus instead of an undefined reStructuredText substitution, and a field list that prose
  follows ends with a blank line;
- ``missing-reference``: a reference to a public name (``lvmg_design.analyze``) resolves to where the
  object is defined (``lvmg_design.analysis.analyze``), so the API summary links to the module pages
  that document each object once.
"""

from __future__ import annotations

import enum
import re
import typing
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from sphinx import addnodes
from sphinx.directives.other import TocTree
from sphinx.ext.autosummary import Autosummary


def _table(header: list[str], rows: list[list[Any]], widths: list[int]) -> nodes.table:
    """A docutils table; a cell is text, or ``("code", text)`` for an inline literal."""
    table = nodes.table(classes=["lvmg-reference"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)

    def cell(value: Any) -> nodes.entry:
        entry = nodes.entry()
        para = nodes.paragraph()
        if isinstance(value, tuple) and value[0] == "code":
            para += nodes.literal(text=value[1])
        else:
            para += nodes.Text(str(value))
        entry += para
        return entry

    head = nodes.thead()
    row = nodes.row()
    for h in header:
        row += cell(h)
    head += row
    group += head
    body = nodes.tbody()
    for r in rows:
        row = nodes.row()
        for v in r:
            row += cell(v)
        body += row
    group += body
    return table


def _inner_types(annotation: Any) -> list[Any]:
    """Every type named inside an annotation (``Annotated``, unions, ``list[...]``)."""
    out: list[Any] = []
    stack = [annotation]
    while stack:
        ann = stack.pop()
        out.append(ann)
        stack.extend(a for a in typing.get_args(ann) if not isinstance(a, str | int | float))
    return out


def _literals(annotation: Any) -> list[Any]:
    for ann in _inner_types(annotation):
        if typing.get_origin(ann) is typing.Literal:
            return list(typing.get_args(ann))
    return []


def _kind(annotation: Any) -> str:
    """A short reader's name of a field's type."""
    choices = _literals(annotation)
    if choices:
        return " | ".join(str(c) for c in choices)
    names = []
    for ann in _inner_types(annotation):
        origin = typing.get_origin(ann)
        if origin in (list, tuple, dict):
            return {list: "list", tuple: "pair", dict: "mapping"}[origin]
        if isinstance(ann, type) and issubclass(ann, enum.Enum):
            return " | ".join(str(m.value) for m in ann)
        if ann in (float, int, str, bool):
            names.append({float: "number", int: "integer", str: "text", bool: "true/false"}[ann])
    return names[0] if names else ""


# What a key means where the schema carries no description (mappings, and a few design keys); the
# schema's own description wins wherever it has one. Units of the bounds pairs likewise.
FALLBACK = {
    "system": ("", "the electrical system: phases, nominal voltage and frequency, droop set-points"),
    "dgs[]": ("", "the DGs (inverters); one entry per unit or class of identical units"),
    "dgs[].coupling": ("", "coupling impedance between the droop voltage and the node: {R, L}, {R, X} or {Z, theta}"),
    "loads[]": ("", "constant-impedance loads: series {R, X} or {R, L}, or {P, Q} drawn at nominal voltage"),
    "lines[]": ("", "lines between nodes (network models; the simplified model neglects them): R with X or L"),
    "scenarios[]": ("", "load scenarios; check and the designs must hold in every one"),
    "analysis": ("", "the model fidelity and the equilibrium method"),
    "constraints": ("", "what 'stable enough' means for check and the designs"),
    "design": ("", "what min-Z and max-droop may change, and how a design is found and verified"),
    "design.min_Z": ("", "lvmg-design min-Z"),
    "design.min_Z.keep": ("", "angle: theta fixed, |Z| varied; none: R and X free"),
    "design.min_Z.common_scale": ("", "true: one factor scales every varied coupling"),
    "design.min_Z.bounds": ("", "bounds of the varied couplings"),
    "design.min_Z.bounds.Z": ("ohm", "[lower, upper] of every varied |Z|"),
    "design.max_droop": ("", "lvmg-design max-droop"),
    "design.max_droop.vary": ("", "the droop gains varied: m (P-f), n (Q-V) or both"),
    "design.max_droop.proportional": ("", "true: one factor k scales every DG's droop (m_i, n_i ∝ 1/rating kept)"),
    "design.max_droop.bounds": ("", "bounds of the varied gains"),
    "design.max_droop.bounds.m": ("rad/s/W", "[lower, upper] of every varied m"),
    "design.max_droop.bounds.n": ("V/var", "[lower, upper] of every varied n"),
}


def _text(value: Any) -> str:
    """A default as it is written in YAML."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def _default(field: Any) -> str:
    from pydantic import BaseModel
    from pydantic_core import PydanticUndefined

    if field.is_required():
        return "required"
    if field.default_factory is not None:
        try:
            value = field.default_factory()
        except TypeError:
            return ""
        if isinstance(value, list) and value and isinstance(value[0], BaseModel):
            return "; ".join(str(v.model_dump(exclude_defaults=True)) for v in value)
        return str(value) if value not in ([], {}) else "empty"
    if field.default is PydanticUndefined:
        return ""
    if isinstance(field.default, BaseModel):
        return "optional"
    return "optional" if field.default is None else _text(field.default)


def spec_rows() -> list[list[Any]]:
    """[key, type, unit, default, description] of every spec field, depth first."""
    from pydantic import BaseModel

    from lvmg_design.spec import Spec, _field_doc

    rows: list[list[Any]] = []

    def models_in(annotation: Any) -> list[type[BaseModel]]:
        return [a for a in _inner_types(annotation) if isinstance(a, type) and issubclass(a, BaseModel)]

    def walk(model: type[BaseModel], prefix: str) -> None:
        for key, field in model.model_fields.items():
            name = field.alias or key
            path = f"{prefix}.{name}" if prefix else name
            inner = models_in(field.annotation)
            is_list = any(typing.get_origin(a) is list for a in _inner_types(field.annotation))
            unit, description = _field_doc(field)
            key_path = path + ("[]" if inner and is_list else "")
            if key_path in FALLBACK:
                unit = unit or FALLBACK[key_path][0]
                description = description or FALLBACK[key_path][1]
            if inner:
                if is_list:
                    path += "[]"
                kind = "list of mappings" if is_list else "mapping"
                if _literals(field.annotation):
                    kind = f"{_kind(field.annotation)} or mapping"
                rows.append([("code", path), kind, unit, _default(field), description])
                walk(inner[0], path)
            else:
                if typing.get_origin(field.annotation) is dict or any(
                        typing.get_origin(a) is dict for a in _inner_types(field.annotation)):
                    path += ".<PATH>"
                rows.append([("code", path), _kind(field.annotation), unit or "", _default(field), description])

    walk(Spec, "")
    return rows


class SpecKeys(Directive):
    """Table of every spec key."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        return [_table(["key", "type / values", "unit", "default", "description"], spec_rows(),
                       [22, 14, 8, 12, 44])]


def cli_help() -> list[tuple[str, str]]:
    """(command name, its --help text) for the group and every command, in the group's order."""
    import click

    from lvmg_design.cli.main import cli

    out = []
    with click.Context(cli, info_name="lvmg-design", terminal_width=100, max_content_width=100) as ctx:
        out.append(("lvmg-design", cli.get_help(ctx)))
        for name in cli.list_commands(ctx):
            command = cli.get_command(ctx, name)
            with click.Context(command, info_name=name, parent=ctx, terminal_width=100,
                               max_content_width=100) as sub:
                out.append((f"lvmg-design {name}", command.get_help(sub)))
    return out


class CliReference(Directive):
    """The --help of every command, each under its own rubric."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        out: list[nodes.Node] = []
        for name, text in cli_help():
            out.append(nodes.rubric(text=name))
            block = nodes.literal_block(text, text)
            block["language"] = "text"
            out.append(block)
        return out


_LITERAL = re.compile(r"(``.+?``)")
_FIELD = re.compile(r"^:(param|type|returns?|rtype|raises?|ivar|vartype|var|keyword|kwtype|yields?|meta)\b[^`]*:")


def escape_bars(line: str) -> str:
    """Escape ``|`` outside inline literals (``|λ|`` is a modulus, not a substitution reference).

    A line block (a line starting with ``| ``) is left alone.
    """
    if "|" not in line or line.lstrip().startswith("| "):
        return line
    parts = _LITERAL.split(line)
    return "".join(p if p.startswith("``") and p.endswith("``") and len(p) > 4
                   else re.sub(r"(?<!\\)\|", r"\\|", p) for p in parts)


def end_field_lists(lines: list[str]) -> list[str]:
    """A blank line after a field list that a paragraph follows directly.

    Napoleon turns a numpydoc ``Parameters`` section into ``:param x:`` fields and drops the blank
    line before a paragraph that follows the section (``Parameters`` ... then prose), which
    docutils reports as "Field list ends without a blank line".
    """
    out: list[str] = []
    in_fields = False
    for line in lines:
        if _FIELD.match(line):
            in_fields = True
        elif in_fields and line and not line[0].isspace():
            out.append("")
            in_fields = False
        elif not line.strip():
            in_fields = False
        out.append(line)
    return out


def _process_docstring(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = end_field_lists([escape_bars(line) for line in lines])


def canonical_name(target: str) -> str | None:
    """``lvmg_design.NAME`` of the public API -> where the object is defined (or None)."""
    if not target.startswith("lvmg_design.") or target.count(".") != 1:
        return None
    import lvmg_design

    name = target.split(".", 1)[1]
    if name not in lvmg_design.__all__:
        return None
    obj = getattr(lvmg_design, name)
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if not module or not qualname or f"{module}.{qualname}" == target:
        return None
    return f"{module}.{qualname}"


def _public_reference(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Resolve ``lvmg_design.NAME`` of the public API to the object's defining module."""
    if node.get("refdomain") != "py":
        return None
    canonical = canonical_name(node.get("reftarget", ""))
    if not canonical:
        return None
    domain = env.get_domain("py")
    node["reftarget"] = canonical
    return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], node["reftarget"],
                               node, contnode)


class FeatureToctree(TocTree):
    """A toctree of the pages that exist among those named (feature pages of other branches).

    A glob toctree would warn for a name without a page (and Sphinx 9 gives that warning no type,
    so ``suppress_warnings`` cannot hold it back); this one lists only the pages found and renders
    nothing when there is none.
    """

    def run(self) -> list[nodes.Node]:
        found = self.env.found_docs
        names = [line.strip() for line in self.content if line.strip() in found]
        if not names:
            return []
        self.content = StringList(names, source=self.content.source(0))
        return super().run()


class PublicApi(Autosummary):
    """The autosummary table of every name in ``lvmg_design.__all__`` (so a new public name shows).

    Used after ``.. currentmodule:: lvmg_design``; no stub pages (each name links to the module
    page that documents it, through :func:`_public_reference`).
    """

    has_content = False

    def run(self) -> list[nodes.Node]:
        import lvmg_design

        names = [name for name in lvmg_design.__all__ if not name.startswith("_")]
        self.content = StringList(names, source="lvmg_design.__all__")
        result = super().run()
        for node in result:                # lvmg_design.check is also a module: link the function
            for ref in node.findall(addnodes.pending_xref):
                canonical = canonical_name(ref.get("reftarget", ""))
                if canonical:
                    ref["reftarget"] = canonical
        return result


def module_names() -> list[str]:
    """Every module and package of ``lvmg_design`` (private ones left out), sorted."""
    import pkgutil

    import lvmg_design

    names = ["lvmg_design"]
    for info in pkgutil.walk_packages(lvmg_design.__path__, prefix="lvmg_design."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def write_module_pages(app: Any) -> None:
    """One page per module under ``api/modules/`` (git-ignored), each an ``automodule``.

    Written here rather than by autosummary's stubs because four modules share their name with the
    function the package exports (``lvmg_design.check`` is the function after ``import
    lvmg_design``), which autosummary resolves to the function; ``automodule`` imports the module.
    ``:ignore-module-all:`` keeps a package page to its own members, so that every object is
    documented once, on the page of the module that defines it.
    """
    from pathlib import Path

    if not app.config.lvmg_module_pages:
        return
    folder = Path(app.srcdir) / "api" / "modules"
    folder.mkdir(parents=True, exist_ok=True)
    wanted = set()
    for name in module_names():
        page = folder / f"{name}.rst"
        wanted.add(page.name)
        text = f"{name}\n{'=' * len(name)}\n\n.. automodule:: {name}\n   :members:\n   :ignore-module-all:\n"
        if not page.exists() or page.read_text(encoding="utf-8") != text:
            page.write_text(text, encoding="utf-8")
    for page in folder.glob("*.rst"):
        if page.name not in wanted:          # a module that moved away
            page.unlink()


def setup(app: Any) -> dict[str, Any]:
    app.setup_extension("sphinx.ext.autodoc")
    app.setup_extension("sphinx.ext.autosummary")
    app.add_config_value("lvmg_module_pages", False, "env")
    app.add_directive("spec-keys", SpecKeys)
    app.add_directive("cli-reference", CliReference)
    app.add_directive("feature-toctree", FeatureToctree)
    app.add_directive("public-api", PublicApi)
    app.connect("builder-inited", write_module_pages)
    app.connect("autodoc-process-docstring", _process_docstring)
    app.connect("missing-reference", _public_reference)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


