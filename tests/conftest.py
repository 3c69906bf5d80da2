from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TWO_DG = ROOT / "problems" / "parametric_two_dg.yaml"
PAPER = ROOT / "problems" / "paper_test_microgrid.yaml"


@pytest.fixture
def two_dg():
    from lvmg_design.spec import load_spec

    return load_spec(TWO_DG)
