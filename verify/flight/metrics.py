"""Metrics of one flight and their judgement against a scenario's thresholds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hexagen.verify.flight.loop import Trajectory

DIVERGENCE_ERROR_M = 50.0
DIVERGENCE_TILT_DEG = 90.0
OFFSET_WINDOW_S = 10.0
TOUCHDOWN_HEIGHT_M = 0.1
"""The truth plant has no ground: a descending scenario's vehicle touches down where it first comes
within this of z = 0, the touchdown speed its sink rate there."""
RECOVERY_BAND = 0.05
"""Fraction of the step size within which a step counts as recovered."""


@dataclass(frozen=True)
class Metrics:
    rms: tuple[float, float, float]  # m, x y z after settle
    max_abs: tuple[float, float, float]  # m
    rms_xy: float  # m, RMS of the horizontal error norm after settle
    max_tilt_deg: float  # whole flight
    rms_yaw_deg: float  # yaw error (wrapped) after settle
    mean_tilt_deg: float  # after settle: how much the tilt compensation 1/(cos φ cos θ) is in use
    saturated_fraction: float  # controller periods with any rotor at a thrust limit
    diverged: bool
    offset_z: float = 0.0  # m, mean altitude error over the last OFFSET_WINDOW_S of the flight
    overshoot: float = 0.0  # m, step trajectories: largest travel beyond the target along the step
    recovery_s: float = 0.0  # s, step trajectories: from the step until the error stays < RECOVERY_BAND
    mean_xy: tuple[float, float] = (0.0, 0.0)  # m, mean horizontal error after settle (a steady wind's offset)
    max_xy: float = 0.0  # m, largest horizontal error norm after settle
    touchdown_speed: float = math.nan  # m/s, sink rate where z first falls below TOUCHDOWN_HEIGHT_M; nan: never

    def as_row(self) -> dict:
        return {"rms_x": self.rms[0], "rms_y": self.rms[1], "rms_z": self.rms[2],
                "max_x": self.max_abs[0], "max_y": self.max_abs[1], "max_z": self.max_abs[2],
                "rms_xy": self.rms_xy, "tilt_deg": self.max_tilt_deg,
                "saturated": self.saturated_fraction, "diverged": self.diverged}


def tilt_deg(s: np.ndarray) -> np.ndarray:
    """Angle between body z and world z: acos(cos φ cos θ)."""
    return np.degrees(np.arccos(np.clip(np.cos(s[:, 6]) * np.cos(s[:, 7]), -1, 1)))


def step_response(traj: Trajectory, step, step_time: float) -> tuple[float, float]:
    """(overshoot m, recovery time s) of a position step: the error projected on the step
    direction, after the step."""
    step = np.asarray(step, dtype=float)
    size = math.sqrt(math.fsum(float(x) * float(x) for x in step))
    if size == 0:
        return 0.0, 0.0
    after = traj.t >= step_time
    d = (traj.s[:-1, 0:3] - traj.ref[:, 0:3])[after]
    u = step / size  # the projection as elementwise products in a fixed order: no BLAS kernel in a figure
    err = d[:, 0] * u[0] + d[:, 1] * u[1] + d[:, 2] * u[2]
    overshoot = max(float(np.max(err)), 0.0)
    outside = np.nonzero(np.abs(err) > RECOVERY_BAND * size)[0]
    t_after = traj.t[after]
    recovery = float(t_after[outside[-1]] - step_time + (t_after[1] - t_after[0])) if outside.size else 0.0
    return overshoot, recovery


def compute(traj: Trajectory, settle_time: float, step=(), step_time: float = 0.0) -> Metrics:
    pos = traj.s[:-1, 0:3]  # state at the start of each period, when ref[k] applies
    err = pos - traj.ref[:, 0:3]
    after = traj.t >= settle_time
    e = err[after] if after.any() else err[-1:]
    rms = np.sqrt(np.mean(e**2, axis=0))
    yaw_err = np.angle(np.exp(1j * (traj.s[:-1, 8] - traj.ref[:, 9])))[after] if after.any() else np.zeros(1)
    tilt = tilt_deg(traj.s)
    f = traj.rotor_thrust
    eps = 1e-6 * traj.thrust_max
    sat = np.any((f <= traj.thrust_min + eps) | (f >= traj.thrust_max - eps), axis=1)
    finite = np.all(np.isfinite(traj.s))
    diverged = (not traj.completed or not finite or np.nanmax(np.abs(err)) > DIVERGENCE_ERROR_M
                or np.nanmax(tilt) > DIVERGENCE_TILT_DEG)
    last = traj.t >= traj.t[-1] - OFFSET_WINDOW_S
    overshoot, recovery = step_response(traj, step, step_time) if len(step) else (0.0, 0.0)
    low = np.nonzero(traj.s[:, 2] < TOUCHDOWN_HEIGHT_M)[0]
    touchdown = float(-traj.s[low[0], 5]) if low.size else math.nan
    return Metrics(max_xy=float(np.max(np.hypot(e[:, 0], e[:, 1]))), touchdown_speed=touchdown,
                   offset_z=float(np.mean(err[last, 2])), overshoot=overshoot, recovery_s=recovery,
                   rms=tuple(float(v) for v in rms),
                   max_abs=tuple(float(v) for v in np.max(np.abs(e), axis=0)),
                   rms_xy=float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
                   max_tilt_deg=float(np.nanmax(tilt)),
                   rms_yaw_deg=float(np.degrees(np.sqrt(np.mean(yaw_err**2)))),
                   mean_tilt_deg=float(np.mean(tilt[:-1][after])) if after.any() else float(tilt[-1]),
                   saturated_fraction=float(np.mean(sat)),
                   diverged=bool(diverged),
                   mean_xy=(float(np.mean(e[:, 0])), float(np.mean(e[:, 1]))))


def offset_error(mean_xy, predicted_offset) -> tuple[float, float]:
    """(m) how far the mean horizontal error lies from the predicted offset, and the offset's size."""
    return (math.hypot(mean_xy[0] - predicted_offset[0], mean_xy[1] - predicted_offset[1]),
            math.hypot(predicted_offset[0], predicted_offset[1]))


