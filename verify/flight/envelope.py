"""The flight envelope flown: large setpoints through the generated shaper, judged against its limits.

A setpoint far outside the linear law's region (a 10 m step, a 5 m climb, a 3 m descent, a
15 m/s velocity setpoint) is flown by the generated C (controller, shaper, mixer) against the
compiled truth plant, from hover, with an envelope given as PX4's parameters would give it. Each
flight must stay within the tilt limit + 2 deg and the speed limits + 10 %, travel at no less
than 80 % of the binding speed limit, settle without overshooting the step by more than 20 % and
never take the controller's error path (the plant's stand-in for a failsafe). The same judge
flies the law without the shaper, as it was before the envelope, and refuses it: that is what a
user met (0.98 m/s against a 3 m/s limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hexagen.model.airframe import Airframe
from hexagen.model.truth_plant import PARAM_NAMES, default_params
from hexagen.verify.flight.plant import PLANT_DT

ENVELOPE_FIELDS = ("tilt_max_rad", "speed_xy_mps", "speed_up_mps", "speed_down_mps", "accel_xy_mps2",
                   "accel_up_mps2", "accel_down_mps2", "jerk_mps3", "thrust_min", "thrust_max")
"""hexa_envelope_t's fields, in its order."""
SHAPE_VELOCITY_XY = 0x1
"""HEXA_SHAPE_VELOCITY_XY (hexa_envelope.h)."""

TILT_MARGIN_DEG = 2.0
SPEED_MARGIN = 0.10
CRUISE_FRACTION = 0.8
OVERSHOOT_MAX = 0.20
CRUISE_WINDOW_S = 0.5
"""The issue's criteria: tilt <= limit + 2 deg, speed <= limit + 10 %, cruise >= 80 % of the binding
limit (the best 0.5 s average of the speed along that limit's axis), overshoot <= 20 % of the step.
Where a step is too short for its speed limit (a 5 m climb at 3 m/s with PX4's 4 m/s^3 jerk limit:
even a time-optimal profile peaks at 2.9 m/s), the binding limit is the fastest speed the envelope's
accelerations and jerk allow over that distance (`reachable_speed`)."""
SETTLE_FRACTION = 0.10
SETTLE_WINDOW_S = 1.0
"""It arrives: over the flight's last second the mean position is within 10 % of the step (plus
5 cm) of the setpoint (not asked by the issue, whose criterion is the overshoot; in PX4's SIH the
estimate's height wanders by about 0.1 m about a held point, so a single sample would judge EKF2)."""
HOVER_ALTITUDE = 10.0
"""m: every manoeuvre starts hovering here."""


@dataclass(frozen=True)
class Manoeuvre:
    name: str
    kind: str  # "position": a step of `vector` (m, ENU) at t = 1 s; "velocity": a velocity setpoint
    vector: tuple[float, float, float]  # m or m/s, world ENU
    duration: float  # s
    binding: str  # the speed limit that binds: "xy", "up" or "down"
    hold_s: float = 0.0  # velocity: how long it is held before a zero-velocity setpoint


MANOEUVRES = (
    Manoeuvre("10 m step", "position", (10.0, 0.0, 0.0), 16.0, "xy"),
    Manoeuvre("5 m climb", "position", (0.0, 0.0, 5.0), 10.0, "up"),
    Manoeuvre("3 m descent", "position", (0.0, 0.0, -3.0), 10.0, "down"),
    Manoeuvre("15 m/s velocity", "velocity", (15.0, 0.0, 0.0), 12.0, "xy", hold_s=7.0),
)
"""The issue's four: a 10 m horizontal step, a 5 m climb, a 3 m descent, a 15 m/s velocity setpoint."""
STEP_TIME = 1.0


