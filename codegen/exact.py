"""The design's linear algebra in extended precision, rounded once to float64.

Why (docs/design.md, "Reproducible numbers"): LAPACK and BLAS results differ in their last
digits between CPUs, BLAS kernels and thread counts (OpenBLAS picks its kernels at run time:
measured here, the DARE solution of one airframe moved by 1e-12 relative between the Haswell and
SkylakeX kernels). Every number hexagen publishes is therefore computed in mpmath at
`DIGITS` significant decimal digits (the noise covariance in fixed-point integers of more) from
float64 inputs and rounded to the nearest float64 once, at the end. Such a number is the
correctly rounded value of the exact answer, the same on any machine unless the exact value lies
within 10^-DIGITS (relative) of a float64 rounding tie.

LAPACK is still used, for the starting points: the DARE's stabilising solution from scipy is
the first iterate of Newton's method here, and a float64 scan brackets γ_max before the
extended-precision bisection. Neither start changes the result, only how fast it is reached.

Everything here takes and returns numpy float64 arrays (or Python floats); mpmath stays inside.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction

import mpmath
import numpy as np
from mpmath import libmp

DIGITS = 40
"""Working precision (decimal digits): 24 digits beyond float64's 16 absorb the conditioning of
the design's small systems (condition numbers up to 1e20 leave the float64 rounding exact)."""

NEWTON_STEPS = 30
"""Newton steps on the DARE before it is called not converged (quadratic from a float64 start:
3 to 5 are taken)."""

_ctx = mpmath.MPContext()
_ctx.dps = DIGITS
mp = _ctx
"""A private mpmath context: its precision is ours alone, whatever else sets mpmath.mp.dps."""


def f64(x) -> float:
    """The float64 nearest to an mpf (mpmath's own float() truncates)."""
    x = mp.mpf(x)
    return libmp.to_float(x._mpf_, rnd=libmp.round_nearest)


def to_mp(A) -> mpmath.matrix:
    """A float64 array (or an mpmath matrix, returned as it is) as an mpmath matrix, exactly."""
    if isinstance(A, mp.matrix):  # the private context's own matrix class
        return A
    A = np.atleast_2d(np.asarray(A, dtype=float))
    return mp.matrix(A.tolist())


def to_np(M: mpmath.matrix) -> np.ndarray:
    return np.array([[f64(M[i, j]) for j in range(M.cols)] for i in range(M.rows)], dtype=float)


def _norm(M: mpmath.matrix):
    return mp.sqrt(mp.fsum(x * x for x in M))


def _sym(M: mpmath.matrix) -> mpmath.matrix:
    return (M + M.T) / 2


def _lyap(Abar: mpmath.matrix, Q: mpmath.matrix) -> mpmath.matrix:
    """P with Āᵀ P Ā - P + Q = 0, as one linear system: (I - Āᵀ ⊗ Āᵀ) vec P = vec Q."""
    n = Abar.rows
    At = Abar.T
    K = mp.matrix(n * n, n * n)
    for i in range(n):
        for j in range(n):
            for k in range(n):
                for l in range(n):
                    # vec(Aᵀ P A)[i + n j] = Σ_{k,l} Aᵀ[i, k] P[k, l] A[l, j]
                    K[i + n * j, k + n * l] = -At[i, k] * At[j, l]
    for r in range(n * n):
        K[r, r] += 1
    return _solve_vec(K, Q)


def continuous_lyapunov(A, G) -> mpmath.matrix:
    """P with A P + P Aᵀ + G = 0, as one linear system: (I ⊗ A + A ⊗ I) vec P = -vec G."""
    A, G = to_mp(A), to_mp(G)
    n = A.rows
    K = mp.matrix(n * n, n * n)
    for i in range(n):
        for j in range(n):
            for k in range(n):  # vec(A P)[i + n j] = Σ_k A[i, k] P[k, j]; vec(P Aᵀ)[i + n j] = Σ_k P[i, k] A[j, k]
                K[i + n * j, k + n * j] += A[i, k]
                K[i + n * j, i + n * k] += A[j, k]
    return _solve_vec(K, -G)


