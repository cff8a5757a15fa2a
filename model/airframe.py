"""Airframe files: load a TOML description of a hexacopter build target and validate it.

Every rule broken is reported as one line ``FILE: FIELD: RULE`` through `AirframeError`;
nothing is silently defaulted or ignored (unknown keys are errors).
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexagen.model.vocabulary import DISCRETISATIONS, SUBSYSTEMS

FLOAT32_MAX = float(np.finfo(np.float32).max)
FLOAT32_TINY = float(np.finfo(np.float32).tiny)
FLOAT32_RULE = f"must be 0 or a normal float32 ({FLOAT32_TINY:.9g} <= |x| <= {FLOAT32_MAX:.9g}), as the C holds it"
"""The float32 rule. A normal float32 rounds any real number in its range with a relative error
of at most 2^-24 (half an ulp); beyond FLOAT32_MAX the C holds infinity, and below FLOAT32_TINY
only a subnormal, whose relative error grows to 100 % (1e-45 is held as 1.4e-45). So every
number of the file, and every number the design puts into the C, must be 0 or normal."""


def float32_ok(x: float) -> bool:
    """x is 0 or in the normal float32 range (so float32 holds it within 2^-24 relative)."""
    return x == 0 or FLOAT32_TINY <= abs(x) <= FLOAT32_MAX


class AirframeError(ValueError):
    """A user error in an airframe file: names the file, the field and the rule."""

    def __init__(self, path: str | Path, field: str, rule: str):
        self.path = str(path)
        self.field = field
        self.rule = rule
        super().__init__(f"{self.path}: {field}: {rule}")


@dataclass(frozen=True)
class Rotor:
    angle_deg: float  # counter-clockwise from the nose, seen from above
    spin: str  # "cw" or "ccw", seen from above
    channel: int  # output channel, 1-based (PX4 motor number)

    @property
    def spin_sign(self) -> int:
        """+1 for clockwise (reaction torque along +z), -1 for counter-clockwise."""
        return 1 if self.spin == "cw" else -1


@dataclass(frozen=True)
class Tuning:
    Q: np.ndarray
    R: np.ndarray
    gamma: float
    integral: float = 0.0  # weight of the integrated tracked output in the augmented Q; 0: off
    integral_limit: float = 0.0  # fraction in (0, 1] of the derived integrator limit; 0 when off


@dataclass(frozen=True)
class Airframe:
    path: str  # as given by the user (never absolutised, for reproducible output)
    name: str
    sha256: str
    description: str
    mass: float
    inertia: tuple[float, float, float]
    arm_length: float
    rotor_inertia: float
    gravity: float
    thrust_coefficient: float
    yaw_coefficient: float
    thrust_min: float
    thrust_max: float
    time_constant: float
    thrust_model_factor: float
    drag_area: tuple[float, float, float]
    air_density: float
    rotor_drag: float  # K_d: in-plane hub force -omega K_d v_perp per rotor (truth plant only)
    rotors: tuple[Rotor, ...]
    h: float
    discretisation: str
    max_tilt_deg: float
    tunings: dict[str, Tuning]
    position_error_limit: float = 0.0  # m, norm of the horizontal error the law sees; 0: off (the paper's law)
    noise: dict | None = None  # the estimate's noise, [noise]: NOISE_KEYS -> (x, y, z) or (roll, pitch, yaw)
    envelope: dict | None = None  # [envelope] with ENVELOPE_DEFAULTS filled in (None only when built by hand)

    @property
    def omega_max(self) -> float:
        return math.sqrt(self.thrust_max / self.thrust_coefficient)

    @property
    def stem(self) -> str:
        """The file's name without its suffix: how scenarios, tables and campaigns name it."""
        return Path(self.path).stem


