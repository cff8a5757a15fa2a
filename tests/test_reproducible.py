"""The same bytes from any CPU, BLAS kernel or thread count (docs/design.md, "Reproducible numbers").

LAPACK's float64 results move in their last digits with the BLAS kernel. Three checks:
- the design does not follow LAPACK's last digits: with scipy's DARE solution and the float64
  γ_max scan moved by far more than any kernel moves them, design.json is byte for byte the same;
- the generated C does not follow the design's last digits: every float64 of the Design moved by
  a few ulps, and by the kernel-to-kernel spread measured before the extended-precision design,
  renders the same C;
- the extended-precision routines (`hexagen.codegen.exact`) against independent float64 ones.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from conftest import AIRFRAME_NAMES
from hexagen.codegen import exact, riccati
from hexagen.codegen.design import Design, SubsystemDesign, build_design
from hexagen.codegen.render import render

KERNEL_SPREAD = 2e-12
"""The largest relative difference between design.json numbers computed with LAPACK on
different OpenBLAS kernels (Haswell, Zen, SkylakeX, Sandybridge, Prescott; P and L of s550),
measured before the design moved to extended precision."""


def _moved(x, how):
    """Every float in a (nested) Design value moved by `how`; ints, bools, strings, None kept."""
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return x
    if isinstance(x, float):
        return how(x) if x != 0.0 and math.isfinite(x) else x
    if isinstance(x, list):
        return [_moved(v, how) for v in x]
    if isinstance(x, dict):
        return {k: _moved(v, how) for k, v in x.items()}
    if isinstance(x, SubsystemDesign):
        return dataclasses.replace(x, **{f.name: _moved(getattr(x, f.name), how) for f in dataclasses.fields(x)})
    raise TypeError(type(x))


def moved_design(d: Design, how) -> Design:
    changes = {f.name: _moved(getattr(d, f.name), how) for f in dataclasses.fields(d)}
    return dataclasses.replace(d, **changes)


def ulps(k: int):
    def how(x: float) -> float:
        for _ in range(abs(k)):
            x = math.nextafter(x, math.copysign(math.inf, k))
        return x
    return how


def relative(r: float):
    return lambda x: x * (1 + r)


MOVES = {"+4 ulps": ulps(4), "-4 ulps": ulps(-4), "+spread": relative(KERNEL_SPREAD),
         "-spread": relative(-KERNEL_SPREAD)}


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_generated_c_does_not_follow_the_last_digits(designs, name):
    """What is written to the C is float32 (and comments of 6 digits): moving every float64 of
    the design by a few ulps, or by the kernel spread, must leave every C file unchanged."""
    d = designs[name]
    base = render(d)
    for what, how in MOVES.items():
        m = moved_design(d, how)
        assert m.subsystems[0].K != d.subsystems[0].K  # the move reached the gains
        files = render(m)
        for f in base:
            if f != "design.json":
                assert files[f] == base[f], f"{name}: {f} changes when the design moves by {what}"


@pytest.mark.parametrize("name", ["s550", "s550-integral", "typhoon-h480"])
def test_design_does_not_follow_lapack(airframes, designs, monkeypatch, name):
    """scipy's DARE solution and the float64 ρ of the γ_max scan moved by 1e-9 and 1e-10 relative (500x
    what kernels give): the published design, design.json byte for byte, is unchanged."""
    want = designs[name].to_json()  # built before the patch (the fixture builds on first use)
    real_dare, real_rho = riccati.solve_discrete_are, riccati.spectral_radius

    def dare(A, B, Q, R):
        X = real_dare(A, B, Q, R)
        n = X.shape[0]
        wobble = 1e-9 * np.cos(np.add.outer(np.arange(n), np.arange(n)))  # symmetric
        return X * (1 + wobble)

    monkeypatch.setattr(riccati, "solve_discrete_are", dare)
    monkeypatch.setattr(riccati, "spectral_radius", lambda M: real_rho(M) * (1 - 1e-10))
    assert build_design(airframes[name]).to_json() == want


def test_exact_matches_float64_lapack(designs):
    """Extended precision against LAPACK in float64 (independent algorithms: SVD, Padé expm,
    QZ, Hessenberg QR): agreement to float64's own accuracy on the designs' matrices."""
    d = designs["s550"]
    M = np.array(d.allocation)
    np.testing.assert_allclose(exact.pinv(M), np.linalg.pinv(M), rtol=1e-12, atol=1e-15)
    h = np.array(d.A_continuous) * 0.01
    np.testing.assert_allclose(exact.expm(h), scipy.linalg.expm(h), rtol=1e-13, atol=1e-16)
    for s in designs["s550-integral"].subsystems:
        A, B, K = np.array(s.A), np.array(s.B), np.array([s.K])
        Abar = A + B @ K
        ev = exact.eigenvalues(Abar)
        ref = sorted(np.linalg.eigvals(Abar), key=lambda e: (-abs(e), e.imag))
        np.testing.assert_allclose(ev, ref, rtol=0, atol=1e-12)
        assert exact.spectral_radius(Abar) == pytest.approx(float(np.max(np.abs(ref))), abs=1e-13)
        P = exact.lyapunov(Abar, np.array(s.Q))
        np.testing.assert_allclose(P, scipy.linalg.solve_discrete_lyapunov(Abar.T, np.array(s.Q)), rtol=1e-9)
        np.testing.assert_allclose(exact.eigvalsh(P), np.linalg.eigvalsh(P), rtol=1e-12)
        assert exact.norm2(np.array([s.L])) == pytest.approx(np.linalg.norm(s.L), rel=1e-15)


def test_exact_solutions_are_the_float64_nearest(designs):
    """The published X and P are the exact solutions rounded once: their residuals, evaluated
    in extended precision, are round-off of float64 (~1e-17), orders below LAPACK's (~1e-15),
    and the DARE's Newton iteration lands on the same bits from any nearby start."""
    for s in designs["s550-integral"].subsystems:
        assert s.dare_residual < 1e-16 and s.lyapunov_residual < 1e-16, s.name
        A, B, Q, R = (np.array(m) for m in (s.A, s.B, s.Q, s.R))
        X = np.array(s.X)
        for start in (X * (1 + 1e-7), X * (1 - 1e-7), scipy.linalg.solve_discrete_are(A, B, Q, R)):
            K, X2 = exact.dlqr(A, B, Q, R, start)
            assert np.array_equal(X2, X) and np.array_equal(K[0], np.array(s.K)), s.name


