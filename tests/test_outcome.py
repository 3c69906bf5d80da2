"""The one status rule (design/outcome.py): every combination of evidence, and the JSON string it renders."""

import json

import pytest

from lvmg_design.design.outcome import Evidence, Status, decide_status
from lvmg_design.design.result import DesignResult

CASES = [
    (Evidence(error=True, verified=True), Status.FAILED),          # an error wins over anything gathered
    (Evidence(), Status.INFEASIBLE),
    (Evidence(lower_only=True), Status.OPTIMISTIC),
    (Evidence(verified=True, optimal=True, optimality_holds=True, robust=False), Status.NOT_ROBUST),
    (Evidence(verified=True, optimal=True, optimality_holds=True, rejected_by="detailed"), Status.OPTIMISTIC),
    (Evidence(verified=True, optimal=True, optimality_holds=True), Status.SOLVED),
    (Evidence(verified=True, optimal=True, optimality_holds=True, robust=True), Status.SOLVED),
    (Evidence(verified=True, optimal=True), Status.FEASIBLE),     # converged, a 1 % step still meets them
    (Evidence(verified=True, optimality_holds=True), Status.FEASIBLE),   # a start or replacement, not IPOPT's
]


@pytest.mark.parametrize(("evidence", "status"), CASES)
def test_decide_status(evidence, status):
    assert decide_status(evidence) is status
    assert status.exit_code == (0 if status in (Status.SOLVED, Status.FEASIBLE) else 1)


def test_result_status_is_typed_and_renders_as_the_contract_string():
    r = DesignResult(command="min-Z", status="feasible", model="simplified", equilibrium_method="analytic",
                     dgs=(), scale=None, critical=None, verification=None)
    assert r.status is Status.FEASIBLE and r.ok and not r.solved
    doc = json.loads(json.dumps(r.to_dict()))
    assert doc["status"] == "feasible" and doc["status_in_verify_model"] == "feasible"
    with pytest.raises(ValueError):
        DesignResult(command="min-Z", status="solvd", model="simplified", equilibrium_method="analytic",
                     dgs=(), scale=None, critical=None, verification=None)
