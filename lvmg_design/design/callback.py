"""One CasADi Callback for a vector of constraint values with an exact Jacobian (numpy inside).

The spectral and ssa formulations both evaluate their stability rows outside CasADi (eigenvalues,
Lyapunov equations) and hand IPOPT the values and the exact Jacobian through this wrapper.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def vector_callback(name: str, nX: int, m: int, values: Callable[[np.ndarray], np.ndarray],
                    jacobian: Callable[[np.ndarray], np.ndarray]):
    """CasADi Callback ``g(X)`` (``nX`` inputs, ``m`` outputs) with an exact Jacobian callback.

    Parameters
    ----------
    name
        Name of the CasADi function (the Jacobian is ``name_jac``).
    nX
        Number of decision variables.
    m
        Number of constraint values.
    values
        ``x -> g(x)``, shape ``(m,)``.
    jacobian
        ``x -> dg/dx``, shape ``(m, nX)``; no finite differences are ever taken (``enable_fd`` off).
    """
    import casadi as ca

    keep: list = []

    class Jac(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(f"{name}_jac", {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nX, 1) if i == 0 else ca.Sparsity.dense(m, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, nX)

        def eval(self, arg):
            return [jacobian(np.asarray(arg[0], float).ravel())]

    class G(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nX, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(m, 1)

        def eval(self, arg):
            return [values(np.asarray(arg[0], float).ravel())]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name_, inames, onames, opts):
            j = Jac()
            keep.append(j)                 # CasADi may ask more than once: keep every one alive
            return j

    g = G()
    g._keep = keep
    return g
