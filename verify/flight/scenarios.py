"""Scenarios as data (verify/flight/scenarios.toml): load, build the flight inputs, judge the metrics."""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hexagen import resource
from hexagen.model.airframe import NOISE_SLOTS, Airframe, load_airframe
from hexagen.model.truth_plant import PARAM_NAMES, default_params, truth_function
from hexagen.verify.flight.plant import PLANT_DT
from hexagen.verify.flight.wind import wind_series

SCENARIO_FILE = resource("verify", "flight", "scenarios.toml")
_KEYS = {"airframe", "description", "trajectory", "radius", "angular_rate", "altitude", "duration",
         "settle_time", "feedforward", "initial_attitude_deg", "wind_mean", "wind_direction_deg",
         "turbulence_w20", "noise_std", "delay", "seed", "report_only", "plant", "absolute",
         "thresholds", "directions_deg", "seeds", "step", "step_time", "variants", "judge", "rotor_drag",
         "heading", "climb_amplitude", "climb_rate", "yaw_amplitude", "yaw_frequency", "noise_model",
         "rotor_failure", "descent_time", "descent_rate"}
DETECT_WITHIN_S = 0.1
"""s from a rotor's loss to the generated loss detector naming it in the project's plant (tests/
test_scenarios.py holds rotor-loss-hover-unreported to it): no later than the reported scenarios'
report delay, so that a vehicle without ESC telemetry is no worse off than one whose failure
detector tells in 0.1 s."""
ROTOR_FAILURE_KEYS = {"channels", "time", "report_delay", "reported", "detect"}
"""rotor_failure: the output channels whose rotor is lost (one flight each), when (s), how long
after it the mixer is told (s), whether it is told at all (a vehicle without ESC telemetry), and
whether the mixer flies what the generated loss detector finds (detect, default false: the report
alone)."""
THRESHOLD_KEYS = {"rms_xy", "rms_z", "tilt_deg", "offset_z", "overshoot_ratio", "no_worse_than",
                  "rms_yaw_deg", "min_mean_tilt_deg", "wind_offset", "max_xy", "touchdown_speed"}
"""rms_xy, rms_z, tilt_deg always; wind_offset (a steady wind: the mean horizontal error after
settling within this fraction of `steady_wind_offset`'s prediction); offset_z (|mean z error| over the last 10 s),
overshoot_ratio (windup: overshoot with / without anti-windup), no_worse_than (an airframe
whose rms_xy in the same scenario this one must not exceed), max_xy (the largest horizontal
error after settling, m), touchdown_speed (descending scenarios: the sink rate where the vehicle
first comes within TOUCHDOWN_HEIGHT_M of the ground, m/s; never coming down fails) where a
scenario names them."""
JUDGES = ("every", "mean")
"""How a scenario flown several times (directions, seeds) is judged: every flight, or the mean."""


@dataclass(frozen=True)
class Scenario:
    name: str
    airframe: str
    description: str
    trajectory: str
    radius: float
    angular_rate: float
    altitude: float
    duration: float
    settle_time: float
    feedforward: bool
    initial_attitude_deg: list[float]
    wind_mean: float
    wind_direction_deg: float
    turbulence_w20: float
    noise_std: list[float]
    delay: int
    seed: int
    report_only: bool
    heading: str = "fixed"  # "fixed" (yaw 0) or "tangent" (yaw along the horizontal velocity)
    climb_amplitude: float = 0.0  # m: altitude reference altitude + A (1 - cos(climb_rate t))
    climb_rate: float = 0.0  # rad/s
    yaw_amplitude: float = 0.0  # rad, heading "sweep": yaw = A sin(yaw_frequency t)
    yaw_frequency: float = 0.0  # rad/s
    plant: dict = field(default_factory=dict)
    absolute: list[str] = field(default_factory=list)
    thresholds: dict = field(default_factory=dict)
    directions_deg: list[float] = field(default_factory=list)  # fly once per wind direction
    seeds: list[int] = field(default_factory=list)  # fly once per gust seed
    step: list[float] = field(default_factory=list)  # "step" trajectory: position step, m
    step_time: float = 0.0  # s
    variants: dict = field(default_factory=dict)  # airframe -> thresholds, flown as well
    judge: str = "every"
    rotor_drag: bool = False  # the airframe's rotor drag in the plant (the wind scenarios); else 0
    noise_model: str = "white"  # "airframe": the airframe's [noise] (Gauss-Markov); "white": noise_std
    rotor_failure: dict = field(default_factory=dict)  # ROTOR_FAILURE_KEYS; {}: all six rotors throughout
    descent_time: float = 0.0  # s: from then the altitude reference sinks at descent_rate to the ground
    descent_rate: float = 0.0  # m/s; 0: no descent

    def failed_channels(self) -> list[int | None]:
        """The lost rotor's output channel of each flight (None: no rotor lost)."""
        return list(self.rotor_failure.get("channels", [])) or [None]

    def failure_of(self, channel: int | None) -> tuple[int, float, float, bool] | None:
        """ClosedLoop.fly's rotor_failure for the flight losing `channel`: (channel, t_fail, t_report,
        detect); a failure never reported is told after the flight's end."""
        if channel is None:
            return None
        rf = self.rotor_failure
        t = float(rf["time"])
        told = t + float(rf.get("report_delay", 0.0)) if rf.get("reported", True) else math.inf
        return channel, t, told, bool(rf.get("detect", False))

    def airframes(self) -> list[str]:
        """The airframes this scenario is flown on: its own, then its variants'."""
        return [self.airframe, *self.variants]

    def thresholds_for(self, af: Airframe) -> dict:
        return self.variants.get(af.stem, self.thresholds)

    def report_only_for(self, af: Airframe) -> bool:
        """`report_only` is the scenario's own airframe's; a variant is always judged."""
        return self.report_only and af.stem not in self.variants

    def runs(self) -> list[tuple[float, int]]:
        """(wind direction, seed) of each flight."""
        dirs = self.directions_deg or [self.wind_direction_deg]
        seeds = self.seeds or [self.seed]
        return [(d, s) for d in dirs for s in seeds]


