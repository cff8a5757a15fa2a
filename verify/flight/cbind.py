"""ctypes bindings of the generated controller and mixer (the structs of hexa_*.h)."""

from __future__ import annotations

import ctypes as C
from pathlib import Path

import numpy as np

from hexagen.model.vocabulary import STATE_NAMES, SUBSYSTEMS
from hexagen.verify.build import shared_library

F = C.c_float


class State(C.Structure):
    _fields_ = [(n, F) for n in STATE_NAMES]


class Reference(C.Structure):
    _fields_ = [("position", F * 3), ("velocity", F * 3), ("acceleration", F * 3),
                ("yaw", F), ("yaw_rate", F)]


class Config(C.Structure):
    _fields_ = [("gamma", F * len(SUBSYSTEMS)), ("thrust_min_n", F), ("thrust_max_n", F)]


ENVELOPE_FIELDS = ("tilt_max_rad", "speed_xy_mps", "speed_up_mps", "speed_down_mps", "accel_xy_mps2",
                   "accel_up_mps2", "accel_down_mps2", "jerk_mps3", "thrust_min", "thrust_max")


class Envelope(C.Structure):
    _fields_ = [(n, F) for n in ENVELOPE_FIELDS]


class ShaperLimits(C.Structure):
    _fields_ = [(n, F) for n in ("speed_xy", "speed_up", "speed_down", "accel_xy", "accel_up", "accel_down", "jerk",
                                            "lead_xy")]


class Shaper(C.Structure):
    _fields_ = [("started", C.c_bool), ("position", F * 3), ("velocity", F * 3), ("acceleration", F * 3)]


class Integrator(C.Structure):
    _fields_ = [("action", F * 4)]


class Wrench(C.Structure):
    _fields_ = [("thrust", F), ("torque", F * 3)]


class ControllerOutput(C.Structure):
    _fields_ = [("wrench", Wrench), ("virtual_input", F * 4)]


class MixerOutput(C.Structure):
    _fields_ = [("thrust", F * 6), ("omega", F * 6), ("command", F * 6), ("thrust_normalised", F * 6),
                ("rotor_momentum", F), ("saturation", C.c_uint32), ("lost_channel", C.c_uint32)]


class LossDetector(C.Structure):
    """hexa_loss_detector_t, its fields in the header's order (hexa_mixer.h)."""

    _fields_ = [("thrust", F * 6), ("command", F * 6), ("rates", F * 3), ("residual", F * 3),
                ("predicted", F * 3), ("measured", F * 3), ("history_predicted", (F * 3) * 3),
                ("history_measured", (F * 3) * 3), ("fraction", F), ("allowance", F),
                ("candidate", C.c_uint32), ("count", C.c_uint32), ("detected", C.c_uint32), ("started", C.c_bool),
                ("commanded", C.c_bool), ("primed", C.c_bool)]


class PX4Setpoint(C.Structure):
    _fields_ = [("timestamp_us", C.c_uint64), ("position", F * 3), ("velocity", F * 3),
                ("acceleration", F * 3), ("yaw", F), ("yawspeed", F)]


class PX4Estimate(C.Structure):
    _fields_ = [("xy_valid", C.c_bool), ("z_valid", C.c_bool), ("v_xy_valid", C.c_bool), ("v_z_valid", C.c_bool),
                ("xy_reset_counter", C.c_uint8), ("z_reset_counter", C.c_uint8),
                ("heading_reset_counter", C.c_uint8), ("delta_xy", F * 2), ("delta_z", F),
                ("delta_heading", F)]


class PX4Handoff(C.Structure):
    _fields_ = [("engaged", C.c_bool), ("hold_position", F * 3), ("hold_yaw", F),
                ("xy_reset_counter", C.c_uint8), ("z_reset_counter", C.c_uint8),
                ("heading_reset_counter", C.c_uint8)]


