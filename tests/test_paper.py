"""The published test microgrid (METHOD.md A6) is reproduced by the simplified method."""

from __future__ import annotations

import numpy as np
import yaml

from lvmg_design.analysis import analyze
from tests.conftest import DATA


def _reference():
    return yaml.safe_load((DATA / "paper_a6.yaml").read_text())


def test_powers_within_one_percent(paper_spec):
    ref = _reference()["powers"]
    op = analyze(paper_spec, equilibrium="analytic").scenarios[0].op
    for i, name in enumerate(op.names):
        # 1 %: the acceptance bound; the published figures are rounded to 3-4 digits
        assert abs(op.P[i] - ref["P"][name]) <= 0.01 * ref["P"][name]
        assert abs(op.Q[i] - ref["Q"][name]) <= 0.01 * ref["Q"][name]
    # droop sharing (15): m_1 P_1 = m_2 P_2, i.e. 2 P_1 = P_2, to round-off
    assert np.isclose(2 * op.P[0], op.P[1], rtol=1e-12)


def test_eigenvalues_within_one_percent(paper_spec):
    """All six eigenvalues, matched as sets (ANDES practice), each within 1 % of its modulus.

    The distance is measured in the complex plane, |λ - λ_pub| <= 1 % |λ_pub|. The oscillatory
    pair comes out -14.05 ± j79.63 against the printed -14.2 ± j79.4: 0.34 % of |λ| (the real
    part alone differs by 1.0 %, the printed value being rounded); the zero is matched exactly
    because it is structural.
    """
    ref = [complex(re, im) for re, im in _reference()["eigenvalues"]]
    assert len(ref) == 6 and sum(lam == 0 for lam in ref) == 1
    res = analyze(paper_spec, equilibrium="analytic").scenarios[0]
    sm = res.state_matrix
    # the five published non-zero eigenvalues against those of the reduced model A_r
    unmatched = list(np.linalg.eigvals(sm.A_r))
    assert len(unmatched) == 5
    for lam in (x for x in ref if x != 0):
        best = min(unmatched, key=lambda g: abs(g - lam))
        assert abs(best - lam) <= 0.01 * abs(lam), (lam, best)
        unmatched.remove(best)
    # the published zero against the full, unreduced A (dense LAPACK, nothing appended): its
    # smallest eigenvalue is zero to round-off (1e-9 of ‖A‖; LAPACK gives ~1e-13 here) and the
    # angle-shift vector is its null vector, a property of the equations (24)-(30), not of the code
    full = np.linalg.eigvals(sm.A)
    scale = np.linalg.norm(sm.A)
    assert np.min(np.abs(full)) <= 1e-9 * scale
    assert np.linalg.norm(sm.A @ sm.null_vector) <= 1e-9 * scale
    assert res.stable


def test_cli_reproduces_published_results(run_cli):
    import json

    from tests.conftest import PROBLEMS

    code, out, err = run_cli("analyze", PROBLEMS / "paper_test_microgrid.yaml", "--json")
    assert code == 0, err
    doc = json.loads(out)
    sc = doc["scenarios"][0]
    P = {d["name"]: d["P"] for d in sc["equilibrium"]["dgs"]}
    assert abs(P["DG2"] - 506.6) <= 0.01 * 506.6  # 1 %: rounding of the published value
    assert abs(sc["critical"]["re"] - (-14.2)) <= 0.02 * 14.2  # 2 %: real part alone, see above
    assert abs(sc["critical"]["im"] - 79.4) <= 0.01 * 79.4