_SCHEMA: dict[str, dict[str, str]] = {
    "airframe": {"name": "str", "description": "str"},
    "vehicle": {
        "mass": "pos",
        "inertia": "vec3pos",
        "arm_length": "pos",
        "rotor_inertia": "nonneg",
        "gravity": "pos",
    },
    "motor": {
        "thrust_coefficient": "pos",
        "yaw_coefficient": "pos",
        "thrust_min": "nonneg",
        "thrust_max": "pos",
        "time_constant": "nonneg",
        "thrust_model_factor": "unit",
    },
    "aerodynamics": {"drag_area": "vec3nonneg", "air_density": "nonneg", "rotor_drag": "nonneg"},
    "controller": {
        "h": "pos",
        "discretisation": "str",
        "max_tilt_deg": "pos",
        **{s.name: "table" for s in SUBSYSTEMS},
    },
}
_CONTROLLER_OPTIONAL = {"position_error_limit": "pos"}
"""Optional keys of [controller]: absent gives the paper's law."""
POSITION_ERROR_LIMIT_MAX_M = 1000.0
"""Largest position_error_limit accepted (its square stays far inside float32)."""
_TUNING_KEYS = {"Q", "R", "gamma"}
_INTEGRAL_KEYS = {"integral", "integral_limit"}
"""Optional in a tuning table: both present (integral action on) or both absent (the paper's law)."""
_ROTOR_KEYS = {"angle_deg", "spin", "channel"}


class _Checker:
    def __init__(self, path: str):
        self.path = path

    def fail(self, field: str, rule: str) -> AirframeError:
        return AirframeError(self.path, field, rule)

    def table(self, data: object, field: str, keys: set[str]) -> dict:
        if not isinstance(data, dict):
            raise self.fail(field, "must be a table")
        for key in sorted(set(data) - keys):
            raise self.fail(f"{field}.{key}" if field else key, "unknown key")
        for key in sorted(keys - set(data)):
            raise self.fail(f"{field}.{key}" if field else key, "missing required key")
        return data

    def number(self, value: object, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"must be a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(field, "must be finite")
        if not float32_ok(value):
            raise self.fail(field, f"{FLOAT32_RULE}, got {value:.9g}")
        return value

    def kind(self, value: object, field: str, kind: str):
        if kind == "str":
            if not isinstance(value, str):
                raise self.fail(field, f"must be a string, got {type(value).__name__}")
            return value
        if kind.startswith("vec3"):
            if not isinstance(value, list) or len(value) != 3:
                raise self.fail(field, "must be a list of 3 numbers")
            return tuple(self.kind(v, f"{field}[{i}]", kind[4:]) for i, v in enumerate(value))
        x = self.number(value, field)
        if kind == "pos" and not x > 0:
            raise self.fail(field, f"must be > 0, got {x:g}")
        if kind == "nonneg" and not x >= 0:
            raise self.fail(field, f"must be >= 0, got {x:g}")
        if kind == "unit" and not 0 <= x <= 1:
            raise self.fail(field, f"must be in [0, 1], got {x:g}")
        return x

    def weight(self, value: object, field: str, n: int) -> np.ndarray:
        """A weight matrix: a list of n numbers (the diagonal) or an n x n list of lists."""
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(field, f"must be a list of {n} numbers (diagonal) or {n}x{n} rows")
        if all(isinstance(row, list) for row in value):
            rows = []
            for i, row in enumerate(value):
                if len(row) != n:
                    raise self.fail(f"{field}[{i}]", f"must have {n} entries")
                rows.append([self.number(v, f"{field}[{i}][{j}]") for j, v in enumerate(row)])
            M = np.array(rows)
        else:
            M = np.diag([self.number(v, f"{field}[{i}]") for i, v in enumerate(value)])
        if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1.0, np.abs(M).max())):
            raise self.fail(field, "must be symmetric")
        lam_min = float(np.linalg.eigvalsh(M).min())
        if lam_min < -1e-12 * max(1.0, np.abs(M).max()):
            raise self.fail(field, f"must be positive semi-definite (smallest eigenvalue {lam_min:.3g})")
        return M


def shipped_airframes() -> dict[str, Path]:
    """The airframes shipped inside the package, by name (file stem)."""
    from hexagen import resource

    return {p.stem: p for p in sorted(resource("model", "airframes").glob("*.toml"))}