def offset_failures(mean_xy, predicted_offset, tolerance: float) -> list[str]:
    """The wind_offset rule: the mean horizontal error (m, x y) within `tolerance` times the predicted
    offset's size of it (as a readable line, else nothing)."""
    if predicted_offset is None:
        return ["wind_offset: no predicted offset to judge against"]
    pred = np.asarray(predicted_offset, dtype=float)
    off, size = offset_error(mean_xy, pred)
    if off <= tolerance * size:
        return []
    return [f"mean offset ({mean_xy[0]:.3f}, {mean_xy[1]:.3f}) m is {off:.3f} m from the predicted "
            f"({pred[0]:.3f}, {pred[1]:.3f}) m > {tolerance:g} x {size:.3f} m"]


def judge(m: Metrics, thresholds: dict, report_only: bool, predicted_offset=None) -> list[str]:
    """Failures, as readable lines (empty: pass). Every scenario must stay bounded. `predicted_offset`
    (m, x y): what `wind_offset` compares the mean horizontal error with."""
    fails = []
    if m.diverged:
        fails.append("diverged")
    if m.max_tilt_deg >= 45.0:
        fails.append(f"tilt {m.max_tilt_deg:.1f} deg >= 45 deg (bounded)")
    if report_only:
        return fails
    if m.rms_xy >= thresholds["rms_xy"]:
        fails.append(f"rms_xy {m.rms_xy:.4f} m >= {thresholds['rms_xy']} m")
    if m.rms[2] >= thresholds["rms_z"]:
        fails.append(f"rms_z {m.rms[2]:.4f} m >= {thresholds['rms_z']} m")
    if m.max_tilt_deg >= thresholds["tilt_deg"]:
        fails.append(f"tilt {m.max_tilt_deg:.1f} deg >= {thresholds['tilt_deg']} deg")
    if "offset_z" in thresholds and abs(m.offset_z) >= thresholds["offset_z"]:
        fails.append(f"offset_z {1000 * m.offset_z:.2f} mm, |.| >= {1000 * thresholds['offset_z']:g} mm")
    if "min_mean_tilt_deg" in thresholds and m.mean_tilt_deg < thresholds["min_mean_tilt_deg"]:
        fails.append(f"mean tilt after settling {m.mean_tilt_deg:.1f} deg < {thresholds['min_mean_tilt_deg']} deg "
                     "(the scenario must keep the tilt compensation in use)")
    if "wind_offset" in thresholds:
        fails += offset_failures(m.mean_xy, predicted_offset, thresholds["wind_offset"])
    if "max_xy" in thresholds and not m.max_xy <= thresholds["max_xy"]:
        fails.append(f"largest horizontal error {m.max_xy:.3f} m > {thresholds['max_xy']} m")
    if "touchdown_speed" in thresholds and not m.touchdown_speed <= thresholds["touchdown_speed"]:
        fails.append("never came down to the ground" if math.isnan(m.touchdown_speed) else
                     f"touchdown at {m.touchdown_speed:.2f} m/s > {thresholds['touchdown_speed']} m/s")
    if "rms_yaw_deg" in thresholds and m.rms_yaw_deg >= thresholds["rms_yaw_deg"]:
        fails.append(f"rms yaw {m.rms_yaw_deg:.3f} deg >= {thresholds['rms_yaw_deg']} deg")
    return fails
