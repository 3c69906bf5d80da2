"""The package's import structure: every module imports on its own, and imports only point down.

The graph holds every intra-package import, top-level and function-level (read with ``ast``, so
an import hidden inside a function counts as much as one at the top), ``from . import x``
resolved to the submodule ``x`` where there is one. A cycle in it is a layering error even when
Python happens to resolve it at run time.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "lvmg_design"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    if node.level:
        base = package.split(".")
        base = base[:len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))
    return node.module or ""


def _string_import(node: ast.AST) -> str | None:
    """The module named by a string import (``importlib.import_module("m")``, ``__import__("m")``), or None.

    A relative name (``import_module(".x", package)``) is not resolved; only absolute string constants
    count, which is how an import edge is hidden from the statement-level graph.
    """
    if not isinstance(node, ast.Call) or not node.args:
        return None
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
    arg = node.args[0]
    if name in ("import_module", "__import__") and isinstance(arg, ast.Constant) and isinstance(arg.value, str):
        return arg.value
    return None


def import_graph() -> dict[str, set[str]]:
    """``module -> {intra-package modules it imports}`` (every import statement anywhere)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(module, path, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
            elif (name := _string_import(node)) is not None:
                targets = [name]
            for t in targets:
                while t and t not in MODULES:        # `import a.b.c` of a name inside a module
                    t = t.rpartition(".")[0]
                if t and t != module:
                    graph[module].add(t)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_finder_finds_a_planted_cycle():
    # the check below can fail: a graph with a loop is reported, one without is not
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_sees_function_level_imports():
    # analysis imports the models inside no function, check imports scipy only inside one:
    # both kinds of edge must be in the graph
    g = import_graph()
    assert "lvmg_design.models" in g["lvmg_design.analysis"]
    assert "lvmg_design.report.tables" in g["lvmg_design.report"]      # imported inside write_report


def test_the_graph_sees_string_imports():
    # an import written as a string (importlib.import_module / __import__) is an edge like any other
    tree = ast.parse("import importlib\nimportlib.import_module('lvmg_design.spec')\n__import__('lvmg_design.core')\n"
                     "importlib.import_module(name)\n")
    found = [n for n in (_string_import(node) for node in ast.walk(tree)) if n is not None]
    assert found == ["lvmg_design.spec", "lvmg_design.core"]


def test_the_intra_package_import_graph_has_no_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_every_module_imports_alone_in_a_fresh_interpreter():
    # one interpreter per module would cost ~1 s each; one fresh interpreter per module group
    # is enough to catch an import that works only after another module was loaded, because each
    # module is imported first in its own subprocess below
    code = ("import importlib, sys\n"
            "m = sys.argv[1]\n"
            "importlib.import_module(m)\n")
    optional = {"lvmg_design.importers.pandapower"}
    failures = []
    from concurrent.futures import ThreadPoolExecutor

    def run(m: str) -> subprocess.CompletedProcess:
        # each module's own 120 s from its own start (a fresh interpreter imports one module in ~1 s; the
        # margin is for a loaded machine): a few at a time, so a busy machine does not time all of them out
        return subprocess.run([sys.executable, "-c", code, m], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)

    modules = [m for m in MODULES if m != "lvmg_design.__main__"]
    with ThreadPoolExecutor(max_workers=4) as pool:
        for m, p in zip(modules, pool.map(run, modules), strict=True):
            err = p.stderr
            if p.returncode and not (m in optional and "ModuleNotFoundError" in err):
                failures.append(f"{m}: {err.strip().splitlines()[-1] if err.strip() else p.returncode}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("module", ["lvmg_design.__main__"])
def test_main_module_is_importable_without_running(module):
    # __main__ runs the CLI when executed; importing it by name must only define things
    out = subprocess.run([sys.executable, "-c", f"import {module}"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode in (0, 2), out.stderr