def px4_envelope(af: Airframe, tilt_deg: float = 25.0, speed_xy: float = 3.0, **over) -> dict:
    """An envelope as a user sets PX4's parameters: MPC_TILTMAX_AIR 25 and MPC_XY_VEL_MAX 3 (the issue's
    case), every other limit the airframe's ([envelope], PX4's defaults)."""
    e = af.envelope
    env = {"tilt_max_rad": math.radians(tilt_deg), "speed_xy_mps": speed_xy, "speed_up_mps": e["speed_up"],
           "speed_down_mps": e["speed_down"], "accel_xy_mps2": e["accel_xy"], "accel_up_mps2": e["accel_up"],
           "accel_down_mps2": e["accel_down"], "jerk_mps3": e["jerk"], "thrust_min": e["thrust_min"],
           "thrust_max": e["thrust_max"]}
    env.update(over)
    return env


def setpoint(af: Airframe, m: Manoeuvre) -> tuple[np.ndarray, np.ndarray]:
    """(n, 11) setpoint and (n,) shaper mode of a manoeuvre at the controller rate."""
    n = round(m.duration / af.h)
    t = np.arange(n) * af.h
    ref = np.zeros((n, 11))
    ref[:, 2] = HOVER_ALTITUDE
    mode = np.zeros(n, dtype=np.uint32)
    after = t >= STEP_TIME
    if m.kind == "position":
        ref[after, 0:3] += np.array(m.vector)
    elif m.kind == "velocity":
        moving = after & (t < STEP_TIME + m.hold_s)
        ref[moving, 3:6] = np.array(m.vector)
        mode[after] = SHAPE_VELOCITY_XY
    else:
        raise ValueError(f"manoeuvre {m.name}: unknown kind {m.kind!r}")
    return ref, mode


@dataclass
class EnvelopeFlight:
    manoeuvre: Manoeuvre
    envelope: dict | None  # None: flown without the shaper (the law as it was)
    t: np.ndarray
    position: np.ndarray  # (n + 1, 3) plant, ENU
    velocity: np.ndarray
    tilt_deg: np.ndarray
    status: np.ndarray  # controller status per step
    completed: bool
    target: np.ndarray | None = None  # m, ENU: the setpoint of a position step (None: start + the step)
    allowance: dict | None = None  # m/s per axis ("xy", "z"): how far the speeds flown may be from the truth


def fly(af: Airframe, m: Manoeuvre, envelope: dict | None, generated=None) -> EnvelopeFlight:
    """One manoeuvre in still air on the truth plant (the airframe's rotor drag included), through
    the generated shaper with `envelope`, or without it (envelope None)."""
    from hexagen.verify.flight.fly import closed_loop

    loop = closed_loop(af, generated)
    p = default_params(af)
    ref, mode = setpoint(af, m)
    s0 = np.zeros(12)
    s0[2] = HOVER_ALTITUDE
    w0 = np.full(6, math.sqrt(p[PARAM_NAMES.index("mass")] * p[PARAM_NAMES.index("g")]
                              / (6 * p[PARAM_NAMES.index("k")])))
    wind = np.zeros((ref.shape[0] * round(af.h / PLANT_DT), 3))
    if envelope is None and m.kind == "velocity":  # the law alone has no velocity-only mode: the
        ref = ref.copy()  # setpoint's position runs with its velocity, as a user's client would send it
        ref[:, 0:3] += np.cumsum(ref[:, 3:6], axis=0) * af.h
    env = None if envelope is None else [envelope[k] for k in ENVELOPE_FIELDS]
    traj = loop.fly(p, s0, w0, ref, wind, envelope=env, shape_mode=None if envelope is None else mode)
    s = traj.s
    tilt = np.degrees(np.arccos(np.clip(np.cos(s[:, 6]) * np.cos(s[:, 7]), -1.0, 1.0)))
    return EnvelopeFlight(m, envelope, np.arange(s.shape[0]) * af.h, s[:, 0:3], s[:, 3:6], tilt,
                          traj.status[:, 0], traj.completed)


