"""Issue 21: results checked against outside references, per-unit inputs with a stated basis, honest output.

- the Pogaku 2007 microgrid (problems/pogaku2007_microgrid.yaml, n on the tool's peak phase-neutral
  basis) against an independent port of a public Pogaku state-matrix script (tests/data);
- per-unit spec inputs (``m_pu``, ``n_pu``, ``coupling: {R_pu, X_pu}``) against the SI spec the
  pandapower importer writes for the same per-unit values, and against a hand conversion;
- honest, quiet output: an inconclusive optional SDP check is one note; the numerical shunt's modes
  are labelled (checked against their closed form −R_sh·Σ 1/L) and never critical; the simplified
  model warns when it merges a meshed network.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from scipy.optimize import brentq

from lvmg_design.analysis import analyze
from lvmg_design.spec import load_spec, parse_spec
from tests.conftest import PROBLEMS, in_verify_model
from tests.test_network_import import hand_made_net

DATA = PROBLEMS.parent / "tests" / "data"
POGAKU = PROBLEMS / "pogaku2007_microgrid.yaml"


@pytest.fixture(scope="module")
def pogaku_ref() -> dict:
    return json.loads((DATA / "pogaku2007_reference.json").read_text())


def _critical(spec) -> complex:
    return analyze(spec, model="detailed", participation=False).scenarios[0].modal.critical.eigenvalue


def test_pogaku_n_is_on_the_peak_phase_neutral_basis():
    # the paper's n_q = 1.3e-3 V/var is power-invariant; this tool's basis is peak phase-neutral, p = 3/2
    spec = load_spec(POGAKU)
    # 1e-4 relative: the spec writes the converted value to 5 significant figures
    assert all(d.n == pytest.approx(1.3e-3 * math.sqrt(2 / 3), rel=1e-4) for d in spec.dgs)


def test_pogaku_detailed_critical_mode_matches_the_independent_port(pogaku_ref):
    ref = complex(pogaku_ref["critical_mode"]["re"], pogaku_ref["critical_mode"]["im"])
    lam = _critical(load_spec(POGAKU))
    # 0.5 % (the bound): the reference is printed to 4-5 significant figures (≤ 0.006 %) and
    # the port's network details may differ slightly
    # (measured 0.0014 % on |λ − ref|/|ref|); the old, unconverted n was 7.6 % off in Re λ
    assert abs(lam - ref) <= 5e-3 * abs(ref)
    assert lam.real == pytest.approx(ref.real, rel=5e-3) and lam.imag == pytest.approx(ref.imag, rel=5e-3)


def test_pogaku_mp_stability_limit(pogaku_ref):
    spec = load_spec(POGAKU)
    limit = brentq(lambda m: _critical(spec.replace("dgs.*.m", m)).real, 1.5e-4, 2.5e-4, xtol=1e-10)
    # 0.5 %: the same bound as the critical mode (the reference printed to 5 figures; measured 1.836498e-4);
    # the old n gave 3.5 % off
    assert limit == pytest.approx(pogaku_ref["mp_stability_limit"]["value"], rel=5e-3)


# -- per-unit inputs -------------------------------------------------------------------------------

PU = {"m_pu": 0.01, "n_pu": 0.05, "coupling_pu": (0.02, 0.1)}


def _imported() -> dict:
    from lvmg_design.importers.pandapower import DGPlacement, spec_from_pandapower

    data, _ = spec_from_pandapower(hand_made_net(), [DGPlacement("A", 50e3), DGPlacement("C", 30e3)], **PU)
    return data


def _as_per_unit(data: dict) -> dict:
    """The importer's spec with every DG's droops and coupling given in per unit instead of SI."""
    out = json.loads(json.dumps(data))
    for d in out["dgs"]:
        del d["m"], d["n"]
        d["m_pu"], d["n_pu"] = PU["m_pu"], PU["n_pu"]
        d["coupling"] = {"R_pu": PU["coupling_pu"][0], "X_pu": PU["coupling_pu"][1]}
    return out


def _eigenvalues(spec, model: str) -> np.ndarray:
    s = analyze(spec, model=model, participation=False).scenarios[0]
    return np.sort_complex(np.array([m.eigenvalue for m in s.modal.eigenvalues]))


@pytest.mark.parametrize("model", ["simplified", "network-dynamic"])
def test_per_unit_spec_equals_the_importers_si_spec(model):
    si = parse_spec(yaml.safe_dump(_imported()))
    pu = parse_spec(yaml.safe_dump(_as_per_unit(_imported())))
    for a, b in zip(si.dgs, pu.dgs, strict=True):
        # 1e-12: one conversion (lvmg_design.perunit) on both sides, only the YAML round trip between
        assert (b.m, b.n) == pytest.approx((a.m, a.n), rel=1e-12)
        assert b.coupling.impedance(1.0) == pytest.approx(a.coupling.impedance(1.0), rel=1e-12)
    ea, eb = _eigenvalues(si, model), _eigenvalues(pu, model)
    # 1e-9 (the bound) relative to the largest eigenvalue: equal inputs to round-off
    assert np.max(np.abs(ea - eb)) <= 1e-9 * np.max(np.abs(ea))


def test_per_unit_values_by_hand():
    # the definitions written out (not lvmg_design.perunit): 0.4 kV line-line, 50 Hz, 30 kVA
    spec = parse_spec(yaml.safe_dump(_as_per_unit(_imported())))
    dg = spec.dg("DG2")
    V_n = 400 * math.sqrt(2 / 3)                       # peak phase-neutral
    Z_base = 400**2 / 30e3                             # = p·V_n²/S with p = 3/2: the usual V_LL²/S
    assert dg.m == pytest.approx(0.01 * 2 * math.pi * 50 / 30e3, rel=1e-12)
    assert dg.n == pytest.approx(0.05 * V_n / 30e3, rel=1e-12)
    z = dg.coupling.impedance(spec.system.nominal_frequency)
    assert (z.real, z.imag) == pytest.approx((0.02 * Z_base, 0.1 * Z_base), rel=1e-12)


BAD_PU = [
    # (edit of DG2 in the per-unit spec, field the message must name)
    ({"m": 0.001}, "dgs[1].m_pu"),                                   # both SI and per unit
    ({"n": 0.001}, "dgs[1].n_pu"),
    ({"coupling": {"R_pu": 0.02, "X_pu": 0.1, "X": 0.3}}, "dgs[1].coupling"),
    ({"coupling": {"R_pu": 0.02}}, "dgs[1].coupling"),               # half a per-unit coupling
    ({"rating": None}, "dgs[1].m_pu"),                               # per unit without a rating
    ({"m_pu": None}, "dgs[1].m"),                                    # neither m nor m_pu
    ({"m_pu": -0.01}, "dgs[1].m_pu"),
    ({"m_pu": 1e-11}, "dgs[1].m_pu"),                                # converts below m's accepted range
]


@pytest.mark.parametrize("edit,field", BAD_PU, ids=[f for _, f in BAD_PU])
def test_bad_per_unit_combinations_exit_2_naming_the_field(edit, field, tmp_path, run_cli):
    data = _as_per_unit(_imported())
    dg = data["dgs"][1]
    for k, v in edit.items():
        if v is None:
            dg.pop(k)
        else:
            dg[k] = v
    path = tmp_path / "pu.yaml"
    path.write_text(yaml.safe_dump(data))
    code, out, err = run_cli("analyze", path)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in err, err


def test_design_json_and_report_give_si_and_per_unit(tmp_path):
    from lvmg_design.design import min_z
    from lvmg_design.report import write_report

    data = load_spec(PROBLEMS / "paper_min_z.yaml").model_dump(by_alias=True, exclude_none=True)
    data["design"]["verify_model"] = "simplified"
    data["design"]["min_Z"]["common_scale"] = True
    data["dgs"][0]["rating"] = 5e3                  # DG2 without a rating: SI only
    spec = parse_spec(yaml.safe_dump(data))
    r = min_z(spec, sdp=False)
    # verify_model: simplified; a network-dynamic rejection makes it optimistic (issue 25): its own verdict
    assert in_verify_model(r) in ("solved", "feasible")
    doc = r.to_dict()
    dg1, dg2 = doc["dgs"]
    w_n, V_n = spec.system.nominal_frequency, spec.system.nominal_voltage
    Z_base = 1.5 * V_n**2 / 5e3
    # by hand (the definitions of docs/trust.md), 1e-12: the same arithmetic in another order
    assert dg1["m_pu"] == pytest.approx(dg1["m"] * 5e3 / w_n, rel=1e-12)
    assert dg1["n_pu"] == pytest.approx(dg1["n"] * 5e3 / V_n, rel=1e-12)
    assert dg1["R_pu"] == pytest.approx(dg1["R"] / Z_base, rel=1e-12)
    assert dg1["X_pu"] == pytest.approx(dg1["L"] * w_n / Z_base, rel=1e-12)
    assert "m_pu" not in dg2
    assert doc["voltage_basis"]["voltage"] == "peak phase-neutral" and doc["voltage_basis"]["p"] == 1.5
    out = tmp_path / "design.md"
    write_report(out, spec, r, "lvmg-design min-Z x.yaml")
    text = out.read_text()
    assert "R (pu)" in text and "m (pu)" in text and "peak phase-neutral" in text and "√(2/3)" in text


def test_analyze_states_the_voltage_basis(run_cli):
    code, out, _ = run_cli("analyze", PROBLEMS / "paper_test_microgrid.yaml", "--json")
    vb = json.loads(out)["voltage_basis"]
    assert vb["voltage"] == "peak phase-neutral" and vb["p"] == 1.5
    # 130 V peak phase-neutral is 130·√(3/2) V line-line rms (1e-12: float arithmetic)
    assert vb["nominal_voltage_line_rms"] == pytest.approx(130 * math.sqrt(1.5), rel=1e-12)
    assert "√(2/3)" in vb["n_from_power_invariant"]
    code, out, _ = run_cli("analyze", PROBLEMS / "paper_test_microgrid.yaml")
    basis = [ln for ln in out.splitlines() if ln.startswith("basis:")]
    assert len(basis) == 1 and "peak phase-neutral" in basis[0] and "√(2/3)" in basis[0]


# -- honest, quiet output --------------------------------------------------------------------------


def _verification(sdp, certificate=True, note="light (decay): infeasible_inaccurate; full (decay): "
                  "infeasible_inaccurate"):
    from types import SimpleNamespace

    return SimpleNamespace(eigenvalues=True, certificate=certificate, sdp=sdp, sdp_note=note)


def test_an_inconclusive_sdp_check_is_one_short_note():
    from lvmg_design.text import verification_lines

    lines = verification_lines(_verification(False))
    sdp = [ln for ln in lines if "SDP" in ln]
    assert len(sdp) == 1 and sdp[0].strip().startswith("note:") and "warning" not in sdp[0]
    assert "infeasible_inaccurate x2" in sdp[0] and "Lyapunov certificate decide" in sdp[0]
    assert lines[0] == "  verification: eigenvalues passed, Lyapunov certificate passed"
    assert verification_lines(_verification(True, note=None)) == [
        "  verification: eigenvalues passed, Lyapunov certificate passed, SDP certificate passed"]
    # where the Lyapunov certificate fails too, the SDP's failure is stated in the verdict line
    failed = verification_lines(_verification(False, certificate=False))
    assert len(failed) == 1 and "Lyapunov certificate FAILED, SDP certificate FAILED" in failed[0]


def _pogaku_shunt_case():
    spec = load_spec(POGAKU)
    s = analyze(spec, model="network-dynamic", participation=False).scenarios[0]
    return spec, s


def test_shunt_modes_are_labelled_and_match_their_closed_form():
    spec, s = _pogaku_shunt_case()
    shunts = s.op.extra["shunts"]
    assert [sh["node"] for sh in shunts] == ["bus2"]
    art = [m for m in s.modal.eigenvalues if m.artefact]
    assert len(art) == 2 and all(m.artefact == "numerical shunt" for m in art)       # one dq pair
    # closed form of the stiff node (the shunt pins bus2's voltage): λ ≈ −R_sh·Σ 1/L over the branches
    # there (DG2's coupling, line1, line2); 1 %: the neighbouring nodes' R/L (~1e5 1/s) against 7e9
    w = spec.system.nominal_frequency
    L = [spec.dg("DG2").coupling.L, *(ln.inductance(w) for ln in spec.lines)]
    predicted = -shunts[0]["R"] * sum(1 / x for x in L)
    assert all(m.re == pytest.approx(predicted, rel=1e-2) for m in art)
    assert not s.modal.critical.artefact and not s.modal.least_damped.artefact
    # the physical critical mode is unchanged: the rightmost of every non-artefact eigenvalue
    assert s.modal.critical.re == max(m.re for m in s.modal.eigenvalues if not m.structural and not m.artefact)
    doc = s.to_dict(participation=False)
    assert sum("artefact" in e for e in doc["eigenvalues"]) == 2
    assert any("numerical shunt" in n for n in doc["notes"])


def test_no_shunt_label_without_current_states():
    # network-static has the shunt in its algebra but no mode of it: nothing labelled, no note
    s = analyze(load_spec(POGAKU), model="network-static", participation=False).scenarios[0]
    assert s.op.extra["shunts"] and not any(m.artefact for m in s.modal.eigenvalues)
    assert "notes" not in s.to_dict(participation=False)


def test_an_artefact_is_never_the_critical_mode():
    from lvmg_design.modal import ModalResult, Mode

    modes = [Mode(complex(-1.0, 5.0)), Mode(complex(-1.0, -5.0)), Mode(complex(2.0, 0.0), artefact="numerical shunt")]
    modal = ModalResult.from_modes(modes, ())
    assert modal.critical.eigenvalue == complex(-1.0, 5.0) and modal.stable


MESH = """
name: mesh3
system: {phases: 3, nominal_voltage: 130, nominal_frequency: 377, voltage_setpoint: 132,
         frequency_setpoint: 380, power_filter_cutoff: 31.85}
