"""The spec: units, derived values, and a corpus of bad specs (exit 2, field named)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lvmg_design.errors import SpecError
from lvmg_design.spec import load_spec, parse_spec
from tests.conftest import PROBLEMS

GOOD = """
name: t
system: {phases: 3, nominal_voltage: 130, nominal_frequency: 60 Hz, voltage_setpoint: 132,
         frequency_setpoint: 380, power_filter_cutoff: 31.85}
dgs:
  - {name: DG1, node: bus1, m: 0.005, n: 0.01, coupling: {R: 110 mohm, L: 0.77 mH}}
  - {name: DG2, node: bus2, m: 0.0025, n: 0.005, coupling: {Z: 0.6, theta: 72 deg}}
loads:
  - {name: load1, node: bus1, R: 47, X: 56.5}
  - {name: load2, node: bus2, P: 1 kW, Q: 300 var}
lines:
  - {name: line12, from: bus1, to: bus2, R: 0.0815, X: 0.068}
"""


def test_units_are_converted():
    spec = parse_spec(GOOD)
    assert spec.system.nominal_frequency == pytest.approx(2 * math.pi * 60)  # "60 Hz" is 2π·60 rad/s
    assert spec.dgs[0].coupling.R == pytest.approx(0.11)
    assert spec.dgs[0].coupling.L == pytest.approx(0.77e-3)
    assert spec.dgs[1].coupling.theta == pytest.approx(math.radians(72))


def test_pq_load_draws_its_power_at_nominal_voltage():
    spec = parse_spec(GOOD)
    y = spec.loads[1].admittance(spec.system)
    V = spec.system.nominal_voltage
    S = spec.system.p * V**2 * np.conj(y)  # S = p·V²·Y* for a shunt admittance
    assert S.real == pytest.approx(1000.0) and S.imag == pytest.approx(300.0)


def test_replace_keeps_coupling_angle():
    spec = parse_spec(GOOD)
    theta = spec.get("dgs.DG1.coupling.theta")[0]
    new = spec.replace("dgs.*.coupling.Z", 2.0)
    assert new.get("dgs.*.coupling.Z") == pytest.approx([2.0, 2.0])
    assert new.get("dgs.DG1.coupling.theta")[0] == pytest.approx(theta)
    assert spec.scale("dgs.*.m", 2).get("dgs.*.m") == pytest.approx([0.01, 0.005])


def test_problem_files_load():
    for path in sorted(PROBLEMS.glob("*.yaml")):
        load_spec(path)


BAD = {
    "syntax error": ("name: x\nsystem: {nominal_voltage: 130\n", "not valid YAML (line"),
    "empty file": ("", "the file is empty"),
    "not a mapping": ("- a\n- b\n", "must be a mapping"),
    "unknown key": (GOOD.replace("phases: 3", "phase: 3"), "system.phase: unknown key"),
    "unknown top-level key": (GOOD + "solver: ipopt\n", "solver: unknown key"),
    "wrong unit": (GOOD.replace("L: 0.77 mH", "L: 0.77 mV"), "dgs[0].coupling.L:"),
    "unreadable unit": (GOOD.replace("L: 0.77 mH", "L: 0.77 blargs"), "dgs[0].coupling.L: cannot read"),
    "negative R": (GOOD.replace("R: 110 mohm", "R: -0.1"), "dgs[0].coupling.R: Input should be greater"),
    "duplicate names": (GOOD.replace("name: DG2", "name: DG1"), "dgs[1].name: duplicate name 'DG1'"),
    "unknown node": (GOOD.replace("name: DG2, node: bus2", "name: DG2, node: bus9"),
                     "dgs[1].node: node 'bus9' is not connected"),
    "missing DGs": (GOOD.split("dgs:")[0], "dgs: required field is missing"),
    "empty DG list": (GOOD.split("dgs:")[0] + "dgs: []\n", "dgs: List should have at least 1"),
    "non-numeric gain": (GOOD.replace("m: 0.005", "m: fast"), "dgs[0].m: cannot read 'fast'"),
    "zero gain": (GOOD.replace("m: 0.005", "m: 0"), "dgs[0].m: Input should be greater than 0"),
    "unknown model": (GOOD + "analysis: {model: quasi-static}\n", "analysis.model: Input should be"),
    "phases": (GOOD.replace("phases: 3", "phases: 2"), "system.phases"),
    "negative voltage": (GOOD.replace("nominal_voltage: 130", "nominal_voltage: -130"),
                         "system.nominal_voltage: Input should be greater than 0"),
    "coupling form": (GOOD.replace("{Z: 0.6, theta: 72 deg}", "{Z: 0.6}"), "dgs[1].coupling: give the coupling"),
    "load both forms": (GOOD.replace("P: 1 kW, Q: 300 var", "P: 1 kW, R: 3"), "loads[1]: give either"),
    "damping ratio": (GOOD + "constraints: {min_damping_ratio: 1.5}\n", "constraints.min_damping_ratio"),
    "vary unknown DG": (GOOD + "design: {min_Z: {vary: [DG7]}}\n", "design.min_Z.vary[0]: no DG named 'DG7'"),
    "bounds reversed": (GOOD + "design: {min_Z: {bounds: {Z: [5, 1]}}}\n", "design.min_Z.bounds"),
    "missing node": (GOOD.replace("name: load2, node: bus2,", "name: load2,"), "loads[1].node: missing"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_exits_2_naming_the_field(case, tmp_path, run_cli):
    text, expected = BAD[case]
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    with pytest.raises(SpecError):
        load_spec(path)
    code, out, err = run_cli("analyze", path)
    assert code == 2
    assert out == ""
    assert expected in err, err
    assert len(err.strip().splitlines()) == 1           # one line, no traceback
    assert "Traceback" not in err


def test_all_problems_are_reported_together():
    text = GOOD.replace("R: 110 mohm", "R: -0.1").replace("m: 0.0025", "m: slow")
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    paths = [p for p, _ in info.value.problems]
    assert "dgs[0].coupling.R" in paths and "dgs[1].m" in paths


def test_missing_file_and_directory(tmp_path, run_cli):
    code, _, err = run_cli("analyze", tmp_path / "nope.yaml")
    assert code == 2 and "file not found" in err
    code, _, err = run_cli("analyze", tmp_path)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_with_values_and_edited_are_validated_copies():
    from lvmg_design.spec import Spec

    sp = load_spec(PROBLEMS / "paper_min_z.yaml")
    items = [("dgs.DG1.coupling.Z", 0.3), ("dgs.*.m", 0.004), ("constraints.min_damping_ratio", 0.12)]
    chained = sp
    for path, value in items:
        chained = chained.replace(path, value)
    assert sp.with_values(items) == chained and sp.with_values([]) is sp
    flagged = sp.edited(lambda data: data["design"]["min_Z"].update(common_scale=True))
    assert flagged.design.min_Z.common_scale and not sp.design.min_Z.common_scale     # a copy, validated
    with pytest.raises(SpecError):
        sp.edited(lambda data: data["design"].update(no_such_key=1))
    assert Spec.from_mapping(sp.model_dump(by_alias=True, exclude_none=True)) == sp
