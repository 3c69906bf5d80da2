"""Reading a spec file safely: a regular file of bounded size, YAML without duplicate keys or alias bombs.

``read_spec_text(path)`` refuses special files (``/dev/zero``, a FIFO, a folder) before opening
them, and files larger than the size budget; ``load_yaml(text)`` parses with libyaml where
available, rejects a mapping that repeats a key (YAML's "last wins" would silently drop a value),
and measures the size the document would have once its aliases are expanded *before* building
any Python object, so a kilobyte "billion laughs" document is refused in microseconds instead of
filling the memory. Every refusal is a :class:`~lvmg_design.errors.SpecError` with one short line.

Budgets (environment variables, see README "Input limits"):

- ``LVMG_MAX_SPEC_BYTES``: largest spec file, default 16 MiB;
- ``LVMG_MAX_YAML_NODES``: largest number of YAML nodes after alias expansion, default 2 000 000.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

from .errors import SpecError

_ALIAS = re.compile(r"(?:^|[\s\[{,:])\*[^\s,\]}]")
DEFAULT_MAX_BYTES = 16 * 1024 * 1024
DEFAULT_MAX_NODES = 2_000_000


def env_int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return default
    try:
        value = int(raw)
    except ValueError:
        raise SpecError([(name, f"expected a positive integer, got {raw[:40]!r}")]) from None
    if value < 1:
        raise SpecError([(name, f"expected a positive integer, got {value}")])
    return value


def max_bytes() -> int:
    """The spec size budget in bytes (``LVMG_MAX_SPEC_BYTES``)."""
    return env_int("LVMG_MAX_SPEC_BYTES", DEFAULT_MAX_BYTES)


def max_nodes() -> int:
    """The budget of YAML nodes after alias expansion (``LVMG_MAX_YAML_NODES``)."""
    return env_int("LVMG_MAX_YAML_NODES", DEFAULT_MAX_NODES)


def read_spec_text(path: str | os.PathLike) -> str:
    """The text of the spec file at ``path``; ``SpecError`` (source: the path) when it cannot be one.

    The file type is checked with ``stat`` before ``open``: opening a FIFO blocks until a writer
    appears and ``/dev/zero`` never ends, so only regular files are read, and at most the size
    budget plus one byte.
    """
    p = Path(path)
    src = str(p)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise SpecError([("", "file not found")], src) from None
    except OSError as exc:
        raise SpecError([("", f"cannot read the file ({exc.strerror or exc})")], src) from None
    if stat.S_ISDIR(st.st_mode):
        raise SpecError([("", "is a folder, not a spec file")], src)
    if not stat.S_ISREG(st.st_mode):
        raise SpecError([("", "is not a regular file (a device, FIFO or socket cannot be a spec)")], src)
    budget = max_bytes()
    if st.st_size > budget:
        raise SpecError([("", f"the file has {st.st_size} bytes, more than the limit of {budget} "
                              "(LVMG_MAX_SPEC_BYTES)")], src)
    try:
        with open(p, "rb") as fh:
            raw = fh.read(budget + 1)
    except OSError as exc:
        raise SpecError([("", f"cannot read the file ({exc.strerror or exc})")], src) from None
    if len(raw) > budget:
        raise SpecError([("", f"the file has more than {budget} bytes (LVMG_MAX_SPEC_BYTES)")], src)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError([("", f"not UTF-8 text (byte {exc.start})")], src) from None


def _loader_class():
    import yaml

    base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)   # libyaml parser: ~6x faster

    class StrictLoader(base):  # type: ignore[misc, valid-type]
        """SafeLoader that refuses a repeated key in a mapping."""

        def construct_mapping(self, node, deep=False):  # noqa: D401 - PyYAML hook
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                if isinstance(key_node, yaml.ScalarNode):     # the usual case: compare as written
                    key = (key_node.tag, key_node.value)
                else:
                    key = self.construct_object(key_node, deep=True)
                    try:
                        hash(key)
                    except TypeError:
                        continue      # PyYAML reports an unhashable key itself
                if key in seen:
                    mark = key_node.start_mark
                    shown = _short(key_node.value if isinstance(key_node, yaml.ScalarNode) else key)
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {shown} (also on line {seen[key].line + 1})", mark)
                seen[key] = key_node.start_mark
            return super().construct_mapping(node, deep=deep)

    return StrictLoader


class _Recursive(Exception):
    """A node that contains itself (infinite once expanded)."""


def expanded_size(node: Any, limit: int) -> int:
    """Number of nodes of ``node`` with every alias expanded, stopping once it exceeds ``limit``.

    Shared (aliased) nodes are measured once and memoised, so the cost is linear in the size of
    the document as written even when its expansion is exponential.

    Raises
    ------
    _Recursive
        A node contains itself (a recursive alias).
    """
    import yaml

    memo: dict[int, int] = {}
    active: set[int] = set()

    def size(n: Any) -> int:
        key = id(n)
        if key in memo:
            return memo[key]
        if key in active:
            raise _Recursive
        active.add(key)
        total = 1
        if isinstance(n, yaml.SequenceNode):
            for child in n.value:
                total += size(child)
                if total > limit:
                    break
        elif isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                total += size(k) + size(v)
                if total > limit:
                    break
        active.discard(key)
        memo[key] = min(total, limit + 1)
        return memo[key]

    return size(node)


def load_yaml(text: str, source: str | None = "<spec>") -> Any:
    """Parse ``text`` as one YAML document under the node budget, refusing duplicate keys.

    Raises
    ------
    SpecError
        Not valid YAML (line and column), a repeated key, or more nodes after alias expansion
        than ``LVMG_MAX_YAML_NODES``.
    """
    import yaml

    budget = max_nodes()
    loader = _loader_class()(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        try:
            # without an alias token (``*name`` after a blank, ``[``, ``{``, ``,`` or ``:``) the document is
            # as large as written (the file size budget bounds it); only a document with one is measured
            n = expanded_size(node, budget) if _ALIAS.search(text) else 0
        except _Recursive:
            raise SpecError([("", "the YAML has a recursive alias (a node that contains itself)")], source) from None
        if n > budget:
            raise SpecError([("", f"the YAML expands to more than {budget} nodes through its aliases "
                                  "(LVMG_MAX_YAML_NODES); refused before expanding")], source)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SpecError([("", f"not valid YAML ({where}{problem})")], source) from None
    except RecursionError:
        raise SpecError([("", "the YAML is nested too deeply")], source) from None
    finally:
        loader.dispose()


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
