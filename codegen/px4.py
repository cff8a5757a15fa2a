"""PX4's normalised thrust and torque setpoints, computed from the airframe.

PX4's control allocator takes ``vehicle_thrust_setpoint`` / ``vehicle_torque_setpoint`` in
normalised units (FRD body, each axis in [-1, 1]) and turns them into motor commands with a
pseudo-inverse of its actuator effectiveness matrix whose columns it has divided by a scale
per axis. The scales, as PX4 computes them (src/lib/control_allocation/control_allocation/
ControlAllocationPseudoInverse.cpp, updateControlAllocationMatrixScale(), PX4 main 2026-03):

- roll and pitch share one scale, the larger of ``sqrt(|mix_col|^2 / (n_nonzero / 2))`` over
  the two columns, where n_nonzero counts rotors with an entry above 1e-3;
- yaw: the largest entry of its mix column;
- thrust: the mean absolute entry of its mix column over the rotors that have one.

A normalised setpoint s on axis j then produces the physical value s / scale_j (thrust in N,
torque in N m) when the rotors' thrust is linear in the command (f = f_max u). With every
rotor alike, the scales do not depend on PX4's own CA_ROTORn_CT / KM / radius, only on the
shape of the rotor layout, so hexagen computes them from the airframe's true f_max and c.

They are PX4's scales only if PX4's CA_ROTOR* layout has the design's shape. `shape_numbers`
gives that shape as three dimensionless numbers (each scale times the units it carries: mean
CT, mean radius, mean |KM|), the same for a layout in other units (unless a mix entry crosses
PX4's absolute thresholds, which changes PX4's scales too); the generated
hexa_px4_check_geometry, for the PX4 module to call at start, recomputes them in float32 from
PX4's parameters and compares them with the design's, `design_shape`. PX4's rotors
(ActuatorEffectivenessRotors::computeEffectivenessMatrix): thrust CT * axis, moment
CT * (position x axis) - CT * KM * axis, axis (0, 0, -1) for a multicopter, KM > 0 for a CCW rotor.
"""

from __future__ import annotations

import math

import numpy as np

from hexagen.codegen import exact

NONZERO = 1e-3
"""PX4's threshold for a non-zero entry of the mix matrix (its roll and pitch columns)."""

NONZERO_THRUST = float(np.finfo(np.float32).eps)
"""PX4's threshold for a rotor with a thrust entry in the mix matrix (FLT_EPSILON)."""


def effectiveness_frd(M: np.ndarray, thrust_max: float) -> np.ndarray:
    """PX4's 6 x n effectiveness [τx, τy, τz, Fx, Fy, Fz] (FRD) per unit command u = f / f_max,
    from hexagen's FLU allocation M ([T, τx, τy, τz] = M f)."""
    n = M.shape[1]
    E = np.zeros((6, n))
    E[0] = M[1]  # roll: x is forward in both frames
    E[1] = -M[2]  # pitch: FRD y = -FLU y
    E[2] = -M[3]  # yaw: FRD z = -FLU z
    E[5] = -M[0]  # thrust along -z (FRD)
    return E * thrust_max


def mix_scales(E: np.ndarray) -> tuple[list[float], float]:
    """PX4's scales (torque [roll, pitch, yaw], thrust z) of a 6 x n effectiveness E: the rule
    of the module docstring applied to the pseudo-inverse of E."""
    mix = exact.pinv(E)  # n x 6, the same float64 on every machine
    nz = np.abs(mix) > NONZERO
    counts = [int(np.count_nonzero(nz[:, j])) for j in (0, 1)]
    # PX4: a column with no non-zero entry (and a thrust column with none) has scale 1
    rp = [math.sqrt(math.fsum(mix[:, j] ** 2) / (c / 2.0)) if c else 1.0 for j, c in zip((0, 1), counts, strict=True)]
    roll_pitch = float(max(rp))
    yaw = float(np.max(mix[:, 2]))
    col = np.abs(mix[:, 5])
    rotors = int(np.count_nonzero(col > NONZERO_THRUST))
    thrust = math.fsum(col) / rotors if rotors else 1.0
    return [roll_pitch, roll_pitch, yaw], thrust


def allocator_scales(M: np.ndarray, thrust_max: float) -> tuple[list[float], float]:
    """(torque scales [roll, pitch, yaw], thrust scale) of PX4's normalisation: a physical
    torque τ (N m, FRD) is the setpoint τ * scale, a collective thrust T (N) is -T * scale."""
    return mix_scales(effectiveness_frd(M, thrust_max))


# --- the rotor-geometry check (hexa_px4_check_geometry) ---------------------------------------

SHAPE_TOLERANCE = 0.02
"""Relative deviation of a shape number of PX4's CA_ROTOR* layout from the design's above which
hexa_px4_check_geometry refuses it. The layouts it must accept (the same hexagon in other units,
or turned by 30 degrees as PX4's SIH Hexa-X is for a Hexa-+ design, with PX = 0.866 for √3/2) are
within 2e-5 of a regular hexagon's numbers; one rotor turned 5 degrees about the centre moves a
number by 9 % or more (PX4's count of non-zero mix entries changes), one spin reversed the yaw
number by 100 %."""