@dataclass(frozen=True)
class Criterion:
    name: str
    value: float
    limit: float
    unit: str
    at_most: bool = True  # value <= limit passes; False: value >= limit

    @property
    def passed(self) -> bool:
        return bool(self.value <= self.limit if self.at_most else self.value >= self.limit)

    def line(self) -> str:
        op = "<=" if self.at_most else ">="
        return f"{self.name} {self.value:.3g} {self.unit} {op} {self.limit:.3g}{'' if self.passed else '  FAIL'}"


def _cruise(speed: np.ndarray, h: float) -> float:
    """The best CRUISE_WINDOW_S average of a speed series."""
    w = max(1, round(CRUISE_WINDOW_S / h))
    if speed.size < w:
        return float(np.mean(speed)) if speed.size else 0.0
    c = np.convolve(speed, np.ones(w) / w, mode="valid")
    return float(c.max())


def shaper_limits(af: Airframe, env: dict) -> dict:
    """The accelerations the shaper may use (hexa_envelope.h, hexa_shaper_limits), from their formulas."""
    from hexagen.codegen.design import SHAPER_THRUST_SHARE, SHAPER_TILT_SHARE

    g, t_max = af.gravity, 6 * af.thrust_max / af.mass
    return {"xy": min(env["accel_xy_mps2"], g * math.tan(SHAPER_TILT_SHARE * env["tilt_max_rad"])),
            "up": min(env["accel_up_mps2"], SHAPER_THRUST_SHARE * (env["thrust_max"] * t_max
                                                                   * math.cos(env["tilt_max_rad"]) - g)),
            "down": min(env["accel_down_mps2"], SHAPER_THRUST_SHARE * (g - env["thrust_min"] * t_max)),
            "jerk": env["jerk_mps3"]}


def _s_curve_distance(v: float, a: float, j: float) -> float:
    """Distance a jerk-limited profile (jerk j, acceleration at most a) covers from rest to v (or from v
    to rest): time v/a + a/j when a is reached (v >= a^2/j), else 2 sqrt(v/j); the profile is
    symmetric in velocity, so the distance is v times half that time."""
    t = v / a + a / j if v >= a * a / j else 2.0 * math.sqrt(v / j)
    return v * t / 2.0


def reachable_speed(distance: float, a_start: float, a_stop: float, jerk: float) -> float:
    """The fastest speed any profile within the acceleration and jerk limits can reach and still stop
    within `distance` (bisection on the two S-curves' distance, which grows with the speed)."""
    lo, hi = 0.0, 100.0
    for _ in range(60):
        mid = (lo + hi) / 2
        if _s_curve_distance(mid, a_start, jerk) + _s_curve_distance(mid, a_stop, jerk) <= distance:
            lo = mid
        else:
            hi = mid
    return lo


