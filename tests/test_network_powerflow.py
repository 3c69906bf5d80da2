"""The islanded droop power flow against an independent solver and a stored reference.

The independent solver below is written separately from ``lvmg_design.models.network``: complex
nodal equations with numpy complex arithmetic (a bus admittance matrix ``Y(ω)`` over the nodes,
each coupling a Norton source ``y_c·E∠φ``), solved with ``scipy.optimize.fsolve`` from a flat
start. ``tests/data/paper_power_flow.json`` holds its result for the published test microgrid;
regenerate it with ``python tests/test_network_powerflow.py`` (it prints nothing else).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lvmg_design.models.network import DEFAULT_SHUNT_SHARE, NetworkModel
from lvmg_design.spec import Spec, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_test_microgrid.yaml"
REFERENCE = ROOT / "tests" / "data" / "paper_power_flow.json"


def independent_power_flow(spec: Spec, shunt_nodes: list[str], shunt_share: float = DEFAULT_SHUNT_SHARE) -> dict:
    """Islanded droop power flow by fsolve on complex nodal equations (reactances at ω).

    Powers at the DG terminal: ``S_i = p·E_i∠φ_i·conj(I_i)``, ``I_i = (E_i∠φ_i − V_k)/(R_i + jωL_i)``.
    Shunt resistors at ``shunt_nodes`` drawing together ``share`` of the load power at ``V_n``
    (the model's documented rule).
    """
    from scipy.optimize import fsolve

    s = spec.system
    p, w_n, V_n = s.p, s.nominal_frequency, s.nominal_voltage
    nodes = spec.nodes
    k_of = {name: i for i, name in enumerate(nodes)}
    K, N = len(nodes), len(spec.dgs)
    Rc = np.array([d.coupling.impedance(w_n).real for d in spec.dgs])
    Lc = np.array([d.coupling.impedance(w_n).imag / w_n for d in spec.dgs])
    m = np.array([d.m for d in spec.dgs])
    n = np.array([d.n for d in spec.dgs])
    at = [k_of[d.node] for d in spec.dgs]
    P_load = sum(p * V_n**2 * ld.admittance(s).real for ld in spec.loads)
    R_sh = p * V_n**2 * len(shunt_nodes) / (shunt_share * P_load)   # together: share of the load

    def Y_bus(w):
        Y = np.zeros((K, K), complex)
        for ln in spec.lines:
            y = 1 / (ln.R + 1j * w * ln.inductance(w_n))
            a, b = k_of[ln.from_], k_of[ln.to]
            Y[a, a] += y
            Y[b, b] += y
            Y[a, b] -= y
            Y[b, a] -= y
        for ld in spec.loads:
            z = 1 / ld.admittance(s)
            Y[k_of[ld.node], k_of[ld.node]] += 1 / (z.real + 1j * w * z.imag / w_n)
        for name in shunt_nodes:
            Y[k_of[name], k_of[name]] += 1 / R_sh
        return Y

    def unpack(u):
        E, phi, w = u[:N], u[N:2 * N], u[2 * N]
        V = u[2 * N + 1:2 * N + 1 + K] + 1j * np.concatenate([[0.0], u[2 * N + 1 + K:]])
        return E, phi, w, V

    def currents(u):
        E, phi, w, V = unpack(u)
        yc = 1 / (Rc + 1j * w * Lc)
        I = yc * (E * np.exp(1j * phi) - V[at])
        return E, phi, w, V, I

    def residual(u):
        E, phi, w, V, I = currents(u)
        inj = np.zeros(K, complex)
        np.add.at(inj, at, I)
        kcl = inj - Y_bus(w) @ V
        S = p * E * np.exp(1j * phi) * np.conj(I)
        return np.concatenate([(s.w_s - m * S.real - w) / s.w_s, (s.E_s - n * S.imag - E) / s.E_s,
                               kcl.real, kcl.imag])

    # unknowns: E (N), φ (N), ω, Re V (K), Im V (K − 1: node 0 is the angle reference),
    # 2N + 2K of them for the 2N + 2K equations
    u0 = np.concatenate([np.full(N, s.E_s), np.full(N, 0.1), [s.w_s - 1.0], np.full(K, V_n), np.zeros(K - 1)])
    u, info, ier, msg = fsolve(residual, u0, full_output=True, xtol=1e-13)
    assert ier == 1, msg
    E, phi, w, V, I = currents(u)
    S = p * E * np.exp(1j * phi) * np.conj(I)
    return {"w_e": float(w), "E": E.tolist(), "phi": phi.tolist(), "P": S.real.tolist(), "Q": S.imag.tolist(),
            "V": np.abs(V).tolist(), "angle": np.angle(V).tolist(), "nodes": nodes,
            "residual": float(np.max(np.abs(residual(u))))}


def _paper_reference() -> dict:
    spec = load_spec(PAPER)
    ref = independent_power_flow(spec, shunt_nodes=["bus1"])
    ref["how"] = ("independent_power_flow() in tests/test_network_powerflow.py: scipy.optimize.fsolve (xtol "
                  "1e-13) on the complex nodal equations of problems/paper_test_microgrid.yaml, reactances at "
                  "the unknown common frequency, powers at the DG terminal, flat start E = E_s, phi = 0.1 rad; "
                  "shunt at bus1 (every branch inductive) with share 1e-5 of the load power")
    ref["spec"] = "problems/paper_test_microgrid.yaml"
    ref["shunt_share"] = DEFAULT_SHUNT_SHARE
    return ref


def test_paper_power_flow_matches_the_stored_independent_reference():
    ref = json.loads(REFERENCE.read_text())
    spec = load_spec(PAPER)
    op = NetworkModel(spec, dynamic=False).operating_point(spec.scenarios[0])
    # 1e-8 relative: both are Newton-type solutions converged to ~1e-12 relative residual; the
    # reference is stored with 17 digits
    assert op.w_e == pytest.approx(ref["w_e"], rel=1e-8)
    np.testing.assert_allclose(op.P, ref["P"], rtol=1e-8)
    np.testing.assert_allclose(op.Q, ref["Q"], rtol=1e-8)
    np.testing.assert_allclose(op.E, ref["E"], rtol=1e-8)
    V = [nd["V"] for nd in op.extra["nodes"]]
    np.testing.assert_allclose(V, ref["V"], rtol=1e-8)
    assert [nd["name"] for nd in op.extra["nodes"]] == ref["nodes"]
    assert [s["node"] for s in op.extra["shunts"]] == ["bus1"]


def test_independent_solver_still_reproduces_the_reference():
    ref = json.loads(REFERENCE.read_text())
    now = independent_power_flow(load_spec(PAPER), ["bus1"])
    # 1e-9: the same fsolve run; only library versions may differ
    np.testing.assert_allclose(now["P"], ref["P"], rtol=1e-9)
    assert now["w_e"] == pytest.approx(ref["w_e"], rel=1e-9)


MESHED = """
name: meshed-three-node
system: {phases: 3, nominal_voltage: 230, nominal_frequency: 314.16, voltage_setpoint: 233,
         frequency_setpoint: 316, power_filter_cutoff: 31.4}
dgs:
  - {name: A, node: n1, m: 0.0004, n: 0.002, coupling: {R: 0.05, L: 1.0 mH}}
  - {name: B, node: n2, m: 0.0008, n: 0.004, coupling: {R: 0.08, L: 2.0 mH}}
  - {name: C, node: n3, m: 0.0004, n: 0.002, coupling: {R: 0.05, L: 1.0 mH}}
loads:
  - {name: L1, node: n1, P: 3 kW, Q: 1 kvar}
  - {name: L2, node: n2, R: 20}
  - {name: L3, node: n3, P: 4 kW, Q: 2 kvar}
lines:
  - {name: l12, from: n1, to: n2, R: 0.2, X: 0.1}
  - {name: l23, from: n2, to: n3, R: 0.3, X: 0.15}
  - {name: l31, from: n3, to: n1, R: 0.25, X: 0.12}
"""


def test_meshed_three_node_case_converges_to_the_independent_solution():
    spec = parse_spec(MESHED)
    for dynamic in (False, True):
        model = NetworkModel(spec, dynamic=dynamic)
        op = model.operating_point(spec.scenarios[0])
        assert op.residual < 1e-9
        shunts = [s["node"] for s in op.extra["shunts"]]
        ref = independent_power_flow(spec, shunts)
        # 1e-7 relative: two independent solutions of the same equations, each converged to better
        # than 1e-10 relative residual (fsolve's xtol 1e-13)
        np.testing.assert_allclose(op.P, ref["P"], rtol=1e-7)
        np.testing.assert_allclose(op.Q, ref["Q"], rtol=1e-7)
        np.testing.assert_allclose([nd["V"] for nd in op.extra["nodes"]], ref["V"], rtol=1e-7)
        assert op.w_e == pytest.approx(ref["w_e"], rel=1e-9)
        # the loop carries current both ways round: a radial solver would not see it
        assert set(shunts) == {"n1", "n3"}      # n2 has a resistive load
    # power balance: generation = loads + losses + shunts (W), to the solver's tolerance
    gen = float(np.sum(op.P))
    loss = op.extra["losses"]
    absorbed = op.P_L + loss["P_couplings"] + loss["P_lines"] + sum(s["P"] for s in op.extra["shunts"])
    assert gen == pytest.approx(absorbed, rel=1e-9)   # 1e-9: KCL residual ~1e-12 relative
    assert math.isfinite(op.w_e)


if __name__ == "__main__":
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    REFERENCE.write_text(json.dumps(_paper_reference(), indent=2) + "\n")
