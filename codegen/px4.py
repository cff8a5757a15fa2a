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
"""

from __future__ import annotations

import math

import numpy as np

from hexagen.codegen import exact

NONZERO = 1e-3
"""PX4's threshold for a non-zero entry of the mix matrix."""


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


def allocator_scales(M: np.ndarray, thrust_max: float) -> tuple[list[float], float]:
    """(torque scales [roll, pitch, yaw], thrust scale) of PX4's normalisation: a physical
    torque τ (N m, FRD) is the setpoint τ * scale, a collective thrust T (N) is -T * scale."""
    mix = exact.pinv(effectiveness_frd(M, thrust_max))  # n x 6, the same float64 on every machine
    nz = np.abs(mix) > NONZERO
    rp = [math.sqrt(math.fsum(mix[:, j] ** 2) / (np.count_nonzero(nz[:, j]) / 2.0)) for j in (0, 1)]
    roll_pitch = float(max(rp))
    yaw = float(np.max(mix[:, 2]))
    col = np.abs(mix[:, 5])
    thrust = math.fsum(col) / np.count_nonzero(col > np.finfo(np.float32).eps)
    return [roll_pitch, roll_pitch, yaw], thrust