dgs:
  - {name: DG1, node: b1, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77e-3}}
  - {name: DG2, node: b2, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77e-3}}
  - {name: DG3, node: b3, m: 0.005, n: 0.01, coupling: {R: 0.11, L: 0.77e-3}}
loads:
  - {name: l1, node: b1, R: 47, X: 20}
  - {name: l3, node: b3, R: 47}
lines:
  - {name: l12, from: b1, to: b2, R: 0.08, X: 0.07}
  - {name: l23, from: b2, to: b3, R: 0.08, X: 0.07}
  - {name: l31, from: b3, to: b1, R: 0.08, X: 0.07}
"""


def test_simplified_model_warns_when_it_merges_a_meshed_network():
    mesh = parse_spec(MESH)
    res = analyze(mesh, participation=False)
    merged = [w for w in res.warnings if "merges" in w]
    assert len(merged) == 1 and "b1, b2, b3" in merged[0] and "loop" in merged[0]
    assert "network-dynamic" in merged[0]
    # the network models represent the lines: no such warning there
    assert not any("merges" in w for w in analyze(mesh, model="network-static", participation=False).warnings)
    # a radial feeder merged as the published method does: a note, not a warning
    radial = analyze(load_spec(PROBLEMS / "paper_test_microgrid.yaml"), participation=False).to_dict()
    assert not any("merges" in w for w in radial["warnings"])
    assert any("merges the 2 nodes" in n for n in radial["notes"])
