"""The wind hexagen's test modules put into PX4's SIH (verify/px4/sih_wind.py), checked on the host:
the gust generator SIH runs (its C++ compiled here) against MIL-F-8785C's spectra, the lean the drag
predicts against a force balance solved by hand, and the wind check's judge refusing each rule."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from conftest import require_tool

H = 0.004  # s: SIH's step (250 Hz)


@pytest.fixture(scope="module")
def exe(tmp_path_factory):
    """The patch's gusts and drag compiled on the host, once (`compile_gusts`)."""
    require_tool("g++", "apt-get install g++")
    from hexagen.verify.px4.sih_wind import compile_gusts

    return compile_gusts(tmp_path_factory.mktemp("gusts"))


@pytest.fixture(scope="module")
def gusts(exe):
    def run(w20: float, alt: float, v: float, seed: int, n: int) -> np.ndarray:
        out = subprocess.run([str(exe), str(w20), str(alt), str(v), str(seed), str(H), str(n)],
                             capture_output=True, text=True, check=True).stdout
        return np.array(out.split(), dtype=float).reshape(-1, 3)

    return run


@pytest.mark.parametrize(("w20", "alt", "v"), [(5.9, 3.0, 5.9), (2.0, 6.0, 12.0)])
def test_sih_gusts_have_the_dryden_variance_and_spectrum(gusts, w20, alt, v):
    """Two hours of SIH's gusts (its C++, exact sampling by closed forms) have, per axis, the σ of
    verify/flight/wind.py's MIL-F-8785C scales (within 5 %: the u axis's correlation time L/V is at
    most 4 s here, so two hours hold 900 of them and σ's sampling spread is under 1.7 %) and the
    spec's spectrum: the geometric mean of the Welch PSD over the spec's, 0.01-20 Hz, within 3 % of
    1 (Welch's own log bias is about 1 % at these averages)."""
    from scipy.signal import welch

    from hexagen.verify.flight.wind import dryden_low_altitude
    from hexagen.verify.px4.sih_wind import dryden_psd

    x = gusts(w20, alt, v, 7, int(7200 / H))
    for j, axis in enumerate(dryden_low_altitude(alt, w20)):
        assert x[:, j].std() == pytest.approx(axis.sigma, rel=0.05), (j, x[:, j].std(), axis.sigma)
        f, p = welch(x[:, j], fs=1 / H, nperseg=2 ** 16)
        sel = (f > 0.01) & (f < 20)
        ratio = float(np.exp(np.mean(np.log(p[sel] / dryden_psd(axis, max(v, 1.0), f[sel])))))
        assert ratio == pytest.approx(1.0, abs=0.03), (j, ratio)


def test_dryden_psd_integrates_to_the_variance():
    """The spectra as `dryden_psd` writes them (one-sided, per Hz) integrate to σ² (scipy's quad)."""
    from scipy.integrate import quad

    from hexagen.verify.flight.wind import dryden_low_altitude
    from hexagen.verify.px4.sih_wind import dryden_psd

    for axis in dryden_low_altitude(3.0, 5.9):
        total, _ = quad(lambda f, a=axis: float(dryden_psd(a, 5.9, np.array([f]))[0]), 0, np.inf, limit=200)
        assert total == pytest.approx(axis.sigma ** 2, rel=1e-6)


def test_sih_gusts_are_seeded_and_start_stationary(gusts):
    """The same seed gives the same gusts, another seed others; no gusts at W20 0; and the first
    steps are already at the stationary σ (over 400 seeds, the first sample's σ within 12 %)."""
    from hexagen.verify.flight.wind import dryden_low_altitude

    a, b, c = gusts(5.9, 3.0, 5.9, 3, 100), gusts(5.9, 3.0, 5.9, 3, 100), gusts(5.9, 3.0, 5.9, 4, 100)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert not np.any(gusts(0.0, 3.0, 5.9, 3, 50))
    first = np.array([gusts(5.9, 3.0, 5.9, s, 1)[0] for s in range(1, 401)])
    for j, axis in enumerate(dryden_low_altitude(3.0, 5.9)):
        assert first[:, j].std() == pytest.approx(axis.sigma, rel=0.12), j


