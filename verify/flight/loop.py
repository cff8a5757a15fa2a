"""The compiled closed loop: generated controller + mixer + CasADi plant + C driver, via ctypes."""

from __future__ import annotations

import ctypes as C
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexagen import resource
from hexagen.model.airframe import Airframe
from hexagen.model.truth_plant import PARAM_NAMES
from hexagen.verify.build import CACHE, shared_library
from hexagen.verify.flight.plant import PLANT_DT, generate_plant_sources

DRIVER = resource("verify", "flight", "driver", "hexa_loop.c")
PERIOD_TOL = 1e-9
"""s; the controller period must be a whole number of plant steps to this tolerance."""


def _ptr(a: np.ndarray, ctype):
    return a.ctypes.data_as(C.POINTER(ctype))


@dataclass
class Trajectory:
    """One flight, sampled at the controller rate (k = 0..n-1; `s` has n + 1 rows)."""

    t: np.ndarray  # (n,) s
    s: np.ndarray  # (n + 1, 12) plant state [p, v, phi theta psi, p q r]
    x: np.ndarray  # (n, 12) paper state handed to the controller
    ref: np.ndarray  # (n, 11) position, velocity, acceleration, yaw, yaw rate: the reference the law flew
    wrench: np.ndarray  # (n, 4) thrust, torques
    rotor_thrust: np.ndarray  # (n, 6) mixer rotor thrusts, rotor order
    command: np.ndarray  # (n, 6) normalised commands, channel order
    virtual_input: np.ndarray  # (n, 4) u = (K - γL) e for z, ψ, θ, φ (the paper's controls)
    rotor_speed: np.ndarray  # (n, 6) plant rotor speeds at the end of each period
    status: np.ndarray  # (n, 2) controller, mixer status
    saturation: np.ndarray  # (n,) mixer flags
    integral: np.ndarray  # (n, 4) integral action after each step, z, ψ, θ, φ (0 without)
    completed: bool  # False when the plant state became non-finite
    thrust_min: float
    thrust_max: float
    setpoint: np.ndarray | None = None  # (n, 11) what was asked (the shaper's input); None: ref itself
    detected: np.ndarray | None = None  # (n,) the output channel the loss detector had found by each period; 0: none


def plant_source_dir(af: Airframe) -> Path:
    """Write the CasADi-generated plant (C and header) into a cache folder keyed by its text."""
    sources = generate_plant_sources(af)
    key = hashlib.sha256("".join(sources.values()).encode()).hexdigest()[:16]
    folder = CACHE / f"plant-{key}"
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        if not (folder / name).exists():
            tmp = folder / f".{name}.tmp"
            tmp.write_text(text)
            tmp.replace(folder / name)
    return folder


