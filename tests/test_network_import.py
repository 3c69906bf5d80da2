"""pandapower import: a hand-made net (pandapower's documented tables) and the CIGRE LV feeder."""

from __future__ import annotations

import math
import shlex
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import yaml

from lvmg_design import cli
from lvmg_design.analysis import analyze
from lvmg_design.errors import SpecError
from lvmg_design.importers.pandapower import DGPlacement, spec_from_pandapower
from lvmg_design.spec import load_spec, parse_spec

CIGRE = Path(__file__).resolve().parents[1] / "problems" / "cigre_lv_residential.yaml"


def hand_made_net():
    """Buses A-B-C (0.4 kV) with a bus-bus switch B-B2, an open line C-D, an MV bus off the feeder."""
    bus = pd.DataFrame({"name": ["A", "B", "C", "D", "B2", "MV"], "vn_kv": [0.4] * 5 + [20.0],
                        "in_service": [True] * 6})
    line = pd.DataFrame({
        "name": ["A-B", "B-C", "C-D", "spare"], "from_bus": [0, 1, 2, 0], "to_bus": [1, 2, 3, 2],
        "length_km": [0.1, 0.2, 0.1, 0.3], "r_ohm_per_km": [0.2, 0.3, 0.3, 0.3],
        "x_ohm_per_km": [0.08, 0.07, 0.07, 0.07], "c_nf_per_km": [0.0, 10.0, 0.0, 0.0],
        "parallel": [2, 1, 1, 1], "in_service": [True, True, True, False]})
    load = pd.DataFrame({"name": ["lB", "lB2", "lD", "lC"], "bus": [1, 4, 3, 2], "p_mw": [0.01, 0.005, 0.02, 0.01],
                         "q_mvar": [0.003, 0.001, 0.0, 0.002], "scaling": [0.5, 1.0, 1.0, 1.0],
                         "in_service": [True, True, True, False]})
    switch = pd.DataFrame({"bus": [1, 2], "element": [4, 2], "et": ["b", "l"], "closed": [True, False]})
    return SimpleNamespace(bus=bus, line=line, load=load, switch=switch, f_hz=50.0)


def test_hand_made_net_becomes_the_expected_spec():
    data, notes = spec_from_pandapower(hand_made_net(), [DGPlacement("A", 50e3), DGPlacement("C", 30e3)],
                                       m_pu=0.01, n_pu=0.05, coupling_pu=(0.02, 0.1))
    spec = parse_spec(yaml.safe_dump(data))
    V_n = 400 * math.sqrt(2) / math.sqrt(3)
    assert spec.system.nominal_voltage == pytest.approx(V_n, rel=1e-12)
    assert spec.system.nominal_frequency == pytest.approx(2 * math.pi * 50, rel=1e-12)
    lines = {ln.name: ln for ln in spec.lines}
    assert set(lines) == {"A-B", "B-C", "switch B-B2"}              # C-D open, spare out of service
    assert lines["A-B"].R == pytest.approx(0.2 * 0.1 / 2) and lines["A-B"].X == pytest.approx(0.08 * 0.1 / 2)
    assert lines["switch B-B2"].R == 0 and lines["switch B-B2"].X == 0
    loads = {ld.name: ld for ld in spec.loads}
    assert set(loads) == {"lB", "lB2"}                                # lD off the feeder, lC out of service
    assert loads["lB"].P == pytest.approx(5e3) and loads["lB"].Q == pytest.approx(1.5e3)   # scaling 0.5
    dg = spec.dg("DG2")
    Z_base = 1.5 * V_n**2 / 30e3
    assert dg.node == "C" and dg.coupling.R == pytest.approx(0.02 * Z_base)
    assert dg.m == pytest.approx(0.01 * 2 * math.pi * 50 / 30e3) and dg.n == pytest.approx(0.05 * V_n / 30e3)
    assert any("capacitance" in n for n in notes) and any("out of service" in n for n in notes)
    # the feeder is a usable network: the zero-impedance switch merges B2 into B
    res = analyze(spec, model="network-dynamic", participation=False)
    eq = res.scenarios[0].op
    assert eq.extra["merged_nodes"] == {"B2": "B"}
    # generation covers the two loads (10 kW at nominal voltage) and the losses: within 10 %
    # because voltages sit a few per cent off nominal (constant-impedance loads)
    assert float(np.sum(eq.P)) == pytest.approx(10e3, rel=0.1)


def test_bad_dg_buses_name_the_option():
    net = hand_made_net()
    with pytest.raises(SpecError, match=r"--dg\[0\].*no bus named 'Z'"):
        spec_from_pandapower(net, [DGPlacement("Z", 1e3)])
    with pytest.raises(SpecError, match=r"--dg\[1\].*not connected"):
        spec_from_pandapower(net, [DGPlacement("A", 1e3), DGPlacement("D", 1e3)])


def test_cigre_feeder_problem_is_what_the_importer_makes(tmp_path, capsys):
    pytest.importorskip("pandapower")
    first = CIGRE.read_text().splitlines()[0]
    argv = shlex.split(first.split("by: ", 1)[1])[1:]
    out = tmp_path / "cigre.yaml"
    assert cli.run([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    # the example is the importer's output plus the tolerances added by hand for `study`
    example = load_spec(CIGRE)
    assert example.tolerances and load_spec(out) == example.model_copy(update={"tolerances": {}})
    assert cli.run(["import-pandapower", "networks:create_cigre_network_lv", "--dg", "Bus R99:1 kVA"]) == 2
    assert "--dg[0]" in capsys.readouterr().err


def test_cigre_feeder_is_stable_with_every_model():
    spec = load_spec(CIGRE)
    crit = {}
    for model in ("simplified", "network-static", "network-dynamic"):
        res = analyze(spec, model=model, participation=False)
        assert res.stable
        crit[model] = max(s.modal.critical.re for s in res.scenarios)
    # the lines and inductor currents take damping away: the simplified model is optimistic here
    assert crit["simplified"] < crit["network-static"] < crit["network-dynamic"] < 0
