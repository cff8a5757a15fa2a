"""Metrics of one flight and their judgement against a scenario's thresholds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexagen.verify.loop import Trajectory

DIVERGENCE_ERROR_M = 50.0
DIVERGENCE_TILT_DEG = 90.0


@dataclass(frozen=True)
class Metrics:
    rms: tuple[float, float, float]  # m, x y z after settle
    max_abs: tuple[float, float, float]  # m
    rms_xy: float  # m, RMS of the horizontal error norm after settle
    max_tilt_deg: float  # whole flight
    saturated_fraction: float  # controller periods with any rotor at a thrust limit
    diverged: bool

    def as_row(self) -> dict:
        return {"rms_x": self.rms[0], "rms_y": self.rms[1], "rms_z": self.rms[2],
                "max_x": self.max_abs[0], "max_y": self.max_abs[1], "max_z": self.max_abs[2],
                "rms_xy": self.rms_xy, "tilt_deg": self.max_tilt_deg,
                "saturated": self.saturated_fraction, "diverged": self.diverged}


def tilt_deg(s: np.ndarray) -> np.ndarray:
    """Angle between body z and world z: acos(cos φ cos θ)."""
    return np.degrees(np.arccos(np.clip(np.cos(s[:, 6]) * np.cos(s[:, 7]), -1, 1)))


def compute(traj: Trajectory, settle_time: float) -> Metrics:
    pos = traj.s[:-1, 0:3]  # state at the start of each period, when ref[k] applies
    err = pos - traj.ref[:, 0:3]
    after = traj.t >= settle_time
    e = err[after] if after.any() else err[-1:]
    rms = np.sqrt(np.mean(e**2, axis=0))
    tilt = tilt_deg(traj.s)
    f = traj.rotor_thrust
    eps = 1e-6 * traj.thrust_max
    sat = np.any((f <= traj.thrust_min + eps) | (f >= traj.thrust_max - eps), axis=1)
    finite = np.all(np.isfinite(traj.s))
    diverged = (not traj.completed or not finite or np.nanmax(np.abs(err)) > DIVERGENCE_ERROR_M
                or np.nanmax(tilt) > DIVERGENCE_TILT_DEG)
    return Metrics(rms=tuple(float(v) for v in rms),
                   max_abs=tuple(float(v) for v in np.max(np.abs(e), axis=0)),
                   rms_xy=float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
                   max_tilt_deg=float(np.nanmax(tilt)), saturated_fraction=float(np.mean(sat)),
                   diverged=bool(diverged))


def judge(m: Metrics, thresholds: dict, report_only: bool) -> list[str]:
    """Failures, as readable lines (empty: pass). Every scenario must stay bounded."""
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
    return fails
