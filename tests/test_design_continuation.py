"""Design answers that hold in the verification model (issue 10, points 3-7).

- continuation simplified -> network-dynamic: the answer meets the constraints in network-dynamic,
  checked by an independent numeric analysis of the designed spec;
- one-parameter problems by bracketing: the same factor as brentq in ``check``;
- the damping floor on the droop modes (``constraints.damping_modes``): network-dynamic max-droop on
  the paper microgrid at zeta >= 0.3 is infeasible with the floor on every mode (a dq-frame artefact
  on the coupling current mode) and feasible with the default rule, the bound confirmed by brentq;
- optimality evidence on a 10-DG simplified fleet; a stopped IPOPT with a verified start is
  ``feasible``; ``--json`` prints the document on a solver failure.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lvmg_design.analysis import analyze
from lvmg_design.check import binding_factor
from lvmg_design.constraints import DROOP_SHARE, damping_modes, droop_share, evaluate
from lvmg_design.design import max_droop, min_z
from lvmg_design.errors import SolverFailure
from lvmg_design.spec import _validate, load_spec
from tests.conftest import PAPER, PROBLEMS, bus_fleet_spec, in_verify_model

MIN_Z = PROBLEMS / "paper_min_z.yaml"


def _set(spec, **design):
    """The spec with design/constraints options set (``section__key=value``)."""
    data = spec.model_dump(by_alias=True, exclude_none=True)
    for key, value in design.items():
        section, _, name = key.partition("__")
        target = data.setdefault(section, {})
        for part in name.split("__")[:-1]:
            target = target.setdefault(part, {})
        target[name.split("__")[-1]] = value
    return _validate(data, None)


def _passes(spec, model) -> bool:
    res = analyze(spec, model=model, participation=False)
    return all(evaluate(s, spec.constraints, spec.system.E_s, spec.system.w_s).passed for s in res.scenarios)


@pytest.fixture(scope="module")
def continued():
    return min_z(load_spec(MIN_Z), sdp=False)


def test_continuation_meets_network_dynamic(continued):
    r = continued
    assert in_verify_model(r) == "solved" and r.model == "network-dynamic" and r.design_model == "simplified"
    assert _passes(r.spec, "network-dynamic")                       # independent numeric analysis
    first, last = r.continuation[0], r.continuation[-1]
    assert first["model"] == "simplified" and first["meets_constraints_in_network-dynamic"] is False
    assert last["model"] == "network-dynamic" and last["verified"]
    doc = r.to_dict()
    assert doc["verify_model"] == "network-dynamic" and doc["verification"]["model"] == "network-dynamic"
    # DG2 alone 2 % smaller violates in network-dynamic: a minimum there (DG1 sits at its lower bound)
    dg2 = next(d for d in r.dgs if d["name"] == "DG2")
    assert not _passes(r.spec.replace("dgs.DG2.coupling.Z", 0.98 * dg2["Z"]), "network-dynamic")
    assert all(s["breaks"] or s["at_bound"] for s in r.optimality["steps"])
    # never worse than the common scale on the same spec
    cmp_ = r.optimality["common_scale_comparison"]
    assert cmp_["per_dg"] <= cmp_["common_scale"]


def test_common_scale_by_bracketing_equals_check(continued):
    spec = _set(load_spec(MIN_Z), design__min_Z__common_scale=True)
    r = min_z(spec, sdp=False)
    assert in_verify_model(r) == "solved"
    # check's brentq per scenario (factor on every coupling from the spec's values); the design needs all
    k = max(binding_factor(spec, "dgs.*.coupling.Z", sc.name, "network-dynamic", rising=False).value
            for sc in spec.scenarios)
    # the design stops at a relative margin of 1e-6 (TARGET_MARGIN) on the feasible side, check at 0: the
    # damping ratio moves ~0.1 per unit of ln Z, so the two differ by ~1e-6 relative; 1e-5 leaves headroom
    assert r.scale == pytest.approx(k, rel=1e-5) and r.scale >= k * (1 - 1e-9)
    assert _passes(r.spec, "network-dynamic")


def test_network_mode_damping_is_a_frame_artefact():
    # droop gains x 0.3: the droop modes are better damped than the coupling current mode -106.5 +- j365
    # (dq damping ratio 0.28), which is then the least-damped mode and exempt
    spec = load_spec(PAPER).scale("dgs.*.m", 0.3)
    res = analyze(spec, model="network-dynamic")
    subject, exempt = damping_modes(res.scenarios[0].modal, res.scenarios[0].state_matrix, "droop")
    assert exempt, "the network model has current modes"
    w_e = res.scenarios[0].op.w_e
    for m in exempt:
        # a current mode: in dq it sits near +-j w_e (an RL decay of the stationary frame) or is very fast
        assert droop_share(m) < DROOP_SHARE
        assert abs(abs(m.im) - w_e) < 0.1 * w_e or -m.re > 1e3
    # the least-damped subject mode is a droop mode: it sets the damping margin
    assert droop_share(min(subject, key=lambda m: m.damping_ratio)) >= DROOP_SHARE
    # the simplified model: every state a droop state, the floor on every mode (the published method)
    simp = analyze(spec, participation=False).scenarios[0]
    assert damping_modes(simp.modal, simp.state_matrix, "droop")[1] == ()


def test_network_dynamic_max_droop_feasible_with_the_droop_rule():
    spec = _set(load_spec(PAPER), constraints__min_damping_ratio=0.3, constraints__min_decay_rate=5.0)
    every = max_droop(_set(spec, constraints__damping_modes="all"), model="network-dynamic", sdp=False)
    # the coupling current mode -106.5 +- j365 has a dq damping ratio 0.28 < 0.3 whatever the droop gains
    assert every.status == "infeasible"
    r = max_droop(spec, model="network-dynamic", sdp=False)
    assert in_verify_model(r) == "solved" and r.critical["binding"] == "constraints.min_damping_ratio"
    # the bound, by check's brentq on the same rule (every m times k, from the spec's values)
    k = binding_factor(spec, "dgs.*.m", spec.scenarios[0].name, "network-dynamic", rising=False).value
    assert r.scale == pytest.approx(k, rel=1e-5)              # as above: 1e-6 target margin, headroom
    assert _passes(r.spec, "network-dynamic")
    assert not _passes(r.spec.scale("dgs.*.m", 1.01), "network-dynamic")


def _fleet(N: int):
    """N distinct DGs on one bus, zeta >= 0.1, verified with the simplified model alone.

    (With the decay floor Re <= -5 as well, the per-DG NLP of this 10-DG fleet stops at IPOPT's
    iteration limit, where modes coalesce on the floors, and the answer is honestly ``feasible``.)
    """
    return bus_fleet_spec(N, constraints={"min_damping_ratio": 0.1})


def _worst(sp) -> float:
    res = analyze(sp, participation=False)
    return min(min(evaluate(s, sp.constraints, sp.system.E_s, sp.system.w_s).margins.values())
               for s in res.scenarios)


def test_optimality_evidence_on_ten_dgs():
    sp = _fleet(10)
    r = min_z(sp, sdp=False)
    assert in_verify_model(r) == "solved", r.warnings
    op = r.optimality
    assert op["model"] == "simplified" and op["multipliers"]
    assert any(k.startswith("constraints.min_damping_ratio") for k in op["multipliers"])
    Z = {d["name"]: d["Z"] for d in r.dgs}
    lo = sp.design.min_Z.bounds.Z[0]
    steps = {s["dg"]: s for s in op["steps"]}
    assert set(steps) == set(Z)
    for name, z in Z.items():
        if steps[name]["at_bound"]:
            assert z == pytest.approx(lo, rel=1e-3)
            continue
        # the reported evidence, re-done here: that DG alone 1 % smaller violates a constraint
        assert steps[name]["breaks"] is True
        assert _worst(r.spec.replace(f"dgs.{name}.coupling.Z", 0.99 * z)) < 0
    cmp_ = op["common_scale_comparison"]
    assert cmp_["per_dg"] <= cmp_["common_scale"] * (1 + 1e-9)


def test_stopped_solver_with_a_verified_start_is_feasible():
    spec = _set(load_spec(MIN_Z), design__verify_model="simplified")
    r = min_z(spec, sdp=False, ipopt={"ipopt.max_iter": 1})       # IPOPT cannot converge in one iteration
    assert in_verify_model(r) == "feasible" and in_verify_model(r) in ("solved", "feasible")
    assert any("not proven optimal" in w for w in r.warnings)
    assert _worst(r.spec) >= 0


def test_json_on_solver_failure(run_cli, monkeypatch):
    import lvmg_design.design as design

    def fail(*_a, **_k):
        raise SolverFailure("IPOPT stopped with Restoration_Failed")

    monkeypatch.setattr(design, "min_z", fail)
    code, out, err = run_cli("min-Z", MIN_Z, "--json")
    assert code == 1
    doc = json.loads(out)
    assert doc["status"] == "failed" and "Restoration_Failed" in doc["reason"]


def test_bad_rule_names_the_field(run_cli, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MIN_Z.read_text().replace("min_damping_ratio: 0.1", "min_damping_ratio: 0.1\n  damping_modes: "
                                                                       "some", 1))
    code, _out, err = run_cli("check", bad)
    assert code == 2 and "constraints.damping_modes" in err and len(err.strip().splitlines()) == 1


def test_spectral_rows_select_the_same_modes():
    """The NLP's droop mask (reduced states) picks the modes the numeric rule picks (lifted states)."""
    from lvmg_design.constraints import droop_shares, is_droop_state

    spec = load_spec(PAPER)
    s = analyze(spec, model="network-dynamic").scenarios[0]
    import scipy.linalg as sla

    lam, vl, vr = sla.eig(s.state_matrix.A_r, left=True, right=True)
    mask = np.array([is_droop_state(x) for x in s.state_matrix.reduced_states])
    shares = droop_shares(vl, vr, mask)
    picked = lam[shares >= DROOP_SHARE]
    subject, _ = damping_modes(s.modal, s.state_matrix, "droop")
    # the NLP rows (droop modes by the mask) and the numeric rule give the same least-damped mode, so the same
    # damping margin (1e-6 relative: the same matrix, two eigen-decompositions)
    zeta = -picked.real / np.abs(picked)
    least = min(subject, key=lambda m: m.damping_ratio)
    assert zeta.min() == pytest.approx(least.damping_ratio, rel=1e-6)
    assert np.min(np.abs(picked - least.eigenvalue)) <= 1e-6 * abs(least.eigenvalue)


