"""The driver's per-DG polish (issue 19, the 20-DG feeder ending ``feasible``): a verified per-DG design whose
1 % step on one DG alone still meets the constraints has that DG moved alone onto its own boundary.

Independent references: ``analyze`` of every 1 % single-DG step of the designed spec in network-dynamic
(:func:`lvmg_design.certify.worst_constraint`, a fresh build of the model, not the evaluator the polish
searched on), and ``check --model network-dynamic`` of the designed spec written to YAML.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import yaml

import lvmg_design.design.modal  # noqa: F401  (the package, so that its route module is in sys.modules)
from lvmg_design.certify import worst_constraint
from lvmg_design.design import modal, problems, stages
from lvmg_design.design.evaluator import MeasuredEvaluator, SpecEvaluator
from lvmg_design.design.evidence import optimality
from lvmg_design.design.modal.optimise import ModalOutcome
from lvmg_design.design.records import SolveRecord
from tests.test_design_modal import bus

VM = "network-dynamic"


def _step_margins(spec, par, x) -> dict[str, float]:
    """Per varied DG: the worst relative margin of its 1 % step toward the better objective, by ``analyze``."""
    out = {}
    for grp, xs in problems.optimality_steps(par, np.asarray(x, float)):
        if xs is not None:
            out[grp] = worst_constraint(par.apply(spec, xs), VM, None).margin
    return out


def _common_scale(ev, x1: np.ndarray) -> np.ndarray:
    """The best point of the ray ``v·x1`` (the common scale of min-Z, the proportional factor of max-droop)."""
    par = ev.par
    pos = x1 > 0
    b = problems.bracket_boundary(ev.along(x1), 1.0, float(np.max(par.lbx[pos] / x1[pos])),
                                  float(np.min(par.ubx[pos] / x1[pos])), better_down=par.better_down)
    return ev.clipped(x1 * b.value)


def _check_passes(run_cli, tmp_path, spec) -> bool:
    path = tmp_path / "designed.yaml"
    path.write_text(yaml.safe_dump(spec.model_dump(by_alias=True, exclude_none=True)), encoding="utf-8")
    code, stdout, _err = run_cli("check", path, "--model", VM, "--json")
    return code == 0 and json.loads(stdout)["pass"] is True


@pytest.mark.parametrize("command", ["min-Z", "max-droop"])
def test_loose_dg_moved_alone_onto_its_boundary(command, run_cli, tmp_path):
    """The ray's best point of 4 heterogeneous DGs (every DG scaled together: the others bind first, DG4 has
    slack), polished per DG: every 1 % step breaks (``analyze``), the objective is better, ``check`` passes.
    min-Z on the exact margins of a fresh ``analyze`` per point (the generic evaluator of every formulation),
    max-droop on the modal evaluator's operating points (the evaluator of a modal design)."""
    design = {"max_droop": {"proportional": False}} if command == "max-droop" else None
    spec = bus(4, design=design)
    par = (problems.min_z_parametrisation(spec) if command == "min-Z"
           else problems.max_droop_parametrisation(spec))
    ev = SpecEvaluator(spec, par, VM, None, sdp=False)
    if command == "max-droop":
        fast = modal.ModalEvaluator(spec, par, VM)
        ev = MeasuredEvaluator(ev, fast.margin, fast.worst)
    x0 = _common_scale(ev, np.ones(par.lbx.size))
    before = _step_margins(spec, par, x0)
    assert any(m >= 0 for m in before.values())            # a DG with slack: its 1 % step alone still meets
    st = stages.Stage(VM, None, x0, ev.spec_at(x0), True, True, SolveRecord(), verification=ev.verify(x0))
    opt = stages.coordinate_stage(ev, st, optimality(ev, st), budget_seconds=60.0)
    assert opt.holds
    after = _step_margins(spec, par, st.x)
    assert set(after) == set(before)                       # no DG went to its bound (each still has a step)
    assert all(m < 0 for m in after.values()), after       # every 1 % step breaks a constraint
    f = problems._objective(par)
    # better by more than the brentq tolerance of the searches (1e-9) and the retreat (1e-3 at most): the loose
    # DG moved measured 47 % (min-Z) and 60 % (max-droop) here
    assert f(st.x) < f(x0) - 1e-2 * abs(f(x0))
    assert worst_constraint(par.apply(spec, st.x), VM, None).margin >= 0
    assert _check_passes(run_cli, tmp_path, st.spec)


def test_converged_answer_with_a_loose_dg_ends_solved(monkeypatch, run_cli, tmp_path):
    """An optimiser that reports convergence at a point where one DG has slack (the stall of the 20-DG
    feeder, here forced: its answer is the common scale of a 5-DG bus): the design still ends ``solved``,
    better than the optimiser's answer, every 1 % step breaking and the written design passing ``check``."""
    route = sys.modules["lvmg_design.design.modal.route"]
    answer = {}

    def common_scale_sqp(ev, x0, max_iter=None, max_seconds=None, max_points=None):
        lbx, ubx = np.asarray(ev.par.lbx, float), np.asarray(ev.par.ubx, float)
        b = problems.bracket_boundary(lambda v: ev.worst(np.clip(v * x0, lbx, ubx))[0], 1.0,
                                      float(np.max(lbx / x0)), float(np.min(ubx / x0)), better_down=True)
        x = np.clip(b.value * x0, lbx, ubx)
        answer["x"] = x
        return ModalOutcome(x=x, success=True, status="converged (the common scale)", iterations=1,
                            evaluations=b.evaluations, seconds=0.0, build_seconds=0.0, multipliers={},
                            bound_multipliers=None, objective=float(ev.f_fun(x)[0]), rows=0)

    monkeypatch.setattr(route, "optimise_sqp", common_scale_sqp)
    spec = bus(5)
    par = problems.min_z_parametrisation(spec)
    r = problems.min_z(spec, sdp=False)
    assert r.status == "solved", r.warnings
    x0 = answer["x"]
    assert any(m >= 0 for m in _step_margins(spec, par, x0).values())       # the optimiser's answer: slack
    Z0 = np.array([abs(d.coupling.impedance(377.0)) for d in spec.dgs])
    x = np.array([d["Z"] for d in r.dgs]) / Z0
    # better than the optimiser's answer by far more than the retreats (1e-3 at most)
    assert np.sum(x * Z0) < np.sum(x0 * Z0) * (1 - 1e-2)
    assert all(m < 0 for m in _step_margins(spec, par, x).values())
    assert _check_passes(run_cli, tmp_path, r.spec)
