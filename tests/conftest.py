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


def bus_fleet_spec(N: int, constraints: dict | None = None, design: dict | None = None, name: str = "fleet"):
    """N distinct heterogeneous DGs on one bus (the spread of benchmarks/bench_design_scale.py), verified
    with the simplified model alone unless ``design`` says otherwise; ζ ≥ 0.1 and Re λ ≤ −5 by default."""
    from lvmg_design.spec import _validate

    dgs = []
    for i in range(N):
        f = 1.0 + 0.37 * ((i * 7) % 5) / 4
        dgs.append({"name": f"DG{i + 1}", "m": 0.005 / f, "n": 0.01 / f,
                    "coupling": {"R": 0.11 + 0.08 * (i % 3) / 2, "L": 0.77e-3 * (1 + 0.5 * (i % 4) / 3)}})
    return _validate({
        "name": f"{name}-{N}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs,
        "loads": [{"name": "load", "R": 47.0 / (N / 2), "X": 56.5 / (N / 2)}],
        "constraints": constraints if constraints is not None else {"min_damping_ratio": 0.1, "min_decay_rate": 5.0},
        "design": {"verify_model": "simplified", **(design or {})},
    }, None)


def assert_each_smaller_coupling_fails(run_cli, tmp_path, designed: dict, model: str) -> None:
    """``check --model model`` of the designed spec ``designed`` (a spec mapping) with a 1 % smaller coupling on
    each DG alone fails (exit 1, ``pass`` false): the single-DG evidence of a ``solved`` min-Z design."""
    import json

    import yaml

    for i, d in enumerate(designed["dgs"]):
        data = json.loads(json.dumps(designed))
        c = data["dgs"][i]["coupling"]
        # a written spec keeps the input's coupling form (R/L, R/X or Z/theta): 1 % smaller |Z| at the same
        # angle is every magnitude field times 0.99
        for key in ("Z", "R", "L", "X"):
            if key in c:
                c[key] = float(c[key]) * 0.99
        one = tmp_path / f"smaller_{i}.yaml"
        one.write_text(yaml.safe_dump(data), encoding="utf-8")
        code, stdout, _ = run_cli("check", one, "--model", model, "--json")
        assert code == 1 and json.loads(stdout)["pass"] is False, d["name"]


def in_verify_model(result) -> str:
    """The status a design has in its verification model alone (issue 25).

    A design that a more faithful model rejects is ``optimistic`` overall; the tests of the engine in the
    simplified model (``verify_model: simplified``, fast) assert the verification model's own verdict
    instead, and that the only change to it is such a rejection (``cross_fidelity`` says which model).
    """
    if result.status == "optimistic" and result.status_in_verify_model not in (None, "optimistic"):
        from lvmg_design.design.crosscheck import rejected_by

        assert rejected_by(result.cross_check) is not None, result.reason
        return result.status_in_verify_model
    return result.status


def json_in_verify_model(doc: dict, code: int | None = None) -> str:
    """:func:`in_verify_model` of a design command's JSON document (and its exit code, when given)."""
    status = doc["status"]
    if code is not None:
        assert code == (0 if status in ("solved", "feasible") else 1), (code, status)
    if status == "optimistic" and doc.get("status_in_verify_model") not in (None, "optimistic"):
        cc = doc.get("cross_fidelity") or {}
        det = cc.get("detailed") or {}
        rejected = (cc.get("applicable") and not (cc.get("stable") and cc.get("meets_constraints"))) or (
            det.get("applicable") and not (det.get("stable") and det.get("meets_constraints")))
        assert rejected, doc.get("reason")
        return doc["status_in_verify_model"]
    return status


def central_jacobian(nl):
    """Central differences of a nonlinear model's right-hand side at its rest point ``nl.x0``
    (``nl.rhs(x, p)``), each state stepped by ``1e-6·max(1, |x_j|)``: truncation ~1e-12 and round-off
    ~eps/h ~1e-10 of each row's scale, the reference the tests compare an analytic ``A`` with."""
    import numpy as np

    x0 = nl.x0
    fd = np.zeros((x0.size, x0.size))
    for j in range(x0.size):
        h = 1e-6 * max(1.0, abs(x0[j]))
        e = np.zeros_like(x0)
        e[j] = h
        fd[:, j] = (nl.rhs(x0 + e, nl.p0) - nl.rhs(x0 - e, nl.p0)) / (2 * h)
    return fd


def bus_network_spec(units: int = 3):
    """``units`` DGs on 35 m cables to one load bus (light load): a network model with droop, coupling-current
    and line modes (the network-dynamic matrix of tests/test_design_ssa.py and tests/test_damping_rule.py)."""
    from lvmg_design.spec import Spec

    dgs, lines = [], []
    for i in range(units):
        dgs.append({"name": f"DG{i + 1}", "node": f"n{i + 1}", "m": 0.005, "n": 0.01,
                    "coupling": {"R": 0.11 + 0.04 * i, "L": 0.77e-3}})
        lines.append({"name": f"l{i + 1}", "from": f"n{i + 1}", "to": "load", "R": 0.162 * 0.035,
                      "X": 0.0832 * 0.035})
    return Spec.from_mapping({
        "name": f"bus{units}",
        "system": {"phases": 3, "nominal_voltage": 130, "nominal_frequency": 377, "voltage_setpoint": 132,
                   "frequency_setpoint": 380, "power_filter_cutoff": 31.85},
        "dgs": dgs, "lines": lines,
        "loads": [{"name": "load", "node": "load", "R": 47.0 / 1.5, "X": 56.5 / 1.5}],
    })
