"""DARE gain, Lyapunov P, Chen's robust term and the γ range, checked independently."""

import numpy as np
import pytest

from hexagen.codegen.riccati import gamma_max, spectral_radius, theorem1

NAMES = ["paper-sim", "s550", "typhoon-h480"]


def hamiltonian_dare(A, B, Q, R):
    """Independent DARE solution: stable invariant subspace of the symplectic matrix
    (Laub 1979), by plain eigenvectors rather than scipy's QZ on the extended pencil."""
    n = A.shape[0]
    G = B @ np.linalg.solve(R, B.T)
    Ai = np.linalg.inv(A)
    Z = np.block([[A + G @ Ai.T @ Q, -G @ Ai.T], [-Ai.T @ Q, Ai.T]])
    ev, V = np.linalg.eig(Z)
    Vs = V[:, np.abs(ev) < 1]
    assert Vs.shape[1] == n
    return np.real(Vs[n:] @ np.linalg.inv(Vs[:n]))


@pytest.mark.parametrize("name", NAMES)
def test_gains_residuals_and_stability(designs, name):
    for s in designs[name].subsystems:
        A, B, Q, R = (np.array(M) for M in (s.A, s.B, s.Q, s.R))
        X = hamiltonian_dare(A, B, Q, R)
        # Both are backward-stable solutions of a problem with condition ~1e4: 1e-7 relative.
        np.testing.assert_allclose(s.X, X, rtol=1e-7, err_msg=s.name)
        K_ref = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)[0]
        np.testing.assert_allclose(s.K, K_ref, rtol=1e-7, err_msg=s.name)
        assert s.dare_residual <= 1e-9 and s.lyapunov_residual <= 1e-9
        Abar = A + B @ np.array([s.K])
        P = np.array(s.P)
        # Lyapunov equation with Ā (docs/design.md erratum 4), recomputed here: relative 1e-9.
        res = Abar.T @ P @ Abar - P + Q
        assert np.linalg.norm(res) <= 1e-9 * np.linalg.norm(P)
        assert np.linalg.eigvalsh(P).min() > 0
        np.testing.assert_allclose(s.L, (B.T @ P @ Abar)[0], rtol=1e-12)
        assert spectral_radius(Abar) < 1
        assert s.rho_robust < 1
        assert 0 <= s.gamma < s.gamma_max
        assert s.riccati_iterations > 0


@pytest.mark.parametrize("name", NAMES)
def test_gamma_max_is_the_stability_edge(designs, name):
    for s in designs[name].subsystems:
        A, B, K, L = np.array(s.A), np.array(s.B), np.array([s.K]), np.array([s.L])
        gm = s.gamma_max
        assert spectral_radius(A + B @ (K - gm * (1 - 1e-9) * L)) < 1
        assert spectral_radius(A + B @ (K - gm * (1 + 1e-9) * L)) >= 1
        # Every γ in [0, γ_max) is stabilising, on a fine grid.
        for g in np.linspace(0, gm, 400, endpoint=False):
            assert spectral_radius(A + B @ (K - g * L)) < 1
        assert s.gamma_limit < gm and np.float32(s.gamma_limit) == s.gamma_limit


def test_gamma_max_zero_and_infinite():
    A = np.array([[1.2]])
    B = np.array([[1.0]])
    assert gamma_max(A, B, np.array([[0.0]]), np.array([[1.0]])) == 0.0
    # L = 0: γ has no effect, the loop stays Schur for every γ.
    assert gamma_max(np.array([[0.5]]), B, np.array([[0.0]]), np.array([[0.0]])) == float("inf")


def test_theorem1_margin():
    # Scalar case worked by hand: λmin(Q) = 1, BᵀPB = b = 0.5, ‖L‖ = 1, γ = 1:
    # 1 - 0.5 (1 + γ1)^2 - γ1^2 / 2 > 0  <=>  γ1^2 + γ1 - 0.5 < 0  <=>  γ1 < (-1 + √3) / 2.
    th = theorem1(np.array([[1.0]]), np.array([[1.0]]), np.array([[0.5]]), np.array([[1.0]]), 1.0)
    assert th.gamma1_max == pytest.approx((-1 + np.sqrt(3)) / 2, rel=1e-12)
    th0 = theorem1(np.array([[1.0]]), np.array([[1.0]]), np.array([[0.5]]), np.array([[2.0]]), 1.0)
    assert th0.gamma1_max == 0.0


def test_lqr_gain_against_scipy_on_a_double_integrator():
    """exact.dlqr on z's chain at h = 10 ms (Euler), against scipy's DARE solution and the gain
    -(R + BᵀXB)⁻¹BᵀXA written out here (the design's convention u = K e): gain and solution to
    1e-9, and the closed loop Schur. Built in the test's body, so a wrong gain fails here, not in a
    fixture."""
    from scipy.linalg import solve_discrete_are

    from hexagen.codegen import exact

    h = 0.01
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.0], [h]])
    Q, R = np.diag([57.31, 16.35]), np.array([[1.0]])
    X_ref = solve_discrete_are(A, B, Q, R)
    K_ref = -np.linalg.solve(R + B.T @ X_ref @ B, B.T @ X_ref @ A)
    K, X = exact.dlqr(A, B, Q, R, X_ref)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    np.testing.assert_allclose(X, X_ref, rtol=1e-9)
    assert spectral_radius(A + B @ K) < 1