def test_spectrum_range_is_four_spreads_of_the_check_window(gusts):
    """SPECTRUM_RANGE as its docstring argues it: over 40 seeds of the shortest window judged (60 s), the
    log-spectrum ratio averages 0.93-1.0 with a spread under 8 %, and the range lies at least 3.5
    spreads beyond the mean on each side (an honest boot fails one axis with well under 0.1 %)."""
    from hexagen.verify.px4.sih_wind import MIN_GUST_S, SPECTRUM_RANGE, gust_spectrum_ratios

    n = int(MIN_GUST_S / H)
    t = np.arange(n) * H
    r = []
    for seed in range(1, 41):
        g = gusts(5.9, 3.0, 5.9, seed, n)
        r.append(gust_spectrum_ratios(t, np.column_stack([5.9 + g[:, 0], g[:, 1], -g[:, 2]]), 5.9, 0.0, 5.9, 3.0))
    r = np.log(np.array(r))
    mean, sd = r.mean(axis=0), r.std(axis=0, ddof=1)
    assert np.all(np.exp(mean) > 0.93) and np.all(np.exp(mean) < 1.0) and np.all(sd < 0.08), (mean, sd)
    lo, hi = np.log(SPECTRUM_RANGE)
    assert np.all((mean - lo) / sd >= 3.5) and np.all((hi - mean) / sd >= 3.5), ((mean - lo) / sd, (hi - mean) / sd)


def _lean_by_hand(af, w: float) -> float:
    """The steady lean (rad) in a wind w along the heading, from the force balance in the vertical
    plane written out: pitch θ (nose up), body x = (cos θ, 0, -sin θ), z = (sin θ, 0, cos θ) in NED,
    the air-relative velocity (-w, 0, 0); drag (kx w² cos²θ, 0, kz w² sin²θ) in the body; the
    thrust eliminated between the two force equations, θ found by bisection (scipy's brentq)."""
    from scipy.optimize import brentq

    kx, _, kz = (0.5 * af.air_density * c for c in af.drag_area)
    m, g = af.mass, af.gravity

    def horizontal(th):
        c, s = math.cos(th), math.sin(th)
        thrust = (m * g - kx * w * w * c * c * s + kz * w * w * s * s * c) / c
        return -thrust * s + kx * w * w * c ** 3 + kz * w * w * s ** 3

    return brentq(horizontal, 0.0, 0.5, xtol=1e-14)


@pytest.mark.parametrize("name", ["s550-tuned", "typhoon-h480"])
def test_lean_prediction_is_the_force_balance(name):
    """`lean_prediction` (3D, scipy's fsolve on the rotated forces) equals the plane balance solved by
    hand, for the wind along the heading (north, or at 0.3 rad) and across it (x and y drag alike in
    these airframes), and grows with the wind as k w² / (m g) for small angles. (An oblique wind meets
    less drag: per body axis |u| u, whose sum is shorter than |u| u along the wind.)"""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.px4.sih_wind import lean_prediction

    af = load_airframe(name)
    for w in (2.0, 5.9, 12.0):
        hand = _lean_by_hand(af, w)
        assert lean_prediction(af, w, 0.0, 0.0) == pytest.approx(hand, rel=1e-7)
        assert lean_prediction(af, 0.0, w, 0.0) == pytest.approx(hand, rel=1e-7)  # across: roll
        assert lean_prediction(af, w * math.cos(0.3), w * math.sin(0.3), 0.3) == pytest.approx(hand, rel=1e-7)
    kx = 0.5 * af.air_density * af.drag_area[0]
    assert lean_prediction(af, 1.0, 0.0, 0.0) == pytest.approx(kx / (af.mass * af.gravity), rel=1e-3)


def _figures(**over):
    fig = {"lean_deg": 2.0, "lean_predicted_deg": 2.0, "direction_err_deg": 0.0, "logged_err": 0.0,
           "spectrum": (1.0, 1.0, 1.0), "gust_s": 60.0}
    fig.update(over)
    return fig


def test_the_wind_judge_refuses_each_rule_just_past_its_limit():
    from hexagen.verify.px4.sih_wind import (
        LEAN_DIRECTION_TOL_DEG,
        LEAN_TOL,
        LOGGED_TOL,
        MIN_GUST_S,
        SPECTRUM_RANGE,
        judge_wind,
    )

    lo, hi = SPECTRUM_RANGE
    inside = [_figures(lean_deg=2.0 * (1 + 0.99 * LEAN_TOL)), _figures(lean_deg=2.0 * (1 - 0.99 * LEAN_TOL)),
              _figures(direction_err_deg=0.99 * LEAN_DIRECTION_TOL_DEG), _figures(logged_err=0.99 * LOGGED_TOL),
              _figures(spectrum=(lo * 1.01, hi * 0.99, 1.0)), _figures(gust_s=MIN_GUST_S + 0.1)]
    past = [_figures(lean_deg=2.0 * (1 + 1.01 * LEAN_TOL)), _figures(lean_deg=2.0 * (1 - 1.01 * LEAN_TOL)),
            _figures(direction_err_deg=1.01 * LEAN_DIRECTION_TOL_DEG), _figures(logged_err=1.01 * LOGGED_TOL),
            _figures(spectrum=(1.0, lo * 0.99, 1.0)), _figures(spectrum=(1.0, 1.0, hi * 1.01)),
            _figures(spectrum=(math.nan, 1.0, 1.0)), _figures(lean_deg=math.nan), _figures(gust_s=MIN_GUST_S - 0.1)]
    for fig in inside:
        assert not judge_wind(fig), fig
    for fig in past:
        assert len(judge_wind(fig)) == 1, fig


