"""The optimality evidence says when a 1 % step could not be decided (issue 19's feeder observation).

Near a boundary the stepped design's eigenvalue can be known only to ``±err`` across a floor
(:class:`lvmg_design.errors.IllConditioned`, a real case in tests/test_cert_gfl.py). The step counts as
breaking (every point without a verdict is outside for the searches), but the JSON and the text must say
that it was not decided rather than claim a violation.
"""

import math
from types import SimpleNamespace

import numpy as np

from lvmg_design.certify import Worst
from lvmg_design.design.evidence import optimality
from lvmg_design.text import optimality_lines


class _Evaluator:
    """Two DGs: a 1 % smaller coupling on DG1 has no verdict, on DG2 it violates a floor."""

    model = "network-dynamic"
    par = SimpleNamespace(groups=["DG1", "DG2"], better_down=True, lbx=np.array([0.1, 0.1]),
                          ubx=np.array([10.0, 10.0]))

    def worst(self, x):
        if x[0] < 1.0:
            return Worst(-math.inf, "operating point (ill-conditioned)", "light", math.nan, undecided=True)
        return Worst(-0.01 if x[1] < 1.0 else 0.0, "constraints.min_damping_ratio", "light", 0.099)

    def margin(self, x):
        return self.worst(x).margin


def test_an_undecided_step_is_reported_as_undecided():
    op = optimality(_Evaluator(), SimpleNamespace(x=np.array([1.0, 1.0]), outcome=None, boundary=None))
    d = op.to_dict()
    one, two = d["steps"]
    assert one["breaks"] is True and one["undecided"] is True and one["margin"] is None
    assert two["breaks"] is True and two["undecided"] is False and two["margin"] == -0.01
    assert d["holds"]                       # the status rule is unchanged: no step shown feasible
    text = "\n".join(optimality_lines(SimpleNamespace(optimality=d, verify_model="network-dynamic")))
    assert "DG1 undecided" in text and "DG2 breaks a constraint" in text
