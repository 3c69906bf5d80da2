"""Parameter paths: ``dgs.DG1.m``, ``loads["Load R18"].P``, ``dgs.*.coupling.Z``.

A path is a chain of segments separated by dots. A segment is either

- a bare name: any characters but ``.``, ``[``, ``]``, quotes and ``=`` (``DG1``, ``coupling``,
  ``*``; a space inside is kept when the whole path is one shell word, as in ``--param``), or
- a quoted name, for names with spaces, dots or other such characters (the pandapower importer
  creates ``Load R18``, ``Bus R11``): in brackets ``loads["Load R18"].P`` (or ``['Load R18']``),
  or after a dot ``loads."Load R18".P``. Inside the quotes everything is literal except the
  closing quote, which may be doubled to stand for itself (``['it''s']`` is ``it's``).

The same rule holds for ``--param``/``--scale`` of ``sweep``, the spec paths of ``simulate
--event`` (``"t=0.5 loads['Load R18'].P=50kW"``) and the keys of ``tolerances``.
:func:`split_path` turns a path into its segments, :func:`join_path` writes segments back,
quoting where needed, and :func:`split_items` cuts an event string into ``KEY=VALUE`` items
without breaking a quoted name.
"""

from __future__ import annotations

import re

from .errors import SpecError


class Quoted(str):
    """A path segment that was written in quotes: literal text, never the wildcard ``*``."""

    __slots__ = ()


def is_wildcard(segment: str) -> bool:
    """Whether ``segment`` (from :func:`split_path`) is the wildcard: a bare ``*``, not a quoted ``["*"]``."""
    return segment == "*" and not isinstance(segment, Quoted)


_BARE = re.compile(r"^[^.\[\]\"'=,\s]+$")          # written without quotes by join_path
_LOOSE = re.compile(r"^[^.\[\]\"'=]+$")               # accepted without quotes (spaces inside)


def _quoted(text: str, i: int, full: str) -> tuple[str, int]:
    """The quoted name starting at ``text[i]`` (a quote) and the index after its closing quote."""
    q = text[i]
    out = []
    j = i + 1
    while j < len(text):
        ch = text[j]
        if ch == q:
            if j + 1 < len(text) and text[j + 1] == q:      # a doubled quote stands for itself
                out.append(q)
                j += 2
                continue
            return "".join(out), j + 1
        out.append(ch)
        j += 1
    raise SpecError([(full, f"unclosed quote {q} in the path (a quoted name is written [\"NAME\"])")])


def split_path(path: str) -> list[str]:
    """The segments of ``path`` (module docstring); ``SpecError`` naming the path if malformed.

    Examples
    --------
    >>> split_path('loads["Load R18"].P')
    ['loads', 'Load R18', 'P']
    >>> split_path("dgs.*.coupling.Z")
    ['dgs', '*', 'coupling', 'Z']

    Quoted segments come back as :class:`Quoted` (a ``str``): ``loads["*"].P`` names a load called
    ``*``, it is not the wildcard (:func:`is_wildcard`).
    """
    text = path.strip()
    parts: list[str] = []
    i, n = 0, len(text)
    expect_segment = True
    while i < n:
        ch = text[i]
        if ch == "[":
            if expect_segment and parts:
                raise SpecError([(path, "empty segment before '[' in the path")])
            j = i + 1
            if j >= n or text[j] not in "\"'":
                raise SpecError([(path, "a bracket holds a quoted name: [\"NAME\"]")])
            name, j = _quoted(text, j, path)
            if j >= n or text[j] != "]":
                raise SpecError([(path, "expected ']' after the quoted name")])
            parts.append(Quoted(name))
            i = j + 1
            expect_segment = False
            continue
        if ch == ".":
            if expect_segment:
                raise SpecError([(path, "empty segment in the path (two dots, or a leading dot)")])
            expect_segment = True
            i += 1
            continue
        if not expect_segment:
            raise SpecError([(path, f"expected '.' or '[' at {text[i:]!r}")])
        if ch in "\"'":
            name, i = _quoted(text, i, path)
            name = Quoted(name)
        else:
            j = i
            while j < n and text[j] not in ".[":
                j += 1
            name, i = text[i:j].strip(), j
            if not _LOOSE.match(name):
                raise SpecError([(path, f"{name!r} needs quotes in a path: write [\"{name}\"]")])
        parts.append(name)
        expect_segment = False
    if expect_segment:
        raise SpecError([(path, "empty parameter path" if not parts else "the path ends with '.'")])
    return parts


def quote_name(name: str) -> str:
    """``name`` as a path segment: bare if it can be, else ``["name"]``-quoted (without the dot); a name
    ``*`` is always quoted (a bare ``*`` is the wildcard)."""
    if _BARE.match(name) and name != "*":
        return name
    return '["' + name.replace('"', '""') + '"]'


def join_path(parts: list[str] | tuple[str, ...]) -> str:
    """Segments back to a path, quoting the names that need it: ``loads["Load R18"].P``."""
    out = ""
    for k, p in enumerate(parts):
        q = "*" if is_wildcard(p) else quote_name(p)
        out += q if (k == 0 or q.startswith("[")) else "." + q
    return out


def split_items(text: str, option: str = "--event") -> list[str]:
    """Cut ``text`` at white space and commas outside quotes: ``KEY=VALUE`` items of an event."""
    items: list[str] = []
    cur: list[str] = []
    quote = ""
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""          # a doubled quote closes and reopens: the same characters result
            continue
        if ch in "\"'":
            quote = ch
            cur.append(ch)
        elif ch.isspace() or ch == ",":
            if cur:
                items.append("".join(cur))
                cur = []
        else:
            cur.append(ch)
    if quote:
        raise SpecError([(option, f"unclosed quote {quote} in {text!r}")])
    if cur:
        items.append("".join(cur))
    return items


def split_key_value(item: str) -> tuple[str, str] | None:
    """``KEY=VALUE`` at the first ``=`` outside quotes, or ``None`` when there is none."""
    quote = ""
    for k, ch in enumerate(item):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "=":
            return item[:k].strip(), item[k + 1:].strip()
    return None