def test_schur_test_is_exact():
    """The exact Schur-Cohn decision against float64 eigenvalues on random matrices (away from
    the unit circle), and on matrices with a root exactly on it, which float64 cannot decide."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        n = int(rng.integers(1, 6))
        M = rng.normal(size=(n, n)) * rng.uniform(0.1, 0.9)
        rho = float(np.max(np.abs(np.linalg.eigvals(M))))
        if abs(rho - 1) > 1e-9:
            assert exact.is_schur(M, np.zeros((n, 1)), np.zeros((1, n))) == (rho < 1), M
    # companion matrices of (z - 1)(z - 0.5), (z + 1)(z - 0.25) and (z² + 1): a root on the circle
    for c1, c0 in ((-1.5, 0.5), (0.75, -0.25), (0.0, 1.0)):
        C = np.array([[0.0, 1.0], [-c0, -c1]])
        assert not exact.is_schur(C, np.zeros((2, 1)), np.zeros((1, 2)))
    C = np.array([[0.0, 1.0], [-0.5, 0.0]])
    assert exact.is_schur(C, np.zeros((2, 1)), np.zeros((1, 2)))
    poly = exact.charpoly([[exact.Fraction(2), exact.Fraction(1)], [exact.Fraction(0), exact.Fraction(3)]])
    assert poly == [6, -5, 1]  # (z - 2)(z - 3)


def _exact_stationary_covariance(F, W) -> list[list[exact.Fraction]]:
    """Σ = F Σ Fᵀ + W solved exactly: (I - F ⊗ F) vec Σ = vec W in rationals, by Gaussian elimination
    (another algorithm than the doubling, in another arithmetic)."""
    Fr = [[exact.Fraction(float(x)) for x in row] for row in F]
    n = len(Fr)
    N = n * n
    M = [[exact.Fraction(int(r == c)) - Fr[r // n][c // n] * Fr[r % n][c % n] for c in range(N)]
         + [exact.Fraction(float(W[r // n][r % n]))] for r in range(N)]
    for col in range(N):
        piv = next(r for r in range(col, N) if M[r][col] != 0)
        M[col], M[piv] = M[piv], M[col]
        for r in range(N):
            if r != col and M[r][col] != 0:
                f = M[r][col] / M[col][col]
                M[r] = [a - f * b for a, b in zip(M[r], M[col], strict=True)]
    return [[M[i * n + j][N] / M[i * n + j][i * n + j] for j in range(n)] for i in range(n)]


def test_stationary_covariance_is_the_exact_solution_rounded_once():
    """The noise covariance (exact.stationary_covariance, doubling in fixed point) is the float64
    nearest to the exact rational solution, bit for bit, on random Schur loops, slow ones (spectral
    radius 0.999, thousands of doublings' worth of terms) and badly scaled ones included; a loop
    that is not Schur is refused, and at once (its powers' integers would double in length each step)."""
    rng = np.random.default_rng(11)
    for k in range(12):
        n = int(rng.integers(1, 5))
        F = rng.normal(size=(n, n))
        F *= (0.999 if k % 3 == 0 else rng.uniform(0.3, 0.99)) / float(np.max(np.abs(np.linalg.eigvals(F))))
        G = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-9, 2)
        W = G @ G.T
        want = np.array([[float(x) for x in row] for row in _exact_stationary_covariance(F, W)])
        got = exact.stationary_covariance(F, W)
        assert np.array_equal(got, want), (k, np.max(np.abs(got - want) / np.abs(want)))
    for F in ([[1.0, 0.1], [0.0, 0.5]], [[1.5, 0.0], [0.3, 0.2]], [[0.0, 1.0], [-1.0, 2.1]]):  # rho 1, 1.5, 1.6
        with pytest.raises(ValueError, match="not Schur"):
            exact.stationary_covariance(np.array(F), np.eye(2))


KERNEL_FREE = ("codegen/design.py", "codegen/failure.py", "codegen/discretise.py", "codegen/px4.py",
               "verify/flight/wind.py", "verify/flight/metrics.py")
"""Modules whose results are committed (design.json) or flown into README figures (the gusts,
the step metrics): none may call BLAS or LAPACK, whose last digits follow the kernel. LAPACK
goes only through `exact` (extended precision) or the float64 diagnostics of riccati.py."""


@pytest.mark.parametrize("path", KERNEL_FREE)
def test_no_blas_in_what_is_published(path):
    import ast

    from conftest import ROOT

    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"line {node.lineno}: @")
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
              and node.value.attr == "linalg" and node.attr != "LinAlgError"):
            found.append(f"line {node.lineno}: linalg.{node.attr}")
        elif (isinstance(node, ast.Attribute) and node.attr in ("dot", "matmul", "inner", "tensordot")
              and not (isinstance(node.value, ast.Name) and node.value.id == "exact")):
            found.append(f"line {node.lineno}: .{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module in ("scipy.linalg", "numpy.linalg"):
            found.append(f"line {node.lineno}: from {node.module}")
    assert found == [], f"{path}: {found}"


def test_gusts_do_not_follow_the_kernel(monkeypatch):
    """The gusts' filter matrices are exact (rounded once): scipy's own expm and Lyapunov solver
    agree to round-off, and the series does not move when those LAPACK routines are moved."""
    from hexagen.verify.flight import wind

    A, B, _ = wind.forming_filter(wind.dryden_low_altitude(3.0, 6.0)[1], 5.9)
    Ad, _ = wind.sampled_filter(A, B, 1e-3)
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * 1e-3), rtol=1e-14)
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T * wind.NOISE_PSD)
    ref = np.linalg.cholesky(P)  # its off-diagonal is round-off (1e-16) of an exact 0
    np.testing.assert_allclose(wind.stationary_cholesky(A, B), ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
    before = wind.wind_series(5000, 1e-3, 5.9, 30.0, 6.0, 3.0, seed=2)
    monkeypatch.setattr(scipy.linalg, "expm", lambda M: None)
    monkeypatch.setattr(np.linalg, "cholesky", lambda M: None)
    np.testing.assert_array_equal(wind.wind_series(5000, 1e-3, 5.9, 30.0, 6.0, 3.0, seed=2), before)
