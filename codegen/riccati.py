"""Offline solutions for one subsystem: DARE gain, Lyapunov P, Chen's robust term, γ range.

Sign convention (docs/design.md, conventions): u = K e, so K = -(R + BᵀXB)⁻¹ BᵀXA, the negative of scipy's
and python-control's gain.

Every number the design publishes is computed in extended precision and rounded once (`exact`,
docs/design.md "Reproducible numbers"): the same float64 on any CPU and BLAS kernel. LAPACK gives
the starting points (the DARE's solution for Newton's method, a bracket of γ_max).
`spectral_radius` and `riccati_difference` stay float64: diagnostics for the tests and the study.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from hexagen.codegen import exact


def spectral_radius(M: np.ndarray) -> float:
    """ρ(M) in float64 (LAPACK): a diagnostic; the design decides stability with `exact`."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


class NotStabilising(ValueError):
    """The DARE's solution leaves a closed-loop mode on (or outside) the unit circle: LAPACK
    returns the limit of a family of solutions, and Newton's method cannot converge to it."""

    def __init__(self, rho: float):
        super().__init__(f"spectral radius of A + BK = {rho:.12f}")
        self.rho = rho


def dlqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(K, X): X solves the DARE AᵀXA - X - AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q = 0; K = -(R + BᵀXB)⁻¹BᵀXA.

    scipy's QZ solution (LAPACK) starts Newton's method in extended precision (`exact.dlqr`),
    which returns the correctly rounded X and K.
    Raises `NotStabilising` when LAPACK's closed loop has a mode on the unit circle (a mode Q
    does not weigh) and Newton's method cannot converge from it.
    """
    X0 = solve_discrete_are(A, B, Q, R)
    X0 = (X0 + X0.T) / 2
    try:
        return exact.dlqr(A, B, Q, R, X0)
    except ValueError:
        K0 = -np.linalg.solve(R + B.T @ X0 @ B, B.T @ X0 @ A)
        rho = spectral_radius(A + B @ K0)
        if rho >= 1 - 1e-6:
            raise NotStabilising(rho) from None
        raise


def dare_residual(A, B, Q, R, X) -> float:
    """Relative Frobenius residual of the DARE at X (evaluated in extended precision)."""
    return exact.dare_residual(A, B, Q, R, X)


def lyapunov(Abar, Q) -> np.ndarray:
    """P solving Āᵀ P Ā - P + Q = 0 (paper eq 19 with docs/design.md erratum 4).

    Solved as one linear system in extended precision (`exact.lyapunov`), correctly rounded.
    """
    return exact.lyapunov(Abar, Q)


def lyapunov_residual(Abar, Q, P) -> float:
    """Relative Frobenius residual at P (evaluated in extended precision)."""
    return exact.lyapunov_residual(Abar, Q, P)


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

    A geometric scan from 1e-6 to `upper` (float64 ρ) brackets the first γ with ρ ≥ 1, then
    bisection with ρ ≥ 1 decided exactly (`exact.is_schur`) narrows it to 1e-12 relative. The scan
    only picks the bracket; a float64 ρ within round-off of 1 at a grid point is the one way a
    kernel could move it (the bracket's ends are re-checked exactly).
    Returns inf when ρ < 1 all the way to `upper`.
    """
    def rho(g):
        return spectral_radius(A + B @ (K - g * L))

    def unstable(g):  # decided exactly (rational arithmetic) for the float64 gain K - g L
        return not exact.is_schur(A, B, np.asarray(K) - g * np.asarray(L))

    if unstable(0.0):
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
    if not unstable(hi) or (lo > 0 and unstable(lo)):
        raise RuntimeError(f"gamma_max: the float64 bracket [{lo!r}, {hi!r}] does not hold in exact arithmetic")
    return exact.bisect_crossing(unstable, lo, hi, 1e-12)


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
    lq = exact.eigvalsh(Q)[0]
    b = exact.eigvalsh(exact.matmul(B.T, P, B))[-1]
    nL = exact.norm2(L)
    return Theorem1(lq, b, nL, admissible_uncertainty(lq, b, nL, gamma))


def admissible_uncertainty(lambda_min_Q: float, lambda_max_BPB: float, norm_L: float, gamma: float) -> float:
    """Theorem 1's γ₁max at `gamma` from its γ-free invariants (a `Theorem1`'s first three fields)."""
    lq, b, nL = lambda_min_Q, lambda_max_BPB, norm_L
    g1 = 0.0
    if gamma > 0:
        # λmin(Q) - b(γ‖L‖ + γ₁)² - γ₁²/(2γ) > 0: quadratic a γ₁² + β γ₁ + c0 < 0 in γ₁.
        a = b + 1 / (2 * gamma)
        beta = 2 * b * gamma * nL
        c0 = b * (gamma * nL) ** 2 - lq
        if c0 < 0:
            g1 = float((-beta + math.sqrt(beta**2 - 4 * a * c0)) / (2 * a))
    return g1


def guarantee_range(lambda_min_Q: float, lambda_max_BPB: float, norm_L: float) -> float:
    """The γ below which Theorem 1 guarantees a positive γ₁ (the constant term of
    `admissible_uncertainty`'s quadratic, λmax(BᵀPB)(γ‖L‖)² - λmin(Q), is negative); 0 for L = 0."""
    lq, b, nL = lambda_min_Q, lambda_max_BPB, norm_L
    return math.sqrt(lq / b) / nL if nL > 0 and b > 0 and lq > 0 else 0.0
