"""Independent rotation helpers for the tests (NumPy, written from the ZYX definition)."""

import numpy as np


def rot_zyx(phi, th, ps):
    """R = Rz(ψ) Ry(θ) Rx(φ) as the product of the three elementary rotations."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    Rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    Ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    Rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def euler_zyx(R):
    """(φ, θ, ψ) of R = Rz(ψ) Ry(θ) Rx(φ), |θ| < π/2."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])])