def load_scenarios(path: Path = SCENARIO_FILE) -> dict[str, Scenario]:
    data = tomllib.loads(path.read_text())
    defaults = data["defaults"]
    out = {}
    for name, over in data["scenario"].items():
        merged = {"absolute": [], **defaults, **over}
        unknown = set(merged) - _KEYS
        if unknown:
            raise ValueError(f"{path}: scenario.{name}: unknown keys {sorted(unknown)}")
        for k in merged.get("plant", {}):
            if k not in PARAM_NAMES:
                raise ValueError(f"{path}: scenario.{name}.plant.{k}: not a plant parameter {PARAM_NAMES}")
        for where, th in [("thresholds", merged["thresholds"]),
                          *((f"variants.{a}", t) for a, t in merged.get("variants", {}).items())]:
            if set(th) - THRESHOLD_KEYS or not {"rms_xy", "rms_z", "tilt_deg"} <= set(th):
                raise ValueError(f"{path}: scenario.{name}.{where}: needs rms_xy, rms_z, tilt_deg; "
                                 f"may have {sorted(THRESHOLD_KEYS)}")
        if merged.get("judge", "every") not in JUDGES:
            raise ValueError(f"{path}: scenario.{name}.judge: must be one of {JUDGES}")
        rf = merged.get("rotor_failure", {})
        if rf and (set(rf) - ROTOR_FAILURE_KEYS or not {"channels", "time"} <= set(rf)
                   or not all(isinstance(c, int) and 1 <= c <= 6 for c in rf["channels"])
                   or rf["time"] < 0 or rf.get("report_delay", 0.0) < 0
                   or not isinstance(rf.get("reported", True), bool) or not isinstance(rf.get("detect", False), bool)):
            raise ValueError(f"{path}: scenario.{name}.rotor_failure: needs channels (1..6) and time (s, >= 0); "
                             f"may have report_delay (s, >= 0), reported (bool) and detect (bool)")
        if merged.get("noise_model", "white") not in NOISE_MODELS:
            raise ValueError(f"{path}: scenario.{name}.noise_model: must be one of {NOISE_MODELS}")
        out[name] = Scenario(name=name, **merged)
    return out


def plant_params(af: Airframe, sc: Scenario) -> np.ndarray:
    """Design values, each scaled by scenario.plant[name] (or set, for names in `absolute`)."""
    p = default_params(af)
    if not sc.rotor_drag:
        p[PARAM_NAMES.index("K_d")] = 0.0
    for k, v in sc.plant.items():
        i = PARAM_NAMES.index(k)
        p[i] = v if k in sc.absolute else p[i] * v
    return p


