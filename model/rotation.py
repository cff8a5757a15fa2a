"""Rotation and Euler kinematics (ZYX, R = Rz(ψ) Ry(θ) Rx(φ)), generic over CasADi or NumPy."""

from __future__ import annotations

import casadi as ca


def rotation_zyx(phi, theta, psi, sin, cos):
    """Body-to-world rotation R = Rz(ψ) Ry(θ) Rx(φ) (FLU body, ENU world)."""
    cf, sf, ct, st, cp, sp = cos(phi), sin(phi), cos(theta), sin(theta), cos(psi), sin(psi)
    rows = [
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ]
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def euler_rates(phi, theta, p, q, r, sin, cos):
    """ZYX Euler-angle rates (φ̇, θ̇, ψ̇) from body rates (p, q, r)."""
    cf, sf, ct, st = cos(phi), sin(phi), cos(theta), sin(theta)
    return (
        p + sf * st / ct * q + cf * st / ct * r,
        cf * q - sf * r,
        sf / ct * q + cf / ct * r,
    )