def criteria(f: EnvelopeFlight, limits: dict, h: float, af: Airframe | None = None) -> list[Criterion]:
    """The issue's criteria for one flight against the envelope `limits` (the flown envelope; a flight
    without the shaper is judged against the envelope it should have kept). A flight with an
    `allowance` (flown on an estimate: PX4's SIH) has each speed limit widened and the cruise needed
    lowered by it, per axis; the project's plant flies the truth and has none."""
    m = f.manoeuvre
    v = f.velocity
    speed_xy = np.hypot(v[:, 0], v[:, 1])
    allow = {"xy": 0.0, "z": 0.0} if f.allowance is None else f.allowance
    out = [
        Criterion("tilt", float(f.tilt_deg.max()), math.degrees(limits["tilt_max_rad"]) + TILT_MARGIN_DEG, "deg"),
        Criterion("horizontal speed", float(speed_xy.max()),
                  limits["speed_xy_mps"] * (1 + SPEED_MARGIN) + allow["xy"], "m/s"),
        Criterion("climb rate", float(max(v[:, 2].max(), 0.0)),
                  limits["speed_up_mps"] * (1 + SPEED_MARGIN) + allow["z"], "m/s"),
        Criterion("descent rate", float(max(-v[:, 2].min(), 0.0)),
                  limits["speed_down_mps"] * (1 + SPEED_MARGIN) + allow["z"], "m/s"),
    ]
    along = {"xy": speed_xy, "up": np.maximum(v[:, 2], 0.0), "down": np.maximum(-v[:, 2], 0.0)}[m.binding]
    limit = {"xy": limits["speed_xy_mps"], "up": limits["speed_up_mps"], "down": limits["speed_down_mps"]}[m.binding]
    if m.kind == "position" and af is not None:  # a short step may be too short for the speed limit
        acc = shaper_limits(af, limits)
        start, stop = {"xy": ("xy", "xy"), "up": ("up", "down"), "down": ("down", "up")}[m.binding]
        limit = min(limit, reachable_speed(float(np.linalg.norm(m.vector)), acc[start], acc[stop], acc["jerk"]))
    needed = CRUISE_FRACTION * limit - allow["xy" if m.binding == "xy" else "z"]
    out.append(Criterion(f"cruise ({m.binding})", _cruise(along, h), needed, "m/s", at_most=False))
    if m.kind == "position":
        start = f.position[0]
        target = start + np.array(m.vector) if f.target is None else np.asarray(f.target, dtype=float)
        size = float(np.linalg.norm(target - start))
        unit = (target - start) / size
        progress = (f.position - start) @ unit
        out.append(Criterion("overshoot", float(max(progress.max() - size, 0.0) / size), OVERSHOOT_MAX, "of step"))
        tail = max(1, round(SETTLE_WINDOW_S / max(float(np.median(np.diff(f.t))), 1e-6))) if f.t.size > 1 else 1
        final = float(np.linalg.norm(f.position[-tail:].mean(axis=0) - target))
        out.append(Criterion("settled", final, SETTLE_FRACTION * size + 0.05, "m"))
    out.append(Criterion("error path", float(np.sum(f.status < 0)) + (0.0 if f.completed else 1.0), 0.0, "steps"))
    return out


def judge(f: EnvelopeFlight, limits: dict, af: Airframe) -> list[str]:
    """The failed criteria's lines (empty: the flight kept the envelope)."""
    return [c.line() for c in criteria(f, limits, af.h, af) if not c.passed]


def table(af: Airframe, envelope: dict, generated=None, with_law_alone: bool = True) -> tuple[str, bool]:
    """Every manoeuvre flown with the envelope (and, for comparison, without the shaper): a text table
    and whether every shaped flight passed."""
    lines = [f"{af.name}: envelope tilt {math.degrees(envelope['tilt_max_rad']):g} deg, speed xy "
             f"{envelope['speed_xy_mps']:g} up {envelope['speed_up_mps']:g} down {envelope['speed_down_mps']:g} m/s, "
             f"thrust [{envelope['thrust_min']:g}, {envelope['thrust_max']:g}]",
             "| manoeuvre | flown | max tilt (deg) | max speed xy / up / down (m/s) | cruise (m/s) / needed | "
             "overshoot | "
             "end error (m) | verdict |", "|---|---|---|---|---|---|---|---|"]
    ok = True
    for m in MANOEUVRES:
        for env in ([envelope, None] if with_law_alone else [envelope]):
            f = fly(af, m, env, generated)
            cs = {c.name.split(" (")[0]: c for c in criteria(f, envelope, af.h, af)}
            failed = [c for c in cs.values() if not c.passed]
            if env is not None:
                ok &= not failed
            over = cs.get("overshoot")
            end = cs.get("settled")
            lines.append(
                f"| {m.name} | {'shaped' if env is not None else 'law alone'} | {cs['tilt'].value:.1f} | "
                f"{cs['horizontal speed'].value:.2f} / {cs['climb rate'].value:.2f} / {cs['descent rate'].value:.2f} | "
                f"{cs['cruise'].value:.2f} / {cs['cruise'].limit:.2f} | "
                f"{'-' if over is None else f'{100 * over.value:.0f} %'} | "
                f"{'-' if end is None else f'{end.value:.2f}'} | "
                f"{'pass' if not failed else 'fails: ' + ', '.join(c.name for c in failed)} |")
    return "\n".join(lines), ok