def reference(sc: Scenario, h: float) -> np.ndarray:
    """(n, 11) reference at the controller rate: position, velocity, acceleration, yaw, yaw rate.

    circle: (r cos wt, r sin wt); figure8: (r sin wt, r/2 sin 2wt) (a lemniscate of Gerono);
    hover; step (a position step at step_time). Altitude: `altitude` + A (1 - cos(climb_rate t))
    (a climb and descent; with the circle, a helix up and down). Acceleration is filled only with `feedforward`. Heading
    "tangent": yaw = atan2(ẏ, ẋ) wrapped to [-π, π), yaw rate = (ẋ ÿ - ẏ ẍ) / (ẋ² + ẏ²);
    "sweep": yaw = yaw_amplitude sin(yaw_frequency t).
    """
    n = round(sc.duration / h)
    t = np.arange(n) * h
    ref = np.zeros((n, 11))
    r, w = sc.radius, sc.angular_rate
    if sc.trajectory == "circle":
        pos = [r * np.cos(w * t), r * np.sin(w * t)]
        vel = [-r * w * np.sin(w * t), r * w * np.cos(w * t)]
        acc = [-r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t)]
    elif sc.trajectory == "figure8":
        pos = [r * np.sin(w * t), r / 2 * np.sin(2 * w * t)]
        vel = [r * w * np.cos(w * t), r * w * np.cos(2 * w * t)]
        acc = [-r * w * w * np.sin(w * t), -2 * r * w * w * np.sin(2 * w * t)]
    elif sc.trajectory in ("hover", "step"):
        pos = vel = acc = [np.zeros(n), np.zeros(n)]
    else:
        raise ValueError(f"scenario {sc.name}: unknown trajectory {sc.trajectory!r}")
    A, wz = sc.climb_amplitude, sc.climb_rate
    ref[:, 0], ref[:, 1], ref[:, 2] = pos[0], pos[1], sc.altitude + A * (1 - np.cos(wz * t))
    ref[:, 3], ref[:, 4], ref[:, 5] = vel[0], vel[1], A * wz * np.sin(wz * t)
    if sc.feedforward:
        ref[:, 6], ref[:, 7], ref[:, 8] = acc[0], acc[1], A * wz * wz * np.cos(wz * t)
    if sc.trajectory == "step":
        ref[t >= sc.step_time, 0:3] += np.array(sc.step, dtype=float)
    if sc.descent_rate > 0:  # a landing: from descent_time the altitude sinks at descent_rate to the ground
        sinking = t >= sc.descent_time
        z = np.maximum(ref[sinking, 2] - sc.descent_rate * (t[sinking] - sc.descent_time), 0.0)
        ref[sinking, 2], ref[sinking, 5] = z, np.where(z > 0, -sc.descent_rate, 0.0)
        ref[sinking, 8] = 0.0
    if sc.heading == "tangent":
        ref[:, 9] = np.angle(np.exp(1j * np.arctan2(vel[1], vel[0])))
        ref[:, 10] = (vel[0] * acc[1] - vel[1] * acc[0]) / (vel[0] ** 2 + vel[1] ** 2)
    elif sc.heading == "sweep":
        Ay, wy = sc.yaw_amplitude, sc.yaw_frequency
        ref[:, 9], ref[:, 10] = Ay * np.sin(wy * t), Ay * wy * np.cos(wy * t)
    elif sc.heading != "fixed":
        raise ValueError(f"scenario {sc.name}: unknown heading {sc.heading!r}")
    return ref


