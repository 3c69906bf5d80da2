"""certify.py: Lyapunov/Cholesky and SDP certificates, sector matrix, bracketing (no NLP involved)."""

import numpy as np
import pytest

from lvmg_design import certify


def _pair(re: float, im: float) -> np.ndarray:
    """A real 2x2 block with eigenvalues re ± j·im, made non-normal by a similarity."""
    J = np.array([[re, im], [-im, re]])
    T = np.array([[1.0, 3.0], [0.0, 0.2]])
    return T @ J @ np.linalg.inv(T)


def _system(re: float, im: float) -> np.ndarray:
    A = np.zeros((4, 4))
    A[:2, :2] = _pair(re, im)
    A[2:, 2:] = np.diag([-50.0, -3.0])
    A[0, 3] = 40.0                      # coupling keeps the spectrum but makes A badly scaled
    return A


def test_lyapunov_certificate_separates_stable_from_unstable():
    assert certify.lyapunov_certificate(_system(-0.5, 20.0)).passed
    assert not certify.lyapunov_certificate(_system(+0.5, 20.0)).passed


@pytest.mark.parametrize("zeta_floor", [0.02, 0.03])
def test_sector_certificate_matches_damping_ratio(zeta_floor):
    from lvmg_design.modal import damping_ratio

    A = _system(-0.5, 20.0)
    # the truth from the spectrum of A itself (LAPACK), not from the parameters the matrix was
    # built with: the least damped pair has ζ = 0.5/|−0.5 + 20j| ≈ 0.0250, between the two floors
    zeta = float(np.min(damping_ratio(np.linalg.eigvals(A))))
    expected = zeta > zeta_floor
    cert = certify.certify_matrix(A, sigma=0.0, zeta=zeta_floor)
    assert cert.passed is expected
    assert cert.sdp_passed is expected           # the SDP (Clarabel) agrees on this small case


def test_the_two_sector_floors_straddle_the_damping_ratio():
    # both outcomes of the test above are exercised: one floor below, one above the true ζ
    from lvmg_design.modal import damping_ratio

    zeta = float(np.min(damping_ratio(np.linalg.eigvals(_system(-0.5, 20.0)))))
    assert 0.02 < zeta < 0.03


@pytest.mark.parametrize("sigma, expected", [(0.4, True), (0.6, False)])
def test_decay_certificate_matches_real_part(sigma, expected):
    cert = certify.certify_matrix(_system(-0.5, 20.0), sigma=sigma, zeta=0.0)
    assert cert.passed is expected
    assert cert.damping is None                  # ζ_min = 0 is implied by the decay certificate


def test_sector_matrix_rotates_eigenvalues():
    A = _system(-0.5, 20.0)
    zeta = 0.3
    lam = np.linalg.eigvals(A)
    w = np.sqrt(1 - zeta**2) + 1j * zeta
    expected = np.concatenate([w * lam, np.conj(w) * lam])
    got = np.linalg.eigvals(certify.sector_matrix(A, zeta))
    # eigenvalues matched as sets; 1e-9 relative is round-off for an 8x8 matrix with norm ~50
    for z in expected:
        assert np.min(np.abs(got - z)) < 1e-9 * np.max(np.abs(expected))


def test_balance_keeps_eigenvalues():
    A = _system(-0.5, 20.0)
    A_b, t = certify.balance(A)
    assert np.allclose(np.diag(1 / t) @ A @ np.diag(t), A_b)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(A_b)), np.sort_complex(np.linalg.eigvals(A)))


def test_bracket_finds_the_boundary():
    # feasible above 2: an answer 0.05 % above agrees within 0.1 %, one 1 % above does not
    ok = certify.bracket(lambda x: x - 2.0, 2.001, 0.1, 10.0, feasible_above=True)
    assert ok.root == pytest.approx(2.0, rel=1e-9) and ok.agrees
    off = certify.bracket(lambda x: x - 2.0, 2.02, 0.1, 10.0, feasible_above=True)
    assert not off.agrees
    # a maximisation: feasible below 3
    up = certify.bracket(lambda x: 3.0 - x, 2.999, 0.1, 10.0, feasible_above=False)
    assert up.root == pytest.approx(3.0, rel=1e-9) and up.agrees
    # an answer on its bound is reported as such
    assert certify.bracket(lambda x: x + 1.0, 0.1, 0.1, 10.0, feasible_above=True).at_bound
