"""Wind: a mean wind plus Dryden gusts, MIL-F-8785C low-altitude form, seeded.

Low altitude (h < 1000 ft), with h in feet and W20 the wind speed at 20 ft:
σ_w = 0.1 W20,  σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4,
L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2  (ft);  h is clamped to [10, 1000] ft.
Forming filters (V the airspeed):
H_u(s) = σ_u √(2 L_u / (π V)) / (1 + (L_u/V) s)
H_v(s) = σ_v √(L_v / (π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²,  H_w likewise with L_w.
Driven by white noise of two-sided PSD π (rad/s convention) each has variance σ². The
filters are sampled exactly: x⁺ = e^{A dt} x + ξ, ξ ~ N(0, ∫₀^dt e^{Aτ} B S Bᵀ e^{Aᵀτ} dτ)
(Van Loan), so the sampled gusts have the continuous spectrum at any dt.
u is along the mean wind, v across it, w vertical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from scipy.signal import lfilter

from hexagen.codegen import exact

FT = 0.3048


@dataclass(frozen=True)
class DrydenAxis:
    sigma: float  # m/s
    length: float  # m
    order: int  # 1 (u) or 2 (v, w)


def dryden_low_altitude(altitude_m: float, w20: float) -> tuple[DrydenAxis, DrydenAxis, DrydenAxis]:
    """Intensities and scale lengths (u, v, w) of the MIL-F-8785C low-altitude model."""
    h = min(max(altitude_m / FT, 10.0), 1000.0)
    sw = 0.1 * w20
    su = sw / (0.177 + 0.000823 * h) ** 0.4
    Lu = h / (0.177 + 0.000823 * h) ** 1.2 * FT
    Lw = h * FT
    return DrydenAxis(su, Lu, 1), DrydenAxis(su, Lu, 2), DrydenAxis(sw, Lw, 2)


def forming_filter(axis: DrydenAxis, V: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space (A, B, C) of the forming filter of one axis."""
    T = axis.length / V
    if axis.order == 1:
        k = axis.sigma * math.sqrt(2 * axis.length / (math.pi * V))
        return np.array([[-1 / T]]), np.array([[1.0]]), np.array([[k / T]])
    # k (1 + √3 T s) / (1 + T s)^2 = k/T² (1 + √3 T s) / (s + 1/T)^2, controllable canonical form
    k = axis.sigma * math.sqrt(axis.length / (math.pi * V))
    A = np.array([[0.0, 1.0], [-1 / T**2, -2 / T]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[k / T**2, k * math.sqrt(3) / T]])
    return A, B, C


NOISE_PSD = math.pi
"""Two-sided PSD of the driving white noise for which the forming filters give variance σ²."""


def sampled_filter(A, B, dt: float):
    """(Ad, chol(Qd)) of the exactly sampled filter driven by white noise of PSD NOISE_PSD.

    Computed in extended precision and rounded once (`hexagen.codegen.exact`), like the design:
    the gusts, and every figure flown in them, are the same on any CPU and BLAS kernel."""
    n = A.shape[0]
    mp = exact.mp
    Am, Bm = exact.to_mp(A), exact.to_mp(B)
    M = mp.zeros(2 * n, 2 * n)
    for i in range(n):
        for j in range(n):
            M[i, j] = -Am[i, j] * dt
            M[n + i, n + j] = Am[j, i] * dt
    G = Bm * Bm.T * NOISE_PSD
    for i in range(n):
        for j in range(n):
            M[i, n + j] = G[i, j] * dt
    E = mp.expm(M)
    Ad = E[n:, n:].T
    Qd = Ad * E[:n, n:]
    Qd = (Qd + Qd.T) / 2
    return exact.to_np(Ad), exact.to_np(mp.cholesky(Qd))


def stationary_cholesky(A, B):
    """chol(P) of the filter's stationary covariance, A P + P Aᵀ + B Bᵀ NOISE_PSD = 0, solved in
    extended precision (`exact.continuous_lyapunov`)."""
    Bm = exact.to_mp(B)
    return exact.to_np(exact.mp.cholesky(exact.continuous_lyapunov(A, Bm * Bm.T * NOISE_PSD)))


def _transfer(Ad: np.ndarray, C: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of C (zI - Ad)⁻¹ e_i = C adj(zI - Ad) e_i / det(zI - Ad), coefficients from the
    highest power, in exact rational arithmetic (`exact.faddeev_leverrier`), then rounded: the
    same as scipy's ss2tf to round-off, without its eigenvalues."""
    c, adj = exact.faddeev_leverrier([[Fraction(float(x)) for x in row] for row in Ad])
    Cf = [Fraction(float(x)) for x in np.ravel(C)]
    num = [0.0] + [float(sum((Cf[r] * Mk[r][i] for r in range(len(Cf))), Fraction(0))) for Mk in adj]
    return np.array(num), np.array([float(x) for x in reversed(c)])  # num: no z^m term (no feedthrough)


def _filter_output(Ad: np.ndarray, C: np.ndarray, x0: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """y_k = C x_k of x_{k+1} = Ad x_k + xi_k from x_0 = x0, k = 0..n-1, as linear filters
    (scipy's lfilter, in C) rather than a Python loop: the input sequence (x0, xi_0, xi_1, ...)
    drives the zero-state system C (zI - Ad)⁻¹ column by column, whose output one step later
    is y_k."""
    m = Ad.shape[0]
    drive = np.vstack([x0, xi])
    y = np.zeros(drive.shape[0])
    for i in range(m):
        num, den = _transfer(Ad, C, i)
        y += lfilter(num, den, drive[:, i])
    return y[1:]


def _times(L: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Rows z @ Lᵀ as elementwise products summed in a fixed order (numpy's elementwise ops are
    correctly rounded everywhere; a BLAS product is not the same on every kernel)."""
    out = z[:, 0:1] * L[:, 0]
    for k in range(1, L.shape[1]):
        out = out + z[:, k:k + 1] * L[:, k]
    return out


def wind_series(n: int, dt: float, mean_speed: float, direction_deg: float, w20: float,
                altitude_m: float, seed: int) -> np.ndarray:
    """(n, 3) wind velocity in world ENU (m/s): mean toward `direction_deg` (counter-clockwise
    from east) plus Dryden gusts of intensity `w20`; reproducible for a given seed."""
    d = math.radians(direction_deg)
    along = np.array([math.cos(d), math.sin(d), 0.0])
    across = np.array([-math.sin(d), math.cos(d), 0.0])
    out = np.tile(mean_speed * along, (n, 1))
    if w20 <= 0:
        return out
    rng = np.random.default_rng(seed)
    V = max(mean_speed, 1.0)  # airspeed seen by a hovering vehicle, at least 1 m/s
    gust = np.zeros((n, 3))
    for j, axis in enumerate(dryden_low_altitude(altitude_m, w20)):
        A, B, C = forming_filter(axis, V)
        Ad, L = sampled_filter(A, B, dt)
        # start in the stationary distribution
        x = _times(stationary_cholesky(A, B), rng.standard_normal(A.shape[0])[None, :])[0]
        xi = _times(L, rng.standard_normal((n, A.shape[0])))
        gust[:, j] = _filter_output(Ad, C, x, xi)
    return out + gust[:, :1] * along + gust[:, 1:2] * across + gust[:, 2:3] * np.array([0, 0, 1.0])
