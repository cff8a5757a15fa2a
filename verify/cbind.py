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
    _fields_ = [("gamma", F * len(SUBSYSTEMS))]


class Wrench(C.Structure):
    _fields_ = [("thrust", F), ("torque", F * 3)]


class ControllerOutput(C.Structure):
    _fields_ = [("wrench", Wrench), ("virtual_input", F * 4)]


class MixerOutput(C.Structure):
    _fields_ = [("thrust", F * 6), ("omega", F * 6), ("command", F * 6),
                ("rotor_momentum", F), ("saturation", C.c_uint32)]


class Generated:
    """The generated C of one output folder, compiled and loaded."""

    def __init__(self, folder: str | Path, flags: tuple[str, ...] = ("-O2",)):
        folder = Path(folder)
        lib = shared_library([folder / "hexa_controller.c", folder / "hexa_mixer.c"], [folder],
                             "hexa_generated", flags)
        self.lib = C.CDLL(str(lib))
        self.lib.hexa_controller_step.argtypes = [C.POINTER(Config), C.POINTER(State),
                                                  C.POINTER(Reference), F, C.POINTER(ControllerOutput)]
        self.lib.hexa_controller_step.restype = C.c_int
        self.lib.hexa_controller_config_init.argtypes = [C.POINTER(Config)]
        self.lib.hexa_controller_config_init.restype = C.c_int
        self.lib.hexa_controller_set_gamma.argtypes = [C.POINTER(Config), C.c_int, F]
        self.lib.hexa_controller_set_gamma.restype = C.c_int
        self.lib.hexa_mixer_step.argtypes = [C.POINTER(Wrench), C.POINTER(MixerOutput)]
        self.lib.hexa_mixer_step.restype = C.c_int
        self.lib.hexa_state_from_px4.argtypes = [C.POINTER(F), C.POINTER(F), F, F, F, C.POINTER(F),
                                                 C.POINTER(State)]
        self.lib.hexa_state_from_px4.restype = C.c_int

    def config(self) -> Config:
        cfg = Config()
        assert self.lib.hexa_controller_config_init(C.byref(cfg)) == 0
        return cfg

    def controller(self, cfg: Config, x: np.ndarray, ref: dict, omega_sum: float):
        st = State(*[float(v) for v in x])
        rf = Reference((F * 3)(*ref["position"]), (F * 3)(*ref["velocity"]),
                       (F * 3)(*ref["acceleration"]), ref["yaw"], ref["yaw_rate"])
        out = ControllerOutput()
        status = self.lib.hexa_controller_step(C.byref(cfg), C.byref(st), C.byref(rf),
                                               float(omega_sum), C.byref(out))
        return status, out

    def mixer(self, thrust: float, torque) -> tuple[int, MixerOutput]:
        w = Wrench(float(thrust), (F * 3)(*[float(t) for t in torque]))
        out = MixerOutput()
        return self.lib.hexa_mixer_step(C.byref(w), C.byref(out)), out

    def state_from_px4(self, pos_ned, vel_ned, roll, pitch, yaw, rates_frd):
        st = State()
        arr = [(F * 3)(*[float(v) for v in a]) for a in (pos_ned, vel_ned, rates_frd)]
        status = self.lib.hexa_state_from_px4(arr[0], arr[1], float(roll), float(pitch), float(yaw),
                                              arr[2], C.byref(st))
        return status, np.array([getattr(st, n) for n, _ in State._fields_])