def initial_state(af: Airframe, sc: Scenario, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plant state at t = 0 (the paper's x(0) = y(0) = 0, z(0) = altitude) and hover rotor speeds."""
    s0 = np.zeros(12)
    s0[2] = sc.altitude
    s0[6:9] = np.radians(sc.initial_attitude_deg)
    if sc.heading == "tangent":  # start on the reference heading
        s0[8] += reference(sc, 1.0)[0, 9] if sc.duration >= 1.0 else 0.0
    m, k, g = p[PARAM_NAMES.index("mass")], p[PARAM_NAMES.index("k")], p[PARAM_NAMES.index("g")]
    w0 = np.full(6, math.sqrt(m * g / (6 * k)))
    return s0, w0


def wind(sc: Scenario, n_ctrl: int, h: float, direction_deg: float | None = None,
         seed: int | None = None) -> np.ndarray:
    sub = round(h / PLANT_DT)
    return _wind(n_ctrl * sub, sc.wind_mean, sc.wind_direction_deg if direction_deg is None else direction_deg,
                 sc.turbulence_w20, sc.altitude, sc.seed if seed is None else seed)


@functools.cache
def airframe(name: str) -> Airframe:
    """The shipped airframe a scenario names (its own, a variant, a `no_worse_than`), read and
    validated once per process and passed on as a value from there."""
    return load_airframe(name)


@functools.lru_cache(maxsize=32)
def _wind(n: int, mean: float, direction: float, w20: float, altitude: float, seed: int) -> np.ndarray:
    """The same wind for every airframe that flies it (read-only: it is shared)."""
    w = wind_series(n, PLANT_DT, mean, direction, w20, altitude, seed)
    w.setflags(write=False)
    return w


NOISE_MODELS = ("white", "airframe")
"""The estimate's error: white of the scenario's noise_std (the Gauss-Markov model's τ = 0 case,
per state kind), or the airframe's [noise] table (first-order Gauss-Markov per state, EKF2's)."""


def gauss_markov_noise(noise_table: dict, n_ctrl: int, h: float, seed: int) -> np.ndarray:
    """(n_ctrl, 12) samples of the estimate's error, each state a first-order Gauss-Markov process
    ν_k+1 = a ν_k + σ √(1 - a²) w_k, a = exp(-h/τ) (white for τ = 0), started in its stationary
    distribution; the recursion written out (no filter routine: the same numbers on every machine).
    The table's horizontal axes are the heading frame's (forward, left); the noise is added to the
    world-frame state, the same at ψ = 0."""
    sigma = np.array([noise_table[f"{k}_std"][i] for k, i in NOISE_SLOTS])
    tau = np.array([noise_table[f"{k}_tau"][i] for k, i in NOISE_SLOTS])
    a = np.where(tau > 0, np.exp(-h / np.where(tau > 0, tau, 1.0)), 0.0)
    b = sigma * np.sqrt(1.0 - a * a)
    w = np.random.default_rng(seed).standard_normal((n_ctrl, 12))
    out = np.empty((n_ctrl, 12))
    out[0] = sigma * w[0]
    for k in range(1, n_ctrl):
        out[k] = a * out[k - 1] + b * w[k]
    return out


def noise(sc: Scenario, n_ctrl: int, af: Airframe | None = None) -> np.ndarray | None:
    """The estimate's error fed to the controller: the airframe's [noise] (noise_model "airframe")
    or white noise of the scenario's noise_std (position, velocity, angle, rate)."""
    if sc.noise_model == "airframe":
        if af is None or af.noise is None:
            raise ValueError(f"scenario {sc.name}: noise_model = \"airframe\" needs an airframe with a [noise] table")
        return gauss_markov_noise(af.noise, n_ctrl, af.h, sc.seed + 1000)
    if not any(sc.noise_std):
        return None
    pos, vel, ang, rate = sc.noise_std
    std = np.array([pos, vel, pos, vel, pos, vel, ang, rate, ang, rate, ang, rate])
    return np.random.default_rng(sc.seed + 1000).standard_normal((n_ctrl, 12)) * std


def steady_wind_offset(af: Airframe, sc: Scenario, direction_deg: float, design: dict | None = None) -> np.ndarray:
    """The horizontal position offset (m, world x, y) the law settles at in the scenario's steady mean
    wind, without integral action: the truth plant's trim at hover in that wind (level in yaw, the
    tilt (φ, θ) and thrust T at which its acceleration is zero, by scipy's fsolve) and the steady
    state of the x-θ and y-φ laws there: at rest u = 0 leaves only the position and angle errors,
    (K - γL)_x e_x + (K - γL)_θ θ = 0, and likewise for y and φ. The feedback linearisation's 1/cos
    tilt compensation makes that exact for the law at any tilt, not only near hover; what it leaves
    out is the circle's own tracking error (its mean over the settled part of a lap). `design`: the
    airframe's design.json as a dict (default: designed here)."""
    from dataclasses import asdict

    from scipy.optimize import fsolve

    from hexagen.codegen.design import build_design

    p = plant_params(af, sc)
    P = dict(zip(PARAM_NAMES, p, strict=True))
    truth = truth_function(af)
    d = math.radians(direction_deg)
    w = sc.wind_mean * np.array([math.cos(d), math.sin(d), 0.0])

    def acceleration(z):
        phi, theta, thrust = z
        s = np.zeros(12)
        s[6], s[7] = phi, theta
        omega = np.full(6, math.sqrt(max(thrust, 0.0) / (6 * P["k"])))
        return np.array(truth(s, omega, w, p)).ravel()[3:6]

    (phi, theta, _), _info, ok, msg = fsolve(acceleration, [0.0, 0.0, P["mass"] * P["g"]], xtol=1e-13,
                                             full_output=True)
    if ok != 1:
        raise RuntimeError(f"scenario {sc.name}: no hover trim in a {sc.wind_mean:g} m/s wind ({msg})")
    design = asdict(build_design(af)) if design is None else design
    G = {s["name"]: np.asarray(s["K"][:4]) - s["gamma"] * np.asarray(s["L"][:4])
         for s in design["subsystems"] if s["name"] in ("theta", "phi")}
    return np.array([-G["theta"][2] * theta / G["theta"][0], -G["phi"][2] * phi / G["phi"][0]])