class Generated:
    """The generated C of one output folder, compiled and loaded."""

    def __init__(self, folder: str | Path, flags: tuple[str, ...] = ("-O2",)):
        folder = Path(folder)
        lib = shared_library([folder / "hexa_controller.c", folder / "hexa_envelope.c", folder / "hexa_mixer.c",
                              folder / "hexa_px4.c"], [folder],
                             "hexa_generated", flags)
        self.lib = C.CDLL(str(lib))
        self.lib.hexa_controller_step.argtypes = [C.POINTER(Config), C.POINTER(Integrator), C.POINTER(State),
                                                  C.POINTER(Reference), F, C.c_uint32,
                                                  C.POINTER(ControllerOutput)]
        self.lib.hexa_controller_step.restype = C.c_int
        self.lib.hexa_controller_config_init.argtypes = [C.POINTER(Config)]
        self.lib.hexa_controller_config_init.restype = C.c_int
        self.lib.hexa_controller_set_gamma.argtypes = [C.POINTER(Config), C.c_int, F]
        self.lib.hexa_controller_set_gamma.restype = C.c_int
        self.lib.hexa_integrator_init.argtypes = [C.POINTER(Integrator)]
        self.lib.hexa_integrator_init.restype = C.c_int
        self.lib.hexa_integrator_reset.argtypes = [C.POINTER(Integrator), C.POINTER(Config), C.POINTER(F)]
        self.lib.hexa_integrator_reset.restype = C.c_int
        self.lib.hexa_mixer_step.argtypes = [C.POINTER(Wrench), C.POINTER(MixerOutput)]
        self.lib.hexa_mixer_step.restype = C.c_int
        self.lib.hexa_mixer_step_lost.argtypes = [C.POINTER(Wrench), C.c_uint32, C.POINTER(MixerOutput)]
        self.lib.hexa_mixer_step_lost.restype = C.c_int
        self.lib.hexa_mixer_lost_channel.argtypes = [C.c_uint32]
        self.lib.hexa_mixer_lost_channel.restype = C.c_uint32
        self.lib.hexa_loss_detector_reset.argtypes = [C.POINTER(LossDetector)]
        self.lib.hexa_loss_detector_reset.restype = None
        self.lib.hexa_loss_detector_step.argtypes = [C.POINTER(LossDetector), C.POINTER(F), C.POINTER(F), C.c_bool]
        self.lib.hexa_loss_detector_step.restype = C.c_uint32
        self.lib.hexa_loss_detector_command.argtypes = [C.POINTER(LossDetector), C.POINTER(F)]
        self.lib.hexa_loss_detector_command.restype = None
        self.lib.hexa_state_from_px4.argtypes = [C.POINTER(F), C.POINTER(F), F, F, F, C.POINTER(F),
                                                 C.POINTER(State)]
        self.lib.hexa_state_from_px4.restype = C.c_int
        self.lib.hexa_state_from_px4_quat.argtypes = [C.POINTER(F)] * 4 + [C.POINTER(State)]
        self.lib.hexa_state_from_px4_quat.restype = C.c_int
        lib = self.lib
        lib.hexa_px4_engage.argtypes = [C.POINTER(PX4Handoff), C.POINTER(F), F, C.POINTER(PX4Estimate)]
        lib.hexa_px4_engage.restype = C.c_int
        lib.hexa_px4_disengage.argtypes = [C.POINTER(PX4Handoff)]
        lib.hexa_px4_disengage.restype = None
        lib.hexa_px4_reference.argtypes = [C.POINTER(PX4Handoff), C.POINTER(PX4Setpoint), C.c_uint64,
                                           C.POINTER(PX4Estimate), C.POINTER(F), C.POINTER(Reference),
                                           C.POINTER(C.c_uint32)]
        lib.hexa_px4_reference.restype = C.c_int
        lib.hexa_px4_gate_estimate.argtypes = [C.POINTER(PX4Estimate), C.POINTER(State), C.POINTER(Reference)]
        lib.hexa_px4_gate_estimate.restype = C.c_uint32
        lib.hexa_px4_guard_estimate.argtypes = [C.POINTER(PX4Handoff), C.POINTER(PX4Estimate), C.POINTER(F),
                                                C.POINTER(F)]
        lib.hexa_px4_guard_estimate.restype = C.c_uint32
        lib.hexa_px4_setpoints.argtypes = [C.POINTER(Wrench), C.POINTER(F), C.POINTER(F)]
        lib.hexa_px4_setpoints.restype = C.c_int
        lib.hexa_px4_check_geometry.argtypes = [C.c_uint32] + [C.POINTER(F)] * 5
        lib.hexa_px4_check_geometry.restype = C.c_int
        lib.hexa_px4_check_rotors.argtypes = [C.c_uint32] + [C.POINTER(F)] * 4 + [C.POINTER(C.c_uint32)]
        lib.hexa_px4_check_rotors.restype = C.c_int
        for name, args in (("hexa_envelope_init", [C.POINTER(Envelope)]),
                           ("hexa_envelope_check", [C.POINTER(Envelope)]),
                           ("hexa_envelope_apply", [C.POINTER(Envelope), C.POINTER(Config)]),
                           ("hexa_shaper_limits", [C.POINTER(Envelope), C.POINTER(ShaperLimits)]),
                           ("hexa_shaper_reset", [C.POINTER(Shaper), C.POINTER(State)]),
                           ("hexa_shaper_step", [C.POINTER(Envelope), C.POINTER(Shaper), C.POINTER(Reference),
                                                 C.c_uint32, C.POINTER(Reference)]),
                           ("hexa_px4_envelope", [C.POINTER(F), C.POINTER(Envelope)]),
                           ("hexa_px4_ground", [C.POINTER(State), C.POINTER(Reference)]),
                           ("hexa_px4_ground_integrators", [C.POINTER(Integrator)]),
                           ("hexa_px4_shaper_follow_resets", [C.POINTER(PX4Handoff), C.POINTER(PX4Estimate),
                                                              C.POINTER(Shaper)])):
            getattr(lib, name).argtypes = args
            getattr(lib, name).restype = C.c_uint32 if name in ("hexa_px4_shaper_follow_resets", "hexa_px4_ground") \
                else None if name == "hexa_px4_ground_integrators" else C.c_int

    def envelope(self, **values) -> Envelope:
        """The airframe's envelope (hexa_envelope_init), with `values` (ENVELOPE_FIELDS names) set over it."""
        env = Envelope()
        assert self.lib.hexa_envelope_init(C.byref(env)) == 0
        for k, v in values.items():
            setattr(env, k, float(v))
        return env

    def shaper_step(self, env: Envelope, sh: Shaper, ref: dict, mode: int = 0) -> tuple[int, dict]:
        """One hexa_shaper_step; `sh` is updated in place. Returns (status, shaped reference)."""
        rf = Reference((F * 3)(*ref["position"]), (F * 3)(*ref["velocity"]), (F * 3)(*ref["acceleration"]),
                       ref.get("yaw", 0.0), ref.get("yaw_rate", 0.0))
        out = Reference()
        status = self.lib.hexa_shaper_step(C.byref(env), C.byref(sh), C.byref(rf), int(mode), C.byref(out))
        return status, {"position": np.array(out.position[:]), "velocity": np.array(out.velocity[:]),
                        "acceleration": np.array(out.acceleration[:]), "yaw": out.yaw, "yaw_rate": out.yaw_rate}

    def config(self) -> Config:
        cfg = Config()
        assert self.lib.hexa_controller_config_init(C.byref(cfg)) == 0
        return cfg

    def integrator(self) -> Integrator:
        integ = Integrator()
        assert self.lib.hexa_integrator_init(C.byref(integ)) == 0
        return integ

    def controller(self, cfg: Config, x: np.ndarray, ref: dict, omega_sum: float,
                   integ: Integrator | None = None, mixer_saturation: int = 0):
        """One step; `integ` is updated in place (a fresh zero integrator when None)."""
        st = State(*[float(v) for v in x])
        rf = Reference((F * 3)(*ref["position"]), (F * 3)(*ref["velocity"]),
                       (F * 3)(*ref["acceleration"]), ref["yaw"], ref["yaw_rate"])
        out = ControllerOutput()
        integ = self.integrator() if integ is None else integ
        status = self.lib.hexa_controller_step(C.byref(cfg), C.byref(integ), C.byref(st), C.byref(rf),
                                               float(omega_sum), int(mixer_saturation), C.byref(out))
        return status, out

    def mixer(self, thrust: float, torque, lost_channel: int | None = None) -> tuple[int, MixerOutput]:
        """hexa_mixer_step, or hexa_mixer_step_lost where lost_channel is given."""
        w = Wrench(float(thrust), (F * 3)(*[float(t) for t in torque]))
        out = MixerOutput()
        if lost_channel is None:
            return self.lib.hexa_mixer_step(C.byref(w), C.byref(out)), out
        return self.lib.hexa_mixer_step_lost(C.byref(w), int(lost_channel), C.byref(out)), out

    def loss_detector(self) -> CLossDetector:
        """A fresh hexa_loss_detector_t (hexa_loss_detector_reset), driven through CLossDetector."""
        return CLossDetector(self.lib)

    def mixer_lost_channel(self, mask: int) -> int:
        return int(self.lib.hexa_mixer_lost_channel(int(mask)))

    def state_from_px4_quat(self, pos_ned, vel_ned, q, rates_frd):
        st = State()
        arr = [(F * len(a))(*[float(v) for v in a]) for a in (pos_ned, vel_ned, q, rates_frd)]
        status = self.lib.hexa_state_from_px4_quat(*arr, C.byref(st))
        return status, np.array([getattr(st, n) for n, _ in State._fields_])

    def px4_setpoints(self, thrust: float, torque):
        w = Wrench(float(thrust), (F * 3)(*[float(t) for t in torque]))
        th, tq = (F * 3)(), (F * 3)()
        status = self.lib.hexa_px4_setpoints(C.byref(w), th, tq)
        return status, np.array(th[:]), np.array(tq[:])

    def px4_check_geometry(self, px, py, km, ct, n: int | None = None):
        """hexa_px4_check_geometry of CA_ROTOR* entries: (status, shape[3]). n is the count passed
        (len(px) by default); an array given as None is passed as NULL."""
        def arr(a):
            return None if a is None else (F * max(len(a), 1))(*[float(v) for v in a])

        shape = (F * 3)()
        n = len(px) if n is None else n
        status = self.lib.hexa_px4_check_geometry(n, arr(px), arr(py), arr(km), arr(ct), shape)
        return status, np.array(shape[:], dtype=float)

    def px4_check_rotors(self, px, py, km, ct, n: int | None = None):
        """hexa_px4_check_rotors of CA_ROTOR* entries in channel order: (status, mismatch). n is
        the count passed (len(px) by default); an array given as None is passed as NULL."""
        def arr(a):
            return None if a is None else (F * max(len(a), 1))(*[float(v) for v in a])

        mismatch = C.c_uint32(0xFFFFFFFF)
        n = len(px) if n is None else n
        status = self.lib.hexa_px4_check_rotors(n, arr(px), arr(py), arr(km), arr(ct), C.byref(mismatch))
        return status, mismatch.value

    def state_from_px4(self, pos_ned, vel_ned, roll, pitch, yaw, rates_frd):
        st = State()
        arr = [(F * 3)(*[float(v) for v in a]) for a in (pos_ned, vel_ned, rates_frd)]
        status = self.lib.hexa_state_from_px4(arr[0], arr[1], float(roll), float(pitch), float(yaw),
                                              arr[2], C.byref(st))
        return status, np.array([getattr(st, n) for n, _ in State._fields_])


