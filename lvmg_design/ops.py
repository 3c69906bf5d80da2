"""Array back-ends, so that each equation of the method is written once.

The equations in :mod:`lvmg_design.models.simplified` take an ``xp``
argument: :data:`NP` evaluates them numerically with numpy (1-D arrays for
per-DG quantities), :data:`CA` builds CasADi expressions (column vectors of
SX or MX) for the design NLP. Both paths therefore come from the same code;
``tests/test_simplified.py`` checks that they agree.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np


def _np_diag(v):
    return np.diag(np.asarray(v, dtype=float).ravel()) if np.ndim(v) else np.array([[v]])


NP = SimpleNamespace(
    name="numpy",
    cos=np.cos,
    sin=np.sin,
    arccos=np.arccos,
    sqrt=np.sqrt,
    sum=np.sum,
    diag=_np_diag,
    outer=np.outer,
    block=np.block,
    zeros=lambda n, m: np.zeros((n, m)),
    eye=np.eye,
    mtimes=lambda a, b: a @ b,
    vec=lambda v: np.asarray(v, dtype=float),
)


def _casadi():
    import casadi as ca

    return SimpleNamespace(
        name="casadi",
        cos=ca.cos,
        sin=ca.sin,
        arccos=ca.acos,
        sqrt=ca.sqrt,
        sum=ca.sum1,
        diag=ca.diag,
        outer=lambda u, v: ca.mtimes(u, v.T),
        block=ca.blockcat,
        zeros=lambda n, m: ca.DM.zeros(n, m),
        eye=ca.DM.eye,
        mtimes=lambda a, b: ca.mtimes(ca.DM(a) if isinstance(a, np.ndarray) else a,
                                      ca.DM(b) if isinstance(b, np.ndarray) else b),
        vec=lambda v: v if hasattr(v, "is_column") else ca.DM(np.asarray(v, dtype=float)),
    )


class _LazyCasadi:
    """CasADi back-end, imported on first use (keeps ``--help`` and numeric paths light)."""

    _ns = None

    def __getattr__(self, item):
        if _LazyCasadi._ns is None:
            _LazyCasadi._ns = _casadi()
        return getattr(_LazyCasadi._ns, item)


CA = _LazyCasadi()
