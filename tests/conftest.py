from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def paper_spec():
    from lvmg_design.spec import load_spec

    return load_spec(PROBLEMS / "paper_test_microgrid.yaml")


@pytest.fixture
def run_cli(capsys):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    from lvmg_design.cli import run

    def _run(*argv: str):
        code = run([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return _run