def _solve_vec(K: mpmath.matrix, Q: mpmath.matrix) -> mpmath.matrix:
    """The symmetric n x n P with K vec P = vec Q (vec stacks the columns)."""
    n = Q.rows
    p = mp.lu_solve(K, mp.matrix([Q[i % n, i // n] for i in range(n * n)]))
    P = mp.matrix(n, n)
    for i in range(n * n):
        P[i % n, i // n] = p[i]
    return _sym(P)


FIX_BITS = 320
"""Fractional bits of `stationary_covariance`'s fixed-point integers (96 decimal digits absolute):
the covariance's entries of the shipped designs lie above 1e-20, which leaves them over 70 digits."""


def stationary_covariance(F, W, max_doublings: int = 80) -> np.ndarray:
    """Σ = F Σ Fᵀ + W (the stationary covariance of z⁺ = F z + w, cov w = W, F Schur), correctly
    rounded: Σ = Σₖ Fᵏ W Fᵏᵀ summed by doubling (Σ ← Σ + A Σ Aᵀ, A ← A², after j steps the first 2ʲ
    terms), until A is below 10^-DIGITS; a loop that is not Schur never gets there (refused once A
    passes 10^DIGITS, which no Schur loop's powers of these sizes approach).

    In fixed point: each entry a Python integer in units of 2^-FIX_BITS, products exact and rounded
    to the nearest unit once per product (A Σ Aᵀ is formed exactly, so Σ stays exactly symmetric),
    and the integer quotient rounded to float64 by Python's correctly rounded int division. The
    same digits as mpmath at DIGITS (checked on every shipped design and on random loops), 7 to 50
    times faster: `hexagen tune` asks it of hundreds of loops."""
    P = FIX_BITS

    def fixed(M) -> np.ndarray:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        if not np.all(np.isfinite(M)):
            raise ValueError("stationary_covariance: a non-finite entry")
        return np.array([[int(x * 2.0 ** P) for x in row] for row in M.tolist()], dtype=object)

    def rounded(M: np.ndarray, bits: int) -> np.ndarray:  # M / 2^bits to the nearest integer
        return (M + (1 << (bits - 1))) >> bits

    A, S = fixed(F), fixed(W)
    tol2 = ((1 << P) // 10 ** DIGITS) ** 2  # ||A||_F below 10^-DIGITS, squared, in units
    big2 = ((1 << P) * 10 ** DIGITS) ** 2  # ||A||_F above 10^DIGITS: F^(2^j) growing, F not Schur
    for _ in range(max_doublings):
        S = S + rounded(A @ S @ A.T, 2 * P)
        A = rounded(A @ A, P)
        norm2 = sum(int(x) * int(x) for x in A.flat)
        if norm2 < tol2:
            return np.array([[int(x) / (1 << P) for x in row] for row in S.tolist()], dtype=float)
        if norm2 > big2:  # (integers that double in length each step: refused before they do)
            break
    raise ValueError("stationary_covariance: F is not Schur stable (the doubling did not converge)")


def lyapunov(Abar, Q) -> np.ndarray:
    """P solving Āᵀ P Ā - P + Q = 0, correctly rounded."""
    return to_np(_lyap(to_mp(Abar), to_mp(Q)))


def dlqr(A, B, Q, R, X0) -> tuple[np.ndarray, np.ndarray]:
    """(K, X) of the DARE AᵀXA - X - AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q = 0, K = -(R + BᵀXB)⁻¹BᵀXA.

    Newton's method (Hewer 1971): from the gain of the float64 solution X0, solve the closed
    loop's Lyapunov equation (A + BK)ᵀ X (A + BK) - X + Q + KᵀRK = 0 for X, update K, repeat.
    Each K is stabilising and X decreases monotonically to the stabilising solution; from a
    float64 start the error squares each step. Raises ValueError when it does not converge.
    """
    A, B, Q, R = (to_mp(M) for M in (A, B, Q, R))
    X = _sym(to_mp(X0))
    tol = mp.mpf(10) ** (-(DIGITS - 6))
    for _ in range(NEWTON_STEPS):
        K = _gain(A, B, R, X)
        Ak = A + B * K
        Xn = _lyap(Ak, Q + K.T * R * K)
        done = _norm(Xn - X) <= tol * _norm(Xn)
        X = Xn
        if done:
            return to_np(_gain(A, B, R, X)), to_np(X)
    raise ValueError(f"Newton's method on the DARE did not converge in {NEWTON_STEPS} steps")


def _gain(A, B, R, X):
    """K = -(R + BᵀXB)⁻¹ BᵀXA (u = K e, docs/design.md conventions)."""
    return -mp.inverse(R + B.T * X * B) * (B.T * X * A)


def dare_residual(A, B, Q, R, X) -> float:
    """Relative Frobenius residual of the DARE at the float64 X, evaluated in extended precision:
    how far the published X is from the exact solution (its float64 rounding, ~1e-17)."""
    A, B, Q, R, X = (to_mp(M) for M in (A, B, Q, R, X))
    AXA = A.T * X * A
    G = A.T * X * B
    res = AXA - X - G * mp.inverse(R + B.T * X * B) * G.T + Q
    return f64(_norm(res) / (_norm(AXA) + _norm(X) + _norm(Q)))


def lyapunov_residual(Abar, Q, P) -> float:
    """Relative Frobenius residual of Āᵀ P Ā - P + Q at the float64 P, in extended precision."""
    Abar, Q, P = (to_mp(M) for M in (Abar, Q, P))
    APA = Abar.T * P * Abar
    return f64(_norm(APA - P + Q) / (_norm(APA) + _norm(P) + _norm(Q)))


def matmul(*Ms) -> np.ndarray:
    """The product of float64 (or mpmath) matrices, exact then rounded once."""
    out = to_mp(Ms[0])
    for M in Ms[1:]:
        out = out * to_mp(M)
    return to_np(out)


def closed_loop(A, B, G) -> mpmath.matrix:
    """A + B G in extended precision (G a 1 x n or m x n gain)."""
    return to_mp(A) + to_mp(B) * to_mp(G)


def spectrum(M) -> tuple[list[complex], float]:
    """(eigenvalues, spectral radius) of a float64 (or mpmath) matrix from one eigen-solve: each
    eigenvalue's parts correctly rounded, ordered by decreasing modulus, then increasing
    imaginary part (ties of a conjugate pair); the radius is the largest modulus, rounded once."""
    raw = mp.eig(to_mp(M), left=False, right=False)
    out = [complex(f64(mp.re(e)), f64(mp.im(e))) for e in map(_clean, raw)]
    return sorted(out, key=lambda e: (-abs(e), e.imag)), f64(max(abs(e) for e in raw))


def eigenvalues(M) -> list[complex]:
    return spectrum(M)[0]


def _clean(e):
    """An eigenvalue of a real matrix: the QR iteration leaves real ones an imaginary part of
    round-off at the working precision (~1e-41); that is taken as 0."""
    return mp.re(e) if abs(mp.im(e)) <= mp.mpf(10) ** (8 - DIGITS) * max(abs(e), 1) else e


def spectral_radius(M) -> float:
    return spectrum(M)[1]


def faddeev_leverrier(M: list[list[Fraction]]) -> tuple[list[Fraction], list[list[list[Fraction]]]]:
    """(c, [M₁ .. Mₙ]) in exact rational arithmetic: det(zI - M) = Σ cₖ zᵏ (c from z⁰ up to the
    leading 1) and adj(zI - M) = Σₖ Mₖ z^(n-k), by Mₖ = M Mₖ₋₁ + cₙ₋ₖ₊₁ I (M₀ = 0),
    cₙ₋ₖ = -tr(M Mₖ) / k."""
    n = len(M)
    c = [Fraction(0)] * n + [Fraction(1)]
    Mk = [[Fraction(0)] * n for _ in range(n)]
    mats = []
    for k in range(1, n + 1):
        Mk = [[sum((M[i][t] * Mk[t][j] for t in range(n)), Fraction(0)) + (c[n - k + 1] if i == j else 0)
               for j in range(n)] for i in range(n)]
        mats.append(Mk)
        trace = sum((M[i][t] * Mk[t][i] for i in range(n) for t in range(n)), Fraction(0))
        c[n - k] = -trace / k
    return c, mats


def charpoly(M: list[list[Fraction]]) -> list[Fraction]:
    """Characteristic polynomial det(zI - M), coefficients from z⁰ up to the leading 1, exactly."""
    return faddeev_leverrier(M)[0]


def schur_stable(poly: list[Fraction]) -> bool:
    """Every root of the real polynomial (coefficients from z⁰ up) strictly inside the unit disk,
    decided exactly by the Schur-Cohn recursion: with a₀ the constant and aₙ the leading
    coefficient, it holds iff |a₀| < |aₙ| and q(z) = (aₙ p(z) - a₀ z^n p(1/z)) / z, of degree n - 1,
    has the property too."""
    a = list(poly)
    while len(a) > 1:
        a0, an = a[0], a[-1]
        if not abs(a0) < abs(an):
            return False
        n = len(a) - 1
        a = [an * a[i] - a0 * a[n - i] for i in range(1, n + 1)]
    return True


def is_schur(A, B, G) -> bool:
    """ρ(A + B G) < 1 for float64 A, B, G, decided exactly: the matrix and its characteristic
    polynomial in rational arithmetic, then the Schur-Cohn test (no rounding anywhere)."""
    A, B, G = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (A, B, G))
    n, m = B.shape
    Af, Bf, Gf = ([[Fraction(float(x)) for x in row] for row in X] for X in (A, B, G))
    M = [[Af[i][j] + sum((Bf[i][k] * Gf[k][j] for k in range(m)), Fraction(0)) for j in range(n)]
         for i in range(n)]
    return schur_stable(charpoly(M))


def eigvalsh(M) -> list[float]:
    """Eigenvalues of a symmetric float64 matrix, ascending, correctly rounded."""
    ev = mp.eigsy(_sym(to_mp(M)), eigvals_only=True)
    return sorted(f64(e) for e in ev)


def norm2(M) -> float:
    """Spectral norm (largest singular value)."""
    return f64(max(mp.svd_r(to_mp(M), compute_uv=False)))


def pinv(M, rtol: float = 1e-12) -> np.ndarray:
    """Moore-Penrose pseudo-inverse V Σ⁺ Uᵀ by an extended-precision SVD; singular values below
    rtol times the largest are taken as zero (numpy's pinv default is 1e-15; a structural zero
    row, such as PX4's Fx, Fy of a multicopter, has none in extended precision either way)."""
    Mm = to_mp(M)
    U, S, V = mp.svd_r(Mm)
    smax = max(S)
    out = mp.matrix(Mm.cols, Mm.rows)
    for k in range(len(S)):
        if S[k] > rtol * smax:
            out += (V[k, :].T * U[:, k].T) / S[k]
    return to_np(out)


def expm(M) -> np.ndarray:
    """The matrix exponential, correctly rounded (mpmath's Taylor series with scaling and
    squaring at the working precision)."""
    return to_np(mp.expm(to_mp(M)))


def bisect_crossing(crossed: Callable[[float], bool], lo: float, hi: float, rtol: float) -> float:
    """The largest float64 `lo` found by bisection of [lo, hi] with crossed(lo) False and
    crossed(hi) True, narrowed until hi - lo <= rtol * hi (the midpoints are float64 sums)."""
    while hi - lo > rtol * hi:
        mid = (lo + hi) / 2
        if crossed(mid):
            hi = mid
        else:
            lo = mid
    return float(lo)


def dot(a, b) -> float:
    """Σ aᵢ bᵢ of two float64 vectors: products rounded in order, then summed exactly (fsum):
    the same float on every machine, whatever SIMD or BLAS kernel numpy would use."""
    return math.fsum(x * y for x, y in zip(a, b, strict=True))