class ClosedLoop:
    """The exact C of `generated_dir` flying the truth plant of airframe `af`."""

    def __init__(self, af: Airframe, generated_dir: str | Path, anti_windup: bool = True):
        self.af = af
        gen = Path(generated_dir)
        plant = plant_source_dir(af)
        flags = ("-O2",) if anti_windup else ("-O2", "-DHEXA_ANTI_WINDUP=0")
        lib = shared_library([DRIVER, plant / "hexa_plant.c", gen / "hexa_controller.c",
                              gen / "hexa_envelope.c", gen / "hexa_mixer.c"], [gen, plant], "hexa_loop", flags)
        self.lib = C.CDLL(str(lib))
        d, f, i, u = C.POINTER(C.c_double), C.POINTER(C.c_float), C.POINTER(C.c_int), C.POINTER(C.c_uint32)
        self.lib.hexa_loop_run.argtypes = [C.c_int, C.c_int, d, d, d, f, d, f, C.c_int, f, i,
                                           C.c_double, C.c_double, d, f, f, f, f, f, d, i, u, f, f, u, f, i, u]
        self.lib.hexa_loop_run.restype = C.c_int
        self.lib.hexa_plant_step_once.argtypes = [d] * 7
        self.lib.hexa_plant_deriv_once.argtypes = [d] * 5
        self.lib.hexa_plant_run.argtypes = [C.c_int, d, d, d, d, d, d, d]

    # -- plant alone --------------------------------------------------------------------
    def plant_step(self, s, w_rotor, omega_cmd, wind, p):
        sn, wn = np.zeros(12), np.zeros(6)
        args = [np.ascontiguousarray(a, dtype=float) for a in (s, w_rotor, omega_cmd, wind, p)]
        assert self.lib.hexa_plant_step_once(*[_ptr(a, C.c_double) for a in args],
                                             _ptr(sn, C.c_double), _ptr(wn, C.c_double)) == 0
        return sn, wn

    def plant_deriv(self, s, omega, wind, p):
        out = np.zeros(12)
        args = [np.ascontiguousarray(a, dtype=float) for a in (s, omega, wind, p)]
        assert self.lib.hexa_plant_deriv_once(*[_ptr(a, C.c_double) for a in args], _ptr(out, C.c_double)) == 0
        return out

    def plant_run(self, n, p, s0, w0, omega_cmd, wind=None):
        wind = np.zeros((n, 3)) if wind is None else np.ascontiguousarray(wind, dtype=float)
        out_s, out_w = np.zeros((n, 12)), np.zeros((n, 6))
        args = [np.ascontiguousarray(a, dtype=float) for a in (p, s0, w0, omega_cmd)]
        assert self.lib.hexa_plant_run(n, *[_ptr(a, C.c_double) for a in args], _ptr(wind, C.c_double),
                                       _ptr(out_s, C.c_double), _ptr(out_w, C.c_double)) == 0
        return out_s, out_w

    # -- closed loop --------------------------------------------------------------------
    def fly(self, p: np.ndarray, s0: np.ndarray, w0: np.ndarray, ref: np.ndarray, wind: np.ndarray,
            noise: np.ndarray | None = None, delay: int = 0, gamma=None, envelope=None,
            shape_mode: np.ndarray | None = None,
            rotor_failure: tuple[int, float, float] | tuple[int, float, float, bool] | None = None) -> Trajectory:
        """`ref` as the setpoint; with `envelope` (the 10 values of hexa_envelope_t, in its order) through
        the generated shaper (per-period mode `shape_mode`) and the envelope's thrust bounds;
        Trajectory.ref is then the shaped reference the law flew, Trajectory.setpoint `ref`.
        `rotor_failure` (channel, t_fail, t_report[, detect]): the rotor on that output channel gives no
        thrust from t_fail (s) on, and the mixer is told from t_report on (hexa_mixer_step_lost); with
        detect, also what the generated loss detector finds, once it finds it. The detector runs in every
        flight: Trajectory.detected says what it found."""
        af = self.af
        n = ref.shape[0]
        sub = round(af.h / PLANT_DT)
        if abs(sub * PLANT_DT - af.h) > PERIOD_TOL:
            raise ValueError(f"controller period {af.h} s is not a multiple of the plant step {PLANT_DT} s")
        assert wind.shape == (n * sub, 3)
        ref32 = np.ascontiguousarray(ref, dtype=np.float32)
        noise32 = None if noise is None else np.ascontiguousarray(noise, dtype=np.float32)
        gamma32 = None if gamma is None else np.ascontiguousarray(gamma, dtype=np.float32)
        env32 = None if envelope is None else np.ascontiguousarray(envelope, dtype=np.float32)
        if env32 is not None and env32.shape != (10,):
            raise ValueError(f"envelope: 10 values (hexa_envelope_t), got shape {env32.shape}")
        mode = None if shape_mode is None else np.ascontiguousarray(shape_mode, dtype=np.uint32)
        failure = None
        if rotor_failure is not None:
            ch, t_fail, t_report, *detect = rotor_failure
            at = [min(math.ceil(t / af.h - 1e-9), n) if math.isfinite(t) else n  # past the end: never
                  for t in (t_fail, t_report)]
            failure = np.array([int(ch), *at, int(bool(detect and detect[0]))], dtype=np.int32)
        shaped = np.zeros((n, 11), np.float32)
        out = dict(s=np.zeros((n + 1, 12)), x=np.zeros((n, 12), np.float32),
                   wrench=np.zeros((n, 4), np.float32), rotor_thrust=np.zeros((n, 6), np.float32),
                   command=np.zeros((n, 6), np.float32), virtual_input=np.zeros((n, 4), np.float32),
                   rotor_speed=np.zeros((n, 6)),
                   status=np.zeros((n, 2), np.int32), saturation=np.zeros(n, np.uint32),
                   integral=np.zeros((n, 4), np.float32), detected=np.zeros(n, np.uint32))
        channels = np.array([r.channel for r in af.rotors], dtype=np.int32)
        p = np.ascontiguousarray(p, dtype=float)
        # The ESC maps a command to a rotor speed; full command is the motor's top speed, a
        # property of the motor (the plant's omega_max), not of the propeller's k.
        omega_max = float(p[PARAM_NAMES.index("omega_max")])
        done = self.lib.hexa_loop_run(
            n, sub, _ptr(p, C.c_double), _ptr(np.ascontiguousarray(s0, float), C.c_double),
            _ptr(np.ascontiguousarray(w0, float), C.c_double), _ptr(ref32, C.c_float),
            _ptr(np.ascontiguousarray(wind, float), C.c_double),
            None if noise32 is None else _ptr(noise32, C.c_float), int(delay),
            None if gamma32 is None else _ptr(gamma32, C.c_float), _ptr(channels, C.c_int),
            float(af.thrust_model_factor), omega_max,
            _ptr(out["s"], C.c_double), _ptr(out["x"], C.c_float), _ptr(out["wrench"], C.c_float),
            _ptr(out["rotor_thrust"], C.c_float), _ptr(out["command"], C.c_float),
            _ptr(out["virtual_input"], C.c_float),
            _ptr(out["rotor_speed"], C.c_double), _ptr(out["status"], C.c_int),
            _ptr(out["saturation"], C.c_uint32), _ptr(out["integral"], C.c_float),
            None if env32 is None else _ptr(env32, C.c_float), None if mode is None else _ptr(mode, C.c_uint32),
            _ptr(shaped, C.c_float), None if failure is None else _ptr(failure, C.c_int),
            _ptr(out["detected"], C.c_uint32))
        if done < 0:
            raise RuntimeError("closed-loop driver failed to allocate its work arrays")
        cut = {k: (v[: done + 1] if k == "s" else v[:done]) for k, v in out.items()}
        flown = ref[:done] if env32 is None else shaped[:done].astype(float)
        return Trajectory(t=np.arange(done) * af.h, ref=flown, setpoint=ref[:done], completed=done == n,
                          thrust_min=af.thrust_min, thrust_max=af.thrust_max, **cut)