def resolve_airframe(spec: str | Path) -> Path:
    """An airframe file: `spec` itself when it names a file, else the shipped airframe of that
    name (``s550``), so the installed tool finds its own airframes from any folder."""
    path = Path(spec)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path
    shipped = shipped_airframes()
    return shipped.get(str(spec), path)


def _read_toml(path: Path) -> tuple[dict, bytes]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        names = ", ".join(shipped_airframes())
        raise AirframeError(path, "(file)", f"no such file (or shipped airframe: {names})") from None
    except IsADirectoryError:
        raise AirframeError(path, "(file)", "is a folder, not an airframe file") from None
    except OSError as exc:
        raise AirframeError(path, "(file)", f"cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(raw.decode("utf-8")), raw
    except UnicodeDecodeError:
        raise AirframeError(path, "(file)", "must be UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(path, "(syntax)", f"invalid TOML: {exc}") from None


def _rotors(ck: _Checker, rotors_raw: object) -> tuple[Rotor, ...]:
    if not isinstance(rotors_raw, list) or len(rotors_raw) != 6:
        raise ck.fail("rotor", "must be an array of exactly 6 [[rotor]] tables")
    rotors = []
    for i, r in enumerate(rotors_raw):
        f = f"rotor[{i + 1}]"
        ck.table(r, f, _ROTOR_KEYS)
        angle = ck.number(r["angle_deg"], f"{f}.angle_deg")
        if not -360.0 <= angle <= 360.0:
            raise ck.fail(f"{f}.angle_deg", f"must be in [-360, 360], got {angle:g}")
        spin = r["spin"]
        if spin not in ("cw", "ccw"):
            raise ck.fail(f"{f}.spin", f"must be \"cw\" or \"ccw\", got {spin!r}")
        ch = r["channel"]
        if isinstance(ch, bool) or not isinstance(ch, int) or not 1 <= ch <= 6:
            raise ck.fail(f"{f}.channel", f"must be an integer in 1..6, got {ch!r}")
        rotors.append(Rotor(angle, spin, ch))
    channels = [r.channel for r in rotors]
    if sorted(channels) != list(range(1, 7)):
        raise ck.fail("rotor.channel", f"must use each output channel 1..6 once, got {channels}")
    return tuple(rotors)


def _check_consistency(ck: _Checker, veh: dict, mot: dict, ctl: dict) -> None:
    """Rules that relate several fields."""
    weight = veh["mass"] * veh["gravity"]
    if mot["thrust_min"] >= mot["thrust_max"]:
        raise ck.fail("motor.thrust_min", "must be < motor.thrust_max")
    if 6 * mot["thrust_max"] <= weight:
        raise ck.fail("motor.thrust_max", "six rotors at full thrust cannot lift the vehicle (6 thrust_max <= m g)")
    if 6 * mot["thrust_min"] >= weight:
        raise ck.fail("motor.thrust_min",
                      "six rotors at minimum thrust already exceed the weight (6 thrust_min >= m g)")
    if ctl["discretisation"] not in DISCRETISATIONS:
        raise ck.fail("controller.discretisation",
                      f"must be one of {', '.join(map(repr, DISCRETISATIONS))}, got {ctl['discretisation']!r}")
    if not ctl["max_tilt_deg"] < 90:
        raise ck.fail("controller.max_tilt_deg", f"must be in (0, 90), got {ctl['max_tilt_deg']:g}")
    if ctl.get("position_error_limit", 0.0) > POSITION_ERROR_LIMIT_MAX_M:
        raise ck.fail("controller.position_error_limit",
                      f"must be <= {POSITION_ERROR_LIMIT_MAX_M:g} m (an error the law answers linearly), "
                      f"got {ctl['position_error_limit']:g}")
    if ctl["h"] > 1.0:
        raise ck.fail("controller.h", f"must be <= 1 s (a sample period), got {ctl['h']:g}")
    # What the C computes from them: ω_max² = f_max / k under the mixer's square root, the
    # six-rotor thrust range, the hover thrust m g and the tilt floor cos(max_tilt).
    derived = (
        ("motor.thrust_coefficient", "thrust_max / thrust_coefficient (omega_max^2, under the mixer's sqrt)",
         mot["thrust_max"] / mot["thrust_coefficient"]),
        ("motor.thrust_max", "6 thrust_max (total thrust limit)", 6 * mot["thrust_max"]),
        ("vehicle.mass", "mass * gravity (hover thrust)", weight),
        ("controller.max_tilt_deg", "cos(max_tilt_deg)", math.cos(math.radians(ctl["max_tilt_deg"]))),
    )
    for field, what, value in derived:
        if not float32_ok(value):
            raise ck.fail(field, f"{what} = {value:.9g}: {FLOAT32_RULE}")
    Ix, Iy, Iz = veh["inertia"]
    if Ix + Iy < Iz or Iy + Iz < Ix or Ix + Iz < Iy:
        raise ck.fail("vehicle.inertia", "principal moments must satisfy the triangle inequality (Ix + Iy >= Iz, ...)")


NOISE_KEYS = ("position_std", "position_tau", "velocity_std", "velocity_tau", "angle_std", "angle_tau",
              "rate_std", "rate_tau")
"""The optional [noise] table: the estimate's error per state as first-order Gauss-Markov processes,
standard deviation (m, m/s, rad, rad/s) and correlation time (s; 0: white), each a list over x, y, z
(position, velocity; world axes) or roll, pitch, yaw (angle, rate)."""


NOISE_SLOTS = (("position", 0), ("velocity", 0), ("position", 1), ("velocity", 1), ("position", 2),
               ("velocity", 2), ("angle", 1), ("rate", 1), ("angle", 0), ("rate", 0), ("angle", 2), ("rate", 2))
"""The [noise] entry (kind, axis index) of each of the paper's states x, vx, y, vy, z, vz, θ, θ̇, φ, φ̇,
ψ, ψ̇: x, y, z are the table's forward, left, up (the heading frame the x-θ and y-φ laws act in;
at ψ = 0 the world's x, y); θ is pitch, φ roll, ψ yaw (the table's roll, pitch, yaw are 0, 1, 2)."""


ENVELOPE_DEFAULTS = {
    "tilt_max_deg": 45.0,  # MPC_TILTMAX_AIR (capped at controller.max_tilt_deg)
    "speed_xy": 12.0,  # m/s, MPC_XY_VEL_MAX
    "speed_up": 3.0,  # m/s, MPC_Z_VEL_MAX_UP
    "speed_down": 1.5,  # m/s, MPC_Z_VEL_MAX_DN
    "accel_xy": 5.0,  # m/s^2, MPC_ACC_HOR_MAX
    "accel_up": 4.0,  # m/s^2, MPC_ACC_UP_MAX
    "accel_down": 3.0,  # m/s^2, MPC_ACC_DOWN_MAX
    "jerk": 4.0,  # m/s^3, MPC_JERK_AUTO
    "thrust_min": 0.12,  # MPC_THR_MIN, fraction of the six rotors' full thrust
    "thrust_max": 1.0,  # MPC_THR_MAX
    "bandwidth": 2.0,  # rad/s, the shaper's approach (hexagen's: at the position loops' closed-loop poles)
}
"""The optional [envelope] table and the value of each key it leaves out: PX4's defaults at main
02e73e3b (src/modules/mc_pos_control/multicopter_position_control_limits_params.c,
multicopter_autonomous_params.c, multicopter_position_control_params.c), the PX4 parameter the
module reads in its place named beside each. The tilt default is PX4's 45 deg capped at the
design's tilt compensation limit controller.max_tilt_deg."""
ENVELOPE_SPEED_CEILING_MPS = 20.0
"""Largest speed limit admitted: PX4's maximum of MPC_XY_VEL_MAX and MPC_Z_VEL_MAX_UP/DN (20 m/s in
multicopter_position_control_limits_params.c)."""
ENVELOPE_ACCEL_CEILING_MPS2 = 15.0
"""Largest acceleration limit admitted: PX4's maximum of MPC_ACC_HOR_MAX and MPC_ACC_UP/DOWN_MAX
(15 m/s^2)."""
ENVELOPE_JERK_RANGE = (1.0, 80.0)
"""m/s^3: PX4's range of MPC_JERK_AUTO (multicopter_autonomous_params.c)."""
ENVELOPE_SPEED_FLOOR_MPS = 0.1
ENVELOPE_ACCEL_FLOOR_MPS2 = 0.1
ENVELOPE_TILT_FLOOR_DEG = 5.0
"""Smallest limits admitted (PX4's own minima are larger: MPC_TILTMAX_AIR 20 deg, speeds 0.5 m/s):
below them the shaped reference would hardly move."""
ENVELOPE_BANDWIDTH_RANGE = (0.1, 20.0)
"""rad/s: the shaper's bandwidth between a reference that hardly moves and one faster than any loop."""


def envelope_rules(mass: float, gravity: float, thrust_min: float, thrust_max: float,
                   max_tilt_deg: float) -> dict[str, tuple[float, float]]:
    """The admitted range of each [envelope] value (the same the C's hexa_envelope_check applies to
    PX4's parameters): thrust_min from every rotor at its minimum to below hover (a collective at
    or above hover could not descend), thrust_max from above hover tilted at the tilt limit (less
    could not hold altitude there) to 1."""
    hover = mass * gravity / (6 * thrust_max)
    return {
        "tilt_max_deg": (ENVELOPE_TILT_FLOOR_DEG, max_tilt_deg),
        "speed_xy": (ENVELOPE_SPEED_FLOOR_MPS, ENVELOPE_SPEED_CEILING_MPS),
        "speed_up": (ENVELOPE_SPEED_FLOOR_MPS, ENVELOPE_SPEED_CEILING_MPS),
        "speed_down": (ENVELOPE_SPEED_FLOOR_MPS, ENVELOPE_SPEED_CEILING_MPS),
        "accel_xy": (ENVELOPE_ACCEL_FLOOR_MPS2, ENVELOPE_ACCEL_CEILING_MPS2),
        "accel_up": (ENVELOPE_ACCEL_FLOOR_MPS2, ENVELOPE_ACCEL_CEILING_MPS2),
        "accel_down": (ENVELOPE_ACCEL_FLOOR_MPS2, ENVELOPE_ACCEL_CEILING_MPS2),
        "jerk": ENVELOPE_JERK_RANGE,
        "thrust_min": (thrust_min / thrust_max, ENVELOPE_THRUST_MIN_CEILING * hover),
        "thrust_max": (min(1.0, hover / math.cos(math.radians(max_tilt_deg)) / ENVELOPE_THRUST_MIN_CEILING), 1.0),
        "bandwidth": ENVELOPE_BANDWIDTH_RANGE,
    }


ENVELOPE_THRUST_MIN_CEILING = 0.8
"""thrust_min at most 0.8 of the hover collective, thrust_max at least hover at the tilt limit over
0.8: a fifth of hover kept between the bound and what holding altitude needs."""


def _envelope(ck: _Checker, raw, veh: dict, mot: dict, ctl: dict) -> dict:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ck.fail("envelope", "must be a table")
    for key in sorted(set(raw) - set(ENVELOPE_DEFAULTS)):
        raise ck.fail(f"envelope.{key}", f"unknown key (known: {', '.join(ENVELOPE_DEFAULTS)})")
    rules = envelope_rules(veh["mass"], veh["gravity"], mot["thrust_min"], mot["thrust_max"], ctl["max_tilt_deg"])
    out = {}
    for key, default in ENVELOPE_DEFAULTS.items():
        if key not in raw:
            lo, hi = rules[key]
            out[key] = min(max(default, lo), hi)
            continue
        v = ck.number(raw[key], f"envelope.{key}")
        lo, hi = rules[key]
        if not lo <= v <= hi:
            raise ck.fail(f"envelope.{key}", f"must be in [{lo:.6g}, {hi:.6g}], got {v:g}")
        out[key] = v
    return out


def _noise(ck: _Checker, raw) -> dict | None:
    if raw is None:
        return None
    t = ck.table(raw, "noise", set(NOISE_KEYS))
    return {k: ck.kind(t[k], f"noise.{k}", "vec3nonneg") for k in NOISE_KEYS}


def _tunings(ck: _Checker, ctl: dict) -> dict[str, Tuning]:
    tunings = {}
    for sub in SUBSYSTEMS:
        name = sub.name
        f = f"controller.{name}"
        raw = ctl[name]
        has = _INTEGRAL_KEYS & set(raw) if isinstance(raw, dict) else set()
        if len(has) == 1:
            given = next(iter(has))
            raise ck.fail(f"{f}.{(_INTEGRAL_KEYS - has).pop()}",
                          f"missing required key (integral action needs both integral and integral_limit; "
                          f"{given} is given)")
        t = ck.table(raw, f, _TUNING_KEYS | has)
        Q = ck.weight(t["Q"], f"{f}.Q", sub.size)
        r = ck.number(t["R"], f"{f}.R")
        if not r > 0:
            raise ck.fail(f"{f}.R", f"must be > 0 (positive definite), got {r:g}")
        gamma = ck.number(t["gamma"], f"{f}.gamma")
        if gamma < 0:
            raise ck.fail(f"{f}.gamma", f"must be >= 0, got {gamma:g}")
        integral = limit = 0.0
        if has:
            integral = ck.number(t["integral"], f"{f}.integral")
            if not integral > 0:
                raise ck.fail(f"{f}.integral", f"must be > 0 (omit integral and integral_limit for no "
                                               f"integral action), got {integral:g}")
            limit = ck.number(t["integral_limit"], f"{f}.integral_limit")
            if not 0 < limit <= 1:
                raise ck.fail(f"{f}.integral_limit",
                              f"must be in (0, 1] (a fraction of the derived integrator limit), got {limit:g}")
        tunings[name] = Tuning(Q, np.array([[r]]), gamma, integral, limit)
    return tunings


def load_airframe(path: str | Path) -> Airframe:
    """Load and validate an airframe file.

    Checks types, ranges and finiteness of every field and rejects unknown keys. Rules that
    need the model (allocation rank, stabilisability, γ < γ_max) are checked by the later
    stages, which raise `AirframeError` naming the same file and field.
    """
    path = resolve_airframe(path)
    data, raw = _read_toml(path)
    ck = _Checker(str(path))
    ck.table(data, "", set(_SCHEMA) | {"rotor"} | ({"noise"} if "noise" in data else set())
             | ({"envelope"} if "envelope" in data else set()))
    sec = {}
    for name, fields in _SCHEMA.items():
        if name == "controller" and isinstance(data.get(name), dict):
            fields = {**fields, **{k: v for k, v in _CONTROLLER_OPTIONAL.items() if k in data[name]}}
        t = ck.table(data[name], name, set(fields))
        sec[name] = {k: (t[k] if kind == "table" else ck.kind(t[k], f"{name}.{k}", kind))
                     for k, kind in fields.items()}
    rotors = _rotors(ck, data["rotor"])
    veh, mot, aero, ctl = sec["vehicle"], sec["motor"], sec["aerodynamics"], sec["controller"]
    _check_consistency(ck, veh, mot, ctl)
    return Airframe(
        path=str(path), name=sec["airframe"]["name"], sha256=hashlib.sha256(raw).hexdigest(),
        description=sec["airframe"]["description"],
        mass=veh["mass"], inertia=veh["inertia"], arm_length=veh["arm_length"],
        rotor_inertia=veh["rotor_inertia"], gravity=veh["gravity"],
        thrust_coefficient=mot["thrust_coefficient"], yaw_coefficient=mot["yaw_coefficient"],
        thrust_min=mot["thrust_min"], thrust_max=mot["thrust_max"],
        time_constant=mot["time_constant"], thrust_model_factor=mot["thrust_model_factor"],
        drag_area=aero["drag_area"], air_density=aero["air_density"], rotor_drag=aero["rotor_drag"],
        rotors=rotors,
        h=ctl["h"], discretisation=ctl["discretisation"], max_tilt_deg=ctl["max_tilt_deg"],
        tunings=_tunings(ck, ctl),
        position_error_limit=ctl.get("position_error_limit", 0.0),
        noise=_noise(ck, data.get("noise")),
        envelope=_envelope(ck, data.get("envelope"), veh, mot, ctl),
    )
