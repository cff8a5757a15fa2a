"""The flight metrics and the scenario judge on trajectories whose figures are known in closed form.

Every reference here comes from the construction of the trajectory, not from the metrics code: a
sampled sinusoid over whole periods has mean square A²/2; the tilt of a constant attitude is the
angle between body z and world z of scipy's rotation; a yaw error across ±π is the short way round.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hexagen.verify.flight import metrics as M
from hexagen.verify.flight.loop import Trajectory

H = 0.01
N = 6000  # 60 s
SETTLE = 20.0
PERIOD = 4.0  # s: the 40 s after settling hold exactly ten periods of 400 samples


def trajectory(ex=0.0, ey=0.0, ez=0.0, phi=0.0, theta=0.0, psi=0.0, ref_yaw=0.0, completed=True,
               thrust_min=0.5, thrust_max=8.0, rotor=None) -> Trajectory:
    """A flight at rest in the reference frame but for the given errors (functions of t or numbers)."""
    t = np.arange(N) * H
    tt = np.arange(N + 1) * H
    ref = np.zeros((N, 11))
    ref[:, 0:3] = [1.0, -2.0, 3.0]
    ref[:, 9] = ref_yaw

    def val(v, times):
        return v(times) if callable(v) else np.full(times.shape, float(v))

    s = np.zeros((N + 1, 12))
    s[:, 0:3] = [1.0, -2.0, 3.0]
    s[:, 0] += val(ex, tt)
    s[:, 1] += val(ey, tt)
    s[:, 2] += val(ez, tt)
    s[:, 6], s[:, 7], s[:, 8] = val(phi, tt), val(theta, tt), val(psi, tt)
    f = np.full((N, 6), 0.5 * (thrust_min + thrust_max)) if rotor is None else rotor
    z4, z6 = np.zeros((N, 4)), np.zeros((N, 6))
    return Trajectory(t=t, s=s, x=np.zeros((N, 12)), ref=ref, wrench=z4, rotor_thrust=f, command=z6,
                      virtual_input=z4, rotor_speed=z6, status=np.zeros((N, 2)), saturation=np.zeros(N),
                      integral=z4, completed=completed, thrust_min=thrust_min, thrust_max=thrust_max)


def test_rms_and_peaks_of_sinusoids():
    a, b, c = 0.3, 0.2, -0.05
    w = 2 * math.pi / PERIOD
    m = M.compute(trajectory(lambda t: a * np.sin(w * t), lambda t: b * np.cos(w * t), c), SETTLE)
    assert m.rms == pytest.approx((a / math.sqrt(2), b / math.sqrt(2), abs(c)), rel=1e-9)
    assert m.rms_xy == pytest.approx(math.sqrt((a * a + b * b) / 2), rel=1e-9)
    assert m.max_abs == pytest.approx((a, b, abs(c)), rel=1e-9)  # the peaks fall on samples
    assert m.offset_z == pytest.approx(c, rel=1e-12)
    assert not m.diverged and m.saturated_fraction == 0.0


def test_settling_window_excludes_the_start():
    """A large error before SETTLE only: nothing of it is in the RMS."""
    m = M.compute(trajectory(lambda t: np.where(t < SETTLE - 1e-9, 5.0, 0.01)), SETTLE)
    assert m.rms[0] == pytest.approx(0.01, rel=1e-9)


@pytest.mark.parametrize("phi, theta", [(0.3, 0.4), (-0.5, 0.1), (0.0, -0.7)])
def test_tilt_is_the_angle_between_body_and_world_z(phi, theta):
    m = M.compute(trajectory(phi=phi, theta=theta, psi=1.0), SETTLE)
    z_body = Rotation.from_euler("ZYX", [1.0, theta, phi]).apply([0.0, 0.0, 1.0])
    want = math.degrees(math.acos(z_body[2]))
    assert m.max_tilt_deg == pytest.approx(want, rel=1e-9)
    assert m.mean_tilt_deg == pytest.approx(want, rel=1e-9)


def test_yaw_error_goes_the_short_way_across_pi():
    m = M.compute(trajectory(psi=-math.pi + 0.01, ref_yaw=math.pi - 0.01), SETTLE)
    assert m.rms_yaw_deg == pytest.approx(math.degrees(0.02), rel=1e-6)


def test_saturated_fraction_counts_periods_with_a_rotor_at_a_limit():
    f = np.full((N, 6), 4.0)
    f[: N // 4, 2] = 8.0  # a quarter of the flight one rotor at its maximum
    f[N // 2: N // 2 + N // 10, 5] = 0.5  # a tenth at its minimum
    m = M.compute(trajectory(rotor=f), SETTLE)
    assert m.saturated_fraction == pytest.approx(0.25 + 0.1, abs=1e-12)


@pytest.mark.parametrize("case", ["error", "tilt", "nan", "incomplete"])
def test_divergence(case):
    traj = {"error": lambda: trajectory(ex=lambda t: np.where(t > 30, 60.0, 0.0)),
            "tilt": lambda: trajectory(phi=lambda t: np.where(t > 30, math.radians(95), 0.0)),
            "nan": lambda: trajectory(ey=lambda t: np.where(t > 30, np.nan, 0.0)),
            "incomplete": lambda: trajectory(completed=False)}[case]()
    assert M.compute(traj, SETTLE).diverged
    assert not M.compute(trajectory(ex=lambda t: np.where(t > 30, 40.0, 0.0)), SETTLE).diverged


def test_step_overshoot_and_recovery():
    """A 2 m step along -y at t = 10 s: the error along the step jumps to -2, closes linearly to +0.3
    at t = 15 s (the overshoot), then decays to 0 by t = 25 s; the band is 5 % of 2 m = 0.1 m."""
    step = (0.0, -2.0, 0.0)

    def err_along(t):
        e = np.zeros_like(t)
        a = (t >= 10) & (t < 15)
        e[a] = -2.0 + 2.3 * (t[a] - 10) / 5
        b = (t >= 15) & (t < 25)
        e[b] = 0.3 * (25 - t[b]) / 10
        return e

    # the error along the step direction u = (0, -1, 0) is -ey
    m = M.compute(trajectory(ey=lambda t: -err_along(t)), SETTLE, step=step, step_time=10.0)
    assert m.overshoot == pytest.approx(0.3, rel=1e-6)
    t_out = 25 - 10 * (M.RECOVERY_BAND * 2.0) / 0.3  # where 0.3 (25 - t) / 10 drops to 0.1 m
    assert m.recovery_s == pytest.approx(t_out - 10.0, abs=2 * H)


THRESHOLDS = {"rms_xy": 0.05, "rms_z": 0.01, "tilt_deg": 30.0, "offset_z": 0.002, "min_mean_tilt_deg": 5.0,
              "rms_yaw_deg": 1.0}
GOOD = M.Metrics(rms=(0.01, 0.01, 0.005), max_abs=(0.02, 0.02, 0.01), rms_xy=0.03, max_tilt_deg=20.0,
                 rms_yaw_deg=0.5, mean_tilt_deg=10.0, saturated_fraction=0.0, diverged=False, offset_z=0.001)


def test_judge_passes_inside_every_threshold():
    assert M.judge(GOOD, THRESHOLDS, report_only=False) == []


@pytest.mark.parametrize("field, value, word", [
    ("rms_xy", 0.05, "rms_xy"), ("rms", (0.01, 0.01, 0.0101), "rms_z"), ("max_tilt_deg", 30.0, "tilt"),
    ("offset_z", -0.002, "offset_z"), ("mean_tilt_deg", 4.99, "mean tilt"), ("rms_yaw_deg", 1.0, "rms yaw"),
    ("diverged", True, "diverged"), ("max_tilt_deg", 45.0, "bounded"),
])
def test_judge_fails_at_each_threshold(field, value, word):
    """At the threshold itself (or just beyond) the judge fails, with one line naming what."""
    from dataclasses import replace

    fails = M.judge(replace(GOOD, **{field: value}), THRESHOLDS, report_only=False)
    assert fails and any(word in f for f in fails), fails


def test_report_only_judges_boundedness_alone():
    from dataclasses import replace

    bad = replace(GOOD, rms_xy=3.0, rms=(2.0, 2.0, 1.0), offset_z=0.5)
    assert M.judge(bad, THRESHOLDS, report_only=True) == []
    assert M.judge(replace(bad, max_tilt_deg=50.0), THRESHOLDS, report_only=True)
    assert M.judge(replace(bad, diverged=True), THRESHOLDS, report_only=True) == ["diverged"]


def test_judge_wind_offset_against_the_prediction():
    """wind_offset: the mean horizontal error within the fraction of the predicted offset's size."""
    from dataclasses import replace

    th = {**THRESHOLDS, "rms_xy": 3.0, "wind_offset": 0.05}
    m = replace(GOOD, mean_xy=(2.0, 0.3))
    size = math.hypot(2.0, 0.3)
    assert M.judge(m, th, False, predicted_offset=(2.0 + 0.045 * size, 0.3)) == []
    assert M.judge(m, th, False, predicted_offset=(2.0, 0.3 - 0.045 * size)) == []
    for pred in ((2.0 + 0.06 * size, 0.3), (2.0, 0.3 + 0.06 * size), (-2.0, -0.3)):
        fails = M.judge(m, th, False, predicted_offset=pred)
        assert len(fails) == 1 and "predicted" in fails[0], (pred, fails)
    assert M.judge(m, th, False) == ["wind_offset: no predicted offset to judge against"]
