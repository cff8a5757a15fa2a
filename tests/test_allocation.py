"""Allocation matrix against the paper's eq (3), printed coefficient by coefficient."""

import math

import numpy as np
import pytest

from hexagen.model.allocation import allocation_function, allocation_matrix, rotor_momentum_signs


def paper_eq3(l: float, c: float) -> np.ndarray:
    """Eq (3) typed from the paper: columns f1..f6."""
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    #             f1        f2        f3   f4    f5       f6
    thrust = [1, 1, 1, 1, 1, 1]
    tau_phi = [l * c30, -l * c30, 0, 0, l * c30, -l * c30]  # l (f1 + f5 - f6 - f2) cos 30°
    tau_theta = [-l * s30, l * s30, l, -l, l * s30, -l * s30]  # l (f3 - f4 + sin30 (f5 - f1 + f2 - f6))
    tau_psi = [c, -c, c, -c, -c, c]  # c (f1 + f6 + f3 - f4 - f2 - f5)
    return np.array([thrust, tau_phi, tau_theta, tau_psi], dtype=float)


@pytest.mark.parametrize("name", ["paper-sim", "s550"])
def test_allocation_equals_paper_eq3(airframes, name):
    af = airframes[name]
    M = allocation_matrix(af)
    # Exact up to double rounding of cos/sin of the rotor angles: 1e-15 relative.
    np.testing.assert_allclose(M, paper_eq3(af.arm_length, af.yaw_coefficient), rtol=0, atol=1e-15)


def test_paper_rotor_momentum_matches_omega_definition(airframes):
    # Ω = ω4 + ω2 + ω5 - ω1 - ω6 - ω3
    np.testing.assert_array_equal(rotor_momentum_signs(airframes["paper-sim"]), [-1, 1, -1, 1, 1, -1])


def test_px4_hexa_x_torque_signs(airframes):
    """Typhoon H480 on PX4's Hexa-X (FLU): a rotor on the left (+y, M2 at 90°) gives positive
    roll torque, a front rotor (M3 at 30°) negative pitch torque (nose up), cw rotors +yaw."""
    M = allocation_matrix(airframes["typhoon-h480"])
    l = airframes["typhoon-h480"].arm_length
    assert M[1, 1] == pytest.approx(l)  # M2 at 90°: τx = l sin 90°
    assert M[1, 0] == pytest.approx(-l)  # M1 at 270°
    assert M[2, 2] == pytest.approx(-l * math.cos(math.radians(30)))  # M3, front
    np.testing.assert_allclose(M[3], 0.06 * np.array([1, -1, 1, -1, -1, 1]), atol=1e-15)


@pytest.mark.parametrize("name", ["paper-sim", "s550", "typhoon-h480"])
def test_pseudo_inverse(designs, name):
    """M M⁺ = I (M has full row rank), and M⁺ is the minimum-norm inverse: M⁺ = Mᵀ(MMᵀ)⁻¹."""
    d = designs[name]
    M, Mp = np.array(d.allocation), np.array(d.allocation_pinv)
    np.testing.assert_allclose(M @ Mp, np.eye(4), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Mp, M.T @ np.linalg.inv(M @ M.T), rtol=0, atol=1e-12 * np.abs(Mp).max())
    # hover: pure collective thrust loads every rotor equally on these symmetric frames
    np.testing.assert_allclose(Mp[:, 0], 1 / 6, rtol=1e-12)


def test_allocation_function_is_the_matrix(airframes):
    af = airframes["typhoon-h480"]
    f = np.random.default_rng(0).uniform(0, 19, 6)
    np.testing.assert_allclose(np.array(allocation_function(af)(f)).ravel(), allocation_matrix(af) @ f,
                               rtol=1e-14, atol=1e-14)
