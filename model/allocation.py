"""Rotor allocation: six rotor thrusts to collective thrust and body torques.

Rotor i at angle αᵢ (counter-clockwise from the nose), arm l: rᵢ = l (cos αᵢ, sin αᵢ, 0).
τ = Σ rᵢ × (0, 0, fᵢ) + Σ sᵢ c fᵢ ẑ, sᵢ = +1 clockwise, -1 counter-clockwise (docs/design.md, conventions).
With the paper's geometry this is its eq (3).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hexagen.model.airframe import Airframe, AirframeError


def allocation_expr(airframe: Airframe, f: ca.SX, c: ca.SX | float | None = None) -> ca.SX:
    """Wrench [T, τx, τy, τz] (N, N m) as a CasADi expression of the rotor thrusts f (6).

    Parameters
    ----------
    airframe : Airframe
        Geometry (angles, spin directions, arm length) and, by default, yaw coefficient c.
    f : casadi.SX
        Rotor thrusts, 6 x 1, in the airframe's rotor order.
    c : casadi.SX or float, optional
        Yaw coefficient to use instead of the airframe's (the truth plant's parameter).
    """
    l = airframe.arm_length
    c = airframe.yaw_coefficient if c is None else c
    T = tx = ty = tz = 0
    for i, rotor in enumerate(airframe.rotors):
        a = math.radians(rotor.angle_deg)
        r = ca.DM([l * math.cos(a), l * math.sin(a), 0.0])
        torque = ca.cross(r, ca.vertcat(0, 0, f[i]))
        T = T + f[i]
        tx = tx + torque[0]
        ty = ty + torque[1]
        tz = tz + torque[2] + rotor.spin_sign * c * f[i]
    return ca.vertcat(T, tx, ty, tz)


def allocation_function(airframe: Airframe) -> ca.Function:
    """CasADi Function ``allocation(f[6]) -> wrench[4]``."""
    f = ca.SX.sym("f", 6)
    return ca.Function("allocation", [f], [allocation_expr(airframe, f)], ["f"], ["wrench"])


def allocation_matrix(airframe: Airframe) -> np.ndarray:
    """The 4 x 6 matrix M with [T, τx, τy, τz] = M f, computed as the Jacobian of the expression.

    Raises `AirframeError` (field ``rotor``) when M does not have rank 4: such a rotor
    layout cannot produce independent thrust, roll, pitch and yaw.
    """
    f = ca.SX.sym("f", 6)
    M = np.array(ca.Function("M", [f], [ca.jacobian(allocation_expr(airframe, f), f)])(np.zeros(6)))
    M[np.abs(M) < 1e-12 * np.abs(M).max()] = 0.0  # sin 180° etc.: round-off, not geometry
    s = np.linalg.svd(M, compute_uv=False)
    rank = int(np.sum(s > 1e-9 * s[0]))
    if rank < 4:
        raise AirframeError(airframe.path, "rotor",
                            f"allocation matrix has rank {rank} < 4: the rotor layout cannot "
                            "control thrust, roll, pitch and yaw independently")
    return M


def rotor_momentum_signs(airframe: Airframe) -> np.ndarray:
    """Signs σᵢ with Ω = Σ σᵢ ωᵢ = Σ(ccw) - Σ(cw) (paper: Ω = ω4 + ω2 + ω5 - ω1 - ω6 - ω3)."""
    return np.array([-r.spin_sign for r in airframe.rotors], dtype=float)