MAX_ROTORS = 12
"""PX4's largest rotor count (ActuatorEffectivenessRotors::NUM_ROTORS_MAX): the most
CA_ROTOR* entries hexa_px4_check_geometry accepts."""

GRAM_PIVOT_MIN = 1e-4
"""The check's rank guard: a Cholesky pivot of the (normalised) effectiveness' Gram matrix
below this fraction of its diagonal entry means the layout cannot command roll, pitch, yaw and
thrust independently (float32 would keep fewer than three digits of such a pseudo-inverse)."""


def effectiveness_from_rotors(px, py, km, ct) -> np.ndarray:
    """PX4's 6 x n effectiveness (ActuatorEffectivenessRotors, rotor axis (0, 0, -1) in FRD)
    from CA_ROTORn_PX, _PY (m, FRD), _KM (positive for a CCW rotor) and _CT: thrust ct * axis,
    moment ct * (position x axis) - ct * km * axis, i.e. roll -ct py, pitch ct px, yaw ct km,
    thrust z -ct."""
    px, py, km, ct = (np.asarray(v, dtype=float) for v in (px, py, km, ct))
    E = np.zeros((6, px.size))
    E[0] = -ct * py
    E[1] = ct * px
    E[2] = ct * km
    E[5] = -ct
    return E


def rotors_from_effectiveness(E: np.ndarray) -> tuple[list[float], list[float], list[float], list[float]]:
    """(px, py, km, ct) of the rotors of a 6 x n effectiveness (the inverse of
    `effectiveness_from_rotors`): the CA_ROTOR* entries that describe the layout."""
    ct = [-float(v) for v in E[5]]
    px = [float(E[1, i]) / ct[i] for i in range(len(ct))]
    py = [-float(E[0, i]) / ct[i] for i in range(len(ct))]
    km = [float(E[2, i]) / ct[i] for i in range(len(ct))]
    return px, py, km, ct


def shape_numbers(px, py, km, ct) -> list[float]:
    """The layout's dimensionless shape: [roll/pitch scale x mean CT x mean radius, yaw scale x
    mean CT x mean |KM|, thrust scale x mean CT], PX4's scales (`mix_scales`) of the CA_ROTOR*
    layout (px, py, km, ct). The same for a layout in other units (positions, CT, |KM| each
    multiplied by a constant) while no mix entry crosses PX4's absolute NONZERO thresholds;
    what hexa_px4_check_geometry computes in float32 and compares with the design's."""
    n = len(ct)
    (roll_pitch, _, yaw), thrust = mix_scales(effectiveness_from_rotors(px, py, km, ct))
    ct_mean = math.fsum(ct) / n
    radius = math.fsum(math.hypot(x, y) for x, y in zip(px, py, strict=True)) / n
    km_mean = math.fsum(abs(k) for k in km) / n
    return [float(roll_pitch * ct_mean * radius), float(yaw * ct_mean * km_mean), float(thrust * ct_mean)]


def design_shape(M: np.ndarray, thrust_max: float) -> list[float]:
    """The design's shape numbers: those of the airframe's rotors as CA_ROTOR* entries (FRD
    positions in m, KM = the yaw coefficient c with PX4's sign, CT = f_max)."""
    return shape_numbers(*rotors_from_effectiveness(effectiveness_frd(M, thrust_max)))


# --- the direct route's rotor check (hexa_px4_check_rotors) ---------------------------------------

ROTOR_TOLERANCE = 0.05
"""How far a CA_ROTOR* entry may sit from the design's rotor of the same output channel and still
be taken for it by hexa_px4_check_rotors (the direct route, where hexagen's own mixer drives the
motors): its position, divided by the layout's mean radius, within 0.05 of the design's in each of
x and y (about 3 degrees of angle, or 5 % of the arm), and its CT and |KM|, divided by their means,
within 5 % of 1. The same hexagon in other units passes (rounded to PX4's 6 digits it is within
1e-5); the Hexa-X that the shape check accepts for a Hexa-+ design is 0.5 away, two rotors swapped
1 or more, and a reversed spin is refused by its sign."""


def rotor_layout(M: np.ndarray, thrust_max: float, channels: list[int]) -> list[list[float]]:
    """The design's rotors as hexa_px4_check_rotors compares them, in output-channel order
    (CA_ROTORn is PX4's Motor n + 1, channel n + 1): [x / r, y / r, spin], the FRD position over
    the mean radius r and the sign of PX4's KM (+1 for a counter-clockwise rotor)."""
    px, py, km, _ = rotors_from_effectiveness(effectiveness_frd(M, thrust_max))
    radius = math.fsum(math.hypot(x, y) for x, y in zip(px, py, strict=True)) / len(px)
    rows = sorted(zip(channels, px, py, km, strict=True))
    def tidy(v: float) -> float:  # sin 180 deg is 1e-17 of either sign: a zero, written 0
        return 0.0 if abs(v) < 1e-12 else v

    return [[tidy(x / radius), tidy(y / radius), math.copysign(1.0, k)] for _, x, y, k in rows]