def test_batch_rule_equals_damping_modes():
    """study's batch helper (network fidelities) gives the damping ratio damping_modes gives."""
    from lvmg_design.constraints import is_droop_state, least_damping_ratio

    spec = load_spec(PAPER).scale("dgs.*.m", 0.3)     # the coupling current mode is then the least damped
    s = analyze(spec, model="network-dynamic", participation=False).scenarios[0]
    sm = s.state_matrix
    lam = np.linalg.eigvals(sm.A_r)
    mask = np.array([is_droop_state(x) for x in sm.reduced_states])
    subject, exempt = damping_modes(s.modal, sm, "droop")
    assert exempt
    # same matrix, two eigen-decompositions: 1e-9 relative
    assert least_damping_ratio(sm.A_r, lam, mask, "droop") == pytest.approx(
        min(m.damping_ratio for m in subject), rel=1e-9)
    assert least_damping_ratio(sm.A_r, lam, mask, "all") == pytest.approx(
        min(m.damping_ratio for m in s.modal.modes), rel=1e-9)


def test_binding_names_the_bound_when_a_bound_decides():
    # no floor beyond stability: with the simplified model the couplings fall to their lower bound, which then
    # decides (network-dynamic loses stability first, at a common scale 0.176)
    spec = _set(load_spec(MIN_Z), constraints__min_damping_ratio=0.0, constraints__min_decay_rate=0.0,
                design__min_Z__common_scale=True, design__verify_model="simplified")
    r = min_z(spec, sdp=False)
    assert in_verify_model(r) in ("solved", "feasible") and r.critical["binding"] == "design.min_Z.bounds.Z"
    assert min(d["Z"] for d in r.dgs) == pytest.approx(spec.design.min_Z.bounds.Z[0], rel=1e-9)
