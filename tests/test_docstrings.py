"""Every parameter of every public function is documented (numpydoc ``Parameters``), as
python-control checks its API."""

from __future__ import annotations

import inspect
import re

import pytest

import lvmg_design as lv
from lvmg_design import core


def _documented(doc: str) -> set[str]:
    """Names in the numpydoc ``Parameters`` section (``a, b`` lines and ``a : type`` lines)."""
    m = re.search(r"\n\s*Parameters\n\s*-+\n(.*?)(\n\s*(Returns|Raises|Yields|Notes|Examples|"
                  r"Attributes|See Also)\n\s*-+\n|\Z)", doc, re.S)
    if not m:
        return set()
    indent = None
    names: set[str] = set()
    for line in m.group(1).splitlines():
        if not line.strip():
            continue
        width = len(line) - len(line.lstrip())
        indent = width if indent is None else min(indent, width)
        if width == indent:
            head = line.strip().split(" : ")[0]
            names |= {n.strip().lstrip("*") for n in head.split(",")}
    return names


def _public_functions():
    out = []
    for name in lv.__all__:
        obj = getattr(lv, name)
        if inspect.isfunction(obj):
            out.append((f"lvmg_design.{name}", obj))
    for name in ("operating_point", "linearise", "modal", "symbolic", "nonlinear"):
        out.append((f"Model.{name}", getattr(core.Model, name)))
    return out


def test_the_parser_reads_a_parameters_section():
    def f(a, b, c=1):
        """Do.

        Parameters
        ----------
        a, b
            Two.
        c : int
            Three.

        Returns
        -------
        x
            Not a parameter.
        """
    assert _documented(f.__doc__) == {"a", "b", "c"}


@pytest.mark.parametrize("qualname, fn", _public_functions(), ids=[q for q, _ in _public_functions()])
def test_every_parameter_is_documented(qualname, fn):
    params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    doc = inspect.getdoc(fn) or ""
    missing = [p for p in params if p not in _documented("\n" + doc)]
    assert not missing, f"{qualname}: parameters without documentation: {missing}"
