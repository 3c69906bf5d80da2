"""The one structural-zero reduction (A5) on every back-end agrees with its definition C·A·D."""

from __future__ import annotations

import numpy as np

from lvmg_design.linear import reduce, reduction_matrices
from lvmg_design.ops import CA


def _matrix_with_null_vector(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=n)
    A = rng.normal(size=(n, n))
    A -= np.outer(A @ v, v) / (v @ v)           # A·v = 0
    return A, v


def test_numpy_batch_and_casadi_forms_equal_the_definition():
    import casadi as ca

    A, v = _matrix_with_null_vector(7)
    k = 3
    C, D = reduction_matrices(v, k)
    ref = C @ A @ D
    # every form is a few flops per entry on O(1) numbers: agreement to rounding (1e-12)
    np.testing.assert_allclose(reduce(A, v, k), ref, atol=1e-12)
    batch = np.stack([A, 2 * A])
    np.testing.assert_allclose(reduce(batch, v, k), np.stack([ref, 2 * ref]), atol=1e-12)
    np.testing.assert_allclose(np.array(ca.DM(reduce(ca.DM(A), v, k, CA))), ref, atol=1e-12)
    vs = ca.SX.sym("v", 7)                       # a symbolic null vector (the network models)
    f = ca.Function("f", [vs], [reduce(ca.SX(ca.DM(A)), vs, k, CA)])
    np.testing.assert_allclose(np.array(f(v)), ref, atol=1e-12)


def test_the_reduced_spectrum_is_the_full_one_without_the_zero():
    A, v = _matrix_with_null_vector(6, seed=2)
    full = np.sort_complex(np.linalg.eigvals(A))
    red = np.sort_complex(np.concatenate([np.linalg.eigvals(reduce(A, v, 0)), [0.0]]))
    # eigenvalues of O(1) random matrices: LAPACK rounding ~1e-14, 1e-9 leaves room for conditioning
    np.testing.assert_allclose(red, full, atol=1e-9)


def test_participation_from_the_reduced_model_equals_that_of_the_full_matrix():
    """Lifted eigenvectors (O(n) each) against an independent dense eigen-decomposition of A."""
    import scipy.linalg as sla

    from lvmg_design.linear import StateMatrix
    from lvmg_design.modal import analyse

    A, v = _matrix_with_null_vector(8, seed=3)
    sm = StateMatrix.with_structural_zero(A, [f"x{i}" for i in range(8)], v, ref=2)
    modal = analyse(sm, participation=True)
    lam, left, right = sla.eig(A, left=True, right=True)
    for m in modal.modes:
        i = int(np.argmin(np.abs(lam - m.eigenvalue)))
        w = np.abs(left[:, i].conj() * right[:, i])
        ref = w / w.sum()
        got = np.array([m.participation[f"x{j}"] for j in range(8)])
        # participation factors are ratios of O(1) products of unit eigenvectors; two LAPACK
        # decompositions of a well-conditioned 8 x 8 matrix agree to ~1e-12, 1e-8 leaves margin
        np.testing.assert_allclose(got, ref, atol=1e-8)


def test_the_unknowns_layout_round_trips():
    from lvmg_design.models.simplified import Unknowns

    lay = Unknowns(3)
    u = lay.pack([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], 130.0, 377.0)
    assert u.size == lay.size == 8
    E, phi, V_L, w_e = lay.unpack(u)
    assert list(E) == [1.0, 2.0, 3.0] and list(phi) == [0.1, 0.2, 0.3] and (V_L, w_e) == (130.0, 377.0)
