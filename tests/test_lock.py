"""The lock (constraints.txt) and the pyproject ranges agree: every pinned direct dependency lies in its
range, every direct dependency is pinned, and the installed versions are the pinned ones (make test
installs with ``-c constraints.txt``; a venv built otherwise is reported, not silently tested)."""

from __future__ import annotations

import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep, f"constraints.txt: {line!r} is not an exact pin NAME==VERSION"
            pins[canonicalize_name(name)] = version
    return pins


def _direct() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs.extend(Requirement(r) for r in extra)
    return reqs


def test_every_direct_dependency_is_pinned_inside_its_range():
    pins = _pins()
    for req in _direct():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is not pinned in constraints.txt (run make lock)"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"constraints.txt pins {req.name}=={pins[name]}, outside pyproject's {req.specifier} (run make lock)"


def test_the_venv_runs_the_pinned_versions():
    venv = ROOT / ".venv"
    if not (venv / ".installed").exists() or Path(sys.prefix).resolve() != venv.resolve():
        pytest.skip("not the make-built .venv (make test-latest runs the newest versions on purpose)")
    pins = _pins()
    for req in _direct():
        name = canonicalize_name(req.name)
        assert metadata.version(req.name) == pins[name], \
            f"{req.name} {metadata.version(req.name)} installed, constraints.txt pins {pins[name]}"