class CLossDetector:
    """One generated loss detector (hexa_loss_detector_t) with the float64 reference's API
    (hexagen.verify.oracle.loss_detector): step, command, reset; the struct itself is `state`."""

    def __init__(self, lib):
        self.lib = lib
        self.state = LossDetector()
        self.reset()

    def reset(self) -> None:
        self.lib.hexa_loss_detector_reset(C.byref(self.state))

    def step(self, attitude, rates, enabled: bool = True) -> int:
        """hexa_loss_detector_step: attitude (phi, theta) rad, rates (phi_dot, theta_dot, psi_dot) rad/s.
        Returns the latched output channel found lost, 0: none."""
        att = (F * 2)(*[float(v) for v in attitude])
        rt = (F * 3)(*[float(v) for v in rates])
        return int(self.lib.hexa_loss_detector_step(C.byref(self.state), att, rt, bool(enabled)))

    def command(self, thrust) -> None:
        """hexa_loss_detector_command: the rotor thrusts (N, rotor order) commanded for the period starting now."""
        self.lib.hexa_loss_detector_command(C.byref(self.state), (F * 6)(*[float(v) for v in thrust]))

    @property
    def residual(self) -> np.ndarray:
        return np.array(self.state.residual[:], dtype=float)

    @property
    def predicted(self) -> np.ndarray:
        return np.array(self.state.predicted[:], dtype=float)

    @property
    def measured(self) -> np.ndarray:
        return np.array(self.state.measured[:], dtype=float)

    @property
    def allowance(self) -> float:
        return float(self.state.allowance)

    @property
    def candidate(self) -> int:
        return int(self.state.candidate)

    @property
    def count(self) -> int:
        return int(self.state.count)

    @property
    def detected(self) -> int:
        return int(self.state.detected)
