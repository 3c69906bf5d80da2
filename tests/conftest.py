from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
DATA = Path(__file__).resolve().parent / "data"
TWO_DG = PROBLEMS / "parametric_two_dg.yaml"
PAPER = PROBLEMS / "paper_test_microgrid.yaml"


@pytest.fixture
def paper_spec():
    from lvmg_design.spec import load_spec

    return load_spec(PAPER)


@pytest.fixture
def two_dg():
    from lvmg_design.spec import load_spec

    return load_spec(TWO_DG)


@pytest.fixture
def run_cli(capsys):
    """Run the CLI in-process; return (exit code, stdout, stderr)."""
    from lvmg_design.cli import run

    def _run(*argv: str):
        code = run([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return _run