def test_patch_is_idempotent_and_refuses_another_version_of_itself():
    """The wind patch applied twice is applied once; a SIH already holding another version of it
    (an earlier hexagen's) is refused with what to do, not flown as it is."""
    from hexagen.verify.px4.sih_wind import DRAG, FORCES_ANCHOR, PARAMS_ANCHOR, patch

    cpp = f"{FORCES_ANCHOR}{{\n{PARAMS_ANCHOR}}}\n\nvoid f()\n{{\n\tif (hexa) {{\n{DRAG}\t}}\n}}\n"
    once = patch(cpp)
    assert patch(once) == once and once.count("hexagen_air(dt, _v_E") == 1
    stale = once.replace("SIH_GUST_SEED\"), &hexagen_gust_seed", "SIH_GUST_SEED\"), &other")
    with pytest.raises(ValueError, match="another version"):
        patch(stale)


def _flight(controller, circle_xy, circle_z, estimate, failsafe=False):
    from hexagen.verify.px4.sitl import SIHResult

    return SIHResult(controller, False, 0.1, 0.1, circle_xy, circle_z, estimate, [0.0, 0.0, 0.0], 0.5,
                     [0.04, 0.02, 0.007], failsafe, 0.01, "x.ulg")


def test_the_wind_flights_judge_refuses_each_rule_just_past_its_limit():
    """The paper's case in SIH: hexagen's circle on the estimate just under / over ESTIMATE_RATIO x the
    stock's, on ground truth (root-sum-square of xy and z) just under / over TRUTH_RATIO x, a failsafe
    in either flight, a flight missing."""
    from hexagen.verify.px4.sih_wind import ESTIMATE_RATIO, TRUTH_RATIO, judge_wind_flights

    stock = _flight("stock", 0.3, 0.4, 0.2)  # ground truth: 0.5 m root-sum-square
    gt = 0.5 * TRUTH_RATIO

    def hexa(scale_gt=0.99, scale_est=0.99, failsafe=False):
        return _flight("hexagen", 0.6 * gt * scale_gt, 0.8 * gt * scale_gt, ESTIMATE_RATIO * 0.2 * scale_est, failsafe)

    assert not judge_wind_flights([stock, hexa()])
    for bad in ([stock, hexa(scale_gt=1.01)], [stock, hexa(scale_est=1.01)], [stock, hexa(failsafe=True)],
                [_flight("stock", 0.3, 0.4, 0.2, failsafe=True), hexa()]):
        assert len(judge_wind_flights(bad)) == 1, bad
    assert judge_wind_flights([stock])


def test_sih_drag_acts_on_the_velocity_relative_to_the_air(exe):
    """The drag SIH applies (the patch's hexagen_drag, compiled here) against numpy and scipy's
    rotations for random velocities, winds, attitudes and coefficients: the linear term on v - air
    and the quadratic body drag of Rᵀ (v - air), rotated back. A vehicle moving with the air feels none."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    rows, want = [], []
    for _ in range(200):
        v, air = rng.normal(0, 4, 3), rng.normal(0, 4, 3)
        R = Rotation.random(random_state=rng).as_matrix()
        kdv, k2 = rng.uniform(0, 1), rng.uniform(0, 0.1, 3)
        u = v - air
        ub = R.T @ u
        want.append(-kdv * u + R @ (-k2 * np.abs(ub) * ub))
        rows.append(" ".join(f"{x:.17g}" for x in [*v, *air, *R.ravel(), kdv, *k2]))
    rows.append(" ".join(f"{x:.17g}" for x in [1.0, 2.0, 3.0, 1.0, 2.0, 3.0, *np.eye(3).ravel(), 0.5, 0.1, 0.1, 0.1]))
    want.append(np.zeros(3))
    out = subprocess.run([str(exe), "drag"], input="\n".join(rows) + "\n", capture_output=True, text=True,
                         check=True).stdout
    got = np.array(out.split(), dtype=float).reshape(-1, 3)
    assert np.allclose(got, np.array(want), rtol=1e-12, atol=1e-12)


def test_lean_solution_carries_the_acceleration():
    """In still air a vehicle accelerating at a (horizontal) tilts by atan(a / g) toward a: the balance
    `wind_figures` judges the lean against includes the vehicle's own mean acceleration."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.px4.sih_wind import lean_solution

    af = load_airframe("s550-tuned")
    tilt, d = lean_solution(af, 0.0, 0.0, 0.4, accel=(0.05, -0.02, 0.0))
    assert tilt == pytest.approx(math.atan(math.hypot(0.05, 0.02) / af.gravity), rel=1e-9)
    assert d[:2] / np.linalg.norm(d[:2]) == pytest.approx(np.array([0.05, -0.02]) / math.hypot(0.05, 0.02))
