"""Offline solutions for one subsystem: DARE gain, Lyapunov P, Chen's robust term, γ range.

Sign convention (docs/design.md, conventions): u = K e, so K = -(R + BᵀXB)⁻¹ BᵀXA, the negative of scipy's
and python-control's gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _rel(residual: np.ndarray, *scale: np.ndarray) -> float:
    return float(np.linalg.norm(residual) / max(sum(np.linalg.norm(s) for s in scale), 1e-300))


def dlqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(K, X): X solves the DARE AᵀXA - X - AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q = 0; K = -(R + BᵀXB)⁻¹BᵀXA."""
    X = solve_discrete_are(A, B, Q, R)
    X = (X + X.T) / 2
    K = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    return K, X


def dare_residual(A, B, Q, R, X) -> float:
    """Relative Frobenius residual of the DARE at X."""
    G = A.T @ X @ B
    res = A.T @ X @ A - X - G @ np.linalg.solve(R + B.T @ X @ B, G.T) + Q
    return _rel(res, A.T @ X @ A, X, Q)


def lyapunov(Abar, Q) -> np.ndarray:
    """P solving Āᵀ P Ā - P + Q = 0 (paper eq 19 with docs/design.md erratum 4).

    scipy's ``solve_discrete_lyapunov(a, q)`` solves a X aᴴ - X + q = 0, hence a = Āᵀ.
    """
    P = solve_discrete_lyapunov(Abar.T, Q)
    return (P + P.T) / 2


def lyapunov_residual(Abar, Q, P) -> float:
    return _rel(Abar.T @ P @ Abar - P + Q, Abar.T @ P @ Abar, P, Q)


def riccati_difference(A, B, Q, R, X_inf, rtol=1e-10, max_iter=2_000_000) -> int:
    """Iterate the Riccati difference equation backwards from X_N = Q until it reaches X_inf.

    X_{k} = Q + AᵀX_{k+1}A - AᵀX_{k+1}B(R + BᵀX_{k+1}B)⁻¹BᵀX_{k+1}A.
    Returns the number of steps to ‖X_k - X_inf‖ ≤ rtol ‖X_inf‖; raises if it does not converge.
    """
    X = Q.astype(float).copy()
    target = rtol * np.linalg.norm(X_inf)
    At, Bt = A.T, B.T
    for k in range(1, max_iter + 1):
        AX = At @ X
        G = AX @ B
        X = Q + AX @ A - G @ np.linalg.solve(R + Bt @ X @ B, G.T)
        if k % 64 == 0 and np.linalg.norm(X - X_inf) <= target:
            return k
    raise RuntimeError(f"Riccati difference equation did not converge in {max_iter} steps")


def gamma_max(A, B, K, L, upper=1e9) -> float:
    """Largest γ with A + B(K - γL) Schur on the interval [0, γ): the first crossing of ρ = 1.

    A geometric scan from 1e-6 to `upper` brackets the first γ with ρ ≥ 1, then bisection
    narrows it to 1e-12 relative. Returns inf when ρ < 1 all the way to `upper`.
    """
    def rho(g):
        return spectral_radius(A + B @ (K - g * L))

    if rho(0.0) >= 1:
        return 0.0
    grid = np.concatenate([[0.0], np.geomspace(1e-6, upper, 4000)])
    lo = 0.0
    for g in grid[1:]:
        if rho(g) >= 1:
            hi = g
            break
        lo = g
    else:
        return float("inf")
    while hi - lo > 1e-12 * hi:
        mid = (lo + hi) / 2
        if rho(mid) >= 1:
            hi = mid
        else:
            lo = mid
    return float(lo)


@dataclass(frozen=True)
class Theorem1:
    """Theorem 1 with spectral norms (docs/design.md erratum 9), for matched uncertainty C = B D, D = I.

    ΔV ≤ -(λmin(Q) - η₂ - δ₂)‖x‖², η₂ = λmax(BᵀPB)(γ‖L‖ + γ₁‖D‖)², δ₂ = γ₁²‖D‖²/(2γ).
    ``gamma1_max`` is the largest uncertainty bound γ₁ (‖v‖ ≤ γ₁‖x‖) for which the
    bracket stays positive; 0 when the theorem guarantees nothing at this γ.
    """

    lambda_min_Q: float
    lambda_max_BPB: float
    norm_L: float
    gamma1_max: float


def theorem1(Q, B, P, L, gamma) -> Theorem1:
    lq = float(np.linalg.eigvalsh(Q).min())
    b = float(np.linalg.eigvalsh(B.T @ P @ B).max())
    nL = float(np.linalg.norm(L, 2))
    g1 = 0.0
    if gamma > 0:
        # λmin(Q) - b(γ‖L‖ + γ₁)² - γ₁²/(2γ) > 0: quadratic a γ₁² + β γ₁ + c0 < 0 in γ₁.
        a = b + 1 / (2 * gamma)
        beta = 2 * b * gamma * nL
        c0 = b * (gamma * nL) ** 2 - lq
        if c0 < 0:
            g1 = float((-beta + np.sqrt(beta**2 - 4 * a * c0)) / (2 * a))
    return Theorem1(lq, b, nL, g1)
