"""Dryden gusts: MIL-F-8785C low-altitude intensities, unit-variance forming filters, exact
sampling, reproducibility."""

import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from hexagen.verify.flight.wind import NOISE_PSD, dryden_low_altitude, forming_filter, sampled_filter, wind_series

pytestmark = pytest.mark.verify  # part of `hexagen verify`


def test_low_altitude_intensities():
    # h = 3 m = 9.84 ft is clamped to 10 ft; W20 = 5.9 m/s
    u, v, w = dryden_low_altitude(3.0, 5.9)
    assert w.sigma == pytest.approx(0.59)
    assert u.sigma == pytest.approx(0.59 / (0.177 + 0.00823) ** 0.4)
    assert u.length == pytest.approx(10 / (0.177 + 0.00823) ** 1.2 * 0.3048)
    assert w.length == pytest.approx(3.048)
    assert v.sigma == u.sigma and v.length == u.length


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_forming_filters_give_sigma_squared(axis):
    ax = dryden_low_altitude(50.0, 8.0)[axis]
    A, B, C = forming_filter(ax, 6.0)
    Pss = solve_continuous_lyapunov(A, -B @ B.T * NOISE_PSD)
    assert (C @ Pss @ C.T)[0, 0] == pytest.approx(ax.sigma**2, rel=1e-10)
    # the sampled filter keeps the stationary covariance exactly: P = Ad P Adᵀ + Qd
    Ad, L = sampled_filter(A, B, 1e-3)
    np.testing.assert_allclose(Ad @ Pss @ Ad.T + L @ L.T, Pss, rtol=1e-9, atol=1e-12)


def test_gust_statistics_and_reproducibility():
    n, dt = 400_000, 0.01
    w = wind_series(n, dt, 5.0, 90.0, 6.0, 20.0, seed=3)
    u, v, wz = dryden_low_altitude(20.0, 6.0)
    # mean toward north (90 deg); gust along it is u, across it (-east) is v
    # 4000 s / correlation time (L/V ~ 5 s) ~ 800 independent samples: 10 % on σ is > 4 std errors
    assert np.mean(w[:, 1]) == pytest.approx(5.0, abs=0.2)
    assert np.std(w[:, 1]) == pytest.approx(u.sigma, rel=0.1)
    assert np.std(w[:, 0]) == pytest.approx(v.sigma, rel=0.1)
    assert np.std(w[:, 2]) == pytest.approx(wz.sigma, rel=0.1)
    np.testing.assert_array_equal(w, wind_series(n, dt, 5.0, 90.0, 6.0, 20.0, seed=3))
    assert not np.array_equal(w, wind_series(n, dt, 5.0, 90.0, 6.0, 20.0, seed=4))


def test_still_air_is_exactly_mean():
    w = wind_series(100, 1e-3, 2.0, 0.0, 0.0, 3.0, seed=1)
    np.testing.assert_array_equal(w, np.tile([2.0, 0.0, 0.0], (100, 1)))
    assert math.isclose(w[0, 0], 2.0)


def test_filtered_gusts_equal_the_state_recursion():
    # the gust generator runs the sampled filter as transfer functions (lfilter); the state
    # recursion x+ = Ad x + ξ, y = C x written out here is the independent reference
    from hexagen.verify.flight.wind import _filter_output

    rng = np.random.default_rng(7)
    for axis in dryden_low_altitude(3.0, 5.9):
        A, B, C = forming_filter(axis, 5.9)
        Ad, L = sampled_filter(A, B, 1e-3)
        x0 = rng.standard_normal(A.shape[0])
        xi = rng.standard_normal((5000, A.shape[0])) @ L.T
        y, x = np.empty(5000), x0.copy()
        for k in range(5000):
            y[k] = (C @ x)[0]
            x = Ad @ x + xi[k]
        np.testing.assert_allclose(_filter_output(Ad, C, x0, xi), y, rtol=0, atol=1e-9 * np.max(np.abs(y)))
