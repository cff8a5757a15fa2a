"""The compiled truth plant (CasADi Function.generate, double) against its CasADi expression
and the independent SymPy derivation, and physics sanity checks on the plant alone."""

import math

import numpy as np
import pytest
import sympy as sp

from frames import rot_zyx
from hexagen.model.truth_plant import PARAM_NAMES, default_params, plant_step_function
from hexagen.verify.flight.fly import closed_loop
from hexagen.verify.flight.plant import PLANT_DT
from test_truth_plant import sympy_truth

pytestmark = pytest.mark.verify  # part of `hexagen verify`

P = {n: i for i, n in enumerate(PARAM_NAMES)}


@pytest.fixture(scope="module", params=["s550", "typhoon-h480"])
def plant(request, airframes):
    af = airframes[request.param]
    return af, closed_loop(af)


def random_point(rng, p0):
    s = np.concatenate([rng.uniform(-5, 5, 6), rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3)])
    rotor, cmd, wind = rng.uniform(200, 900, 6), rng.uniform(100, 1000, 6), rng.uniform(-6, 6, 3)
    return s, rotor, cmd, wind, p0 * rng.uniform(0.7, 1.3, p0.size)


def test_compiled_step_matches_casadi(plant):
    """Same expression graph, evaluated by CasADi's VM and by the compiled C: 1e-12."""
    af, loop = plant
    step = plant_step_function(af, PLANT_DT)
    rng = np.random.default_rng(5)
    p0 = default_params(af)
    for _ in range(200):
        s, w, cmd, wind, p = random_point(rng, p0)
        sn, wn = loop.plant_step(s, w, cmd, wind, p)
        ref_s, ref_w = (np.array(v).ravel() for v in step(s, w, cmd, wind, p))
        np.testing.assert_allclose(sn, ref_s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(wn, ref_w, rtol=1e-12, atol=1e-12)


def test_compiled_derivative_matches_sympy(plant):
    """Independent derivation (SymPy) against the compiled C: 1e-12 relative."""
    af, loop = plant
    s_, om_, wind_, prm_, sdot = sympy_truth(af)
    f = sp.lambdify((s_, om_, wind_, prm_), sdot, "numpy")
    rng = np.random.default_rng(6)
    p0 = default_params(af)
    for _ in range(200):
        s, w, _, wind, p = random_point(rng, p0)
        want = np.array(f(s, w, wind, p), dtype=float).ravel()
        np.testing.assert_allclose(loop.plant_deriv(s, w, wind, p), want, rtol=1e-12, atol=1e-12)


def hover_speed(p):
    return math.sqrt(p[P["mass"]] * p[P["g"]] / (6 * p[P["k"]]))


def test_hover_holds_altitude(plant):
    af, loop = plant
    p = default_params(af)
    s0 = np.zeros(12)
    s0[2] = 3.0
    w = np.full(6, hover_speed(p))
    s, _ = loop.plant_run(1000, p, s0, w, w)
    assert np.max(np.abs(s[:, 2] - 3.0)) <= 1e-9  # 1 s at 1 kHz
    assert np.max(np.abs(s[:, [0, 1, 3, 4, 5, 6, 7, 8, 9, 10, 11]])) <= 1e-9


def test_free_fall(plant):
    """Rotors off, no drag: z = z0 - g t²/2 exactly (RK4 is exact for a quadratic)."""
    af, loop = plant
    p = default_params(af)
    p[[P["CdA_x"], P["CdA_y"], P["CdA_z"]]] = 0
    s0 = np.zeros(12)
    s0[2] = 100.0
    s, _w = loop.plant_run(1000, p, s0, np.zeros(6), np.zeros(6))
    t = np.arange(1, 1001) * PLANT_DT
    np.testing.assert_allclose(s[:, 2], 100 - p[P["g"]] * t**2 / 2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s[:, 5], -p[P["g"]] * t, rtol=0, atol=1e-9)
    # with drag the fall speed approaches, but never exceeds, the terminal speed
    p = default_params(af)
    s, _ = loop.plant_run(20000, p, s0, np.zeros(6), np.zeros(6))
    v_term = math.sqrt(2 * p[P["mass"]] * p[P["g"]] / (p[P["rho"]] * p[P["CdA_z"]]))
    assert np.all(-s[:, 5] < v_term) and -s[-1, 5] > 0.95 * v_term


def test_pure_yaw_torque_moves_no_position(plant):
    af, loop = plant
    p = default_params(af)
    p[P["tau_motor"]] = 0.0
    p[P["K_d"]] = 0.0  # rotor drag damps the yaw rate (test_rotor_drag_damps_yaw)
    f0 = p[P["mass"]] * p[P["g"]] / 6
    spin = np.array([r.spin_sign for r in af.rotors])
    f = f0 + 0.2 * f0 * spin  # cw rotors up, ccw down: same thrust, no roll or pitch torque
    w = np.sqrt(f / p[P["k"]])
    s0 = np.zeros(12)
    s0[2] = 3.0
    s, _ = loop.plant_run(1000, p, s0, w, w)
    assert np.max(np.abs(s[:, 0:6] - s0[0:6])) <= 1e-9
    assert np.max(np.abs(s[:, 6:8])) <= 1e-12
    tau_z = p[P["c"]] * np.sum(spin * f)
    t = np.arange(1, 1001) * PLANT_DT
    np.testing.assert_allclose(s[:, 8], tau_z / p[P["Iz"]] * t**2 / 2, rtol=1e-9)


def test_energy_and_momentum_conserved(plant):
    """Torque-free tumbling body in free fall, no drag: energy and world angular momentum
    conserved to 1e-9 relative over 2 s (RK4 at 1 ms: local error ~(|ω| dt)^5)."""
    af, loop = plant
    p = default_params(af)
    p[[P["CdA_x"], P["CdA_y"], P["CdA_z"]]] = 0
    s0 = np.zeros(12)
    s0[2] = 50.0
    s0[3:6] = [1.0, -2.0, 3.0]
    s0[9:12] = [2.0, -1.0, 3.0]
    s, _ = loop.plant_run(2000, p, s0, np.zeros(6), np.zeros(6))
    s = np.vstack([s0, s])
    I = np.array([p[P["Ix"]], p[P["Iy"]], p[P["Iz"]]])
    m, g = p[P["mass"]], p[P["g"]]
    E = 0.5 * m * np.sum(s[:, 3:6] ** 2, 1) + m * g * s[:, 2] + 0.5 * np.sum(I * s[:, 9:12] ** 2, 1)
    assert np.max(np.abs(E - E[0])) <= 1e-9 * abs(E[0])

    H = np.array([rot_zyx(*row[6:9]) @ (I * row[9:12]) for row in s])
    assert np.max(np.linalg.norm(H - H[0], axis=1)) <= 1e-9 * np.linalg.norm(H[0])
    # linear momentum: horizontal velocity constant
    assert np.max(np.abs(s[:, 3:5] - s0[3:5])) <= 1e-12


def test_motor_lag_and_saturation(plant):
    af, loop = plant
    p = default_params(af)
    tau = p[P["tau_motor"]]
    w0 = np.full(6, 300.0)
    cmd = np.array([400.0, 500, 600, 200, 100, 1e6])
    s0 = np.zeros(12)
    s0[2] = 1000.0
    _, w = loop.plant_run(100, p, s0, w0, cmd)
    t = np.arange(1, 101) * PLANT_DT
    target = np.minimum(cmd, p[P["omega_max"]])
    want = target + (w0 - target) * np.exp(-t[:, None] / tau)
    np.testing.assert_allclose(w, want, rtol=1e-12)


def test_drag_against_relative_wind(plant):
    """A level vehicle at rest in a 6 m/s east wind: a = ½ ρ CdA_x V² / m east."""
    af, loop = plant
    p = default_params(af)
    p[P["tau_motor"]] = 0.0
    p[P["K_d"]] = 0.0  # rotor drag alone: test_rotor_drag_in_wind
    s0 = np.zeros(12)
    s0[2] = 3.0
    w = np.full(6, hover_speed(p))
    wind = np.tile([6.0, 0, 0], (1, 1))
    sdot = loop.plant_deriv(s0, w, wind[0], p)
    a = 0.5 * p[P["rho"]] * p[P["CdA_x"]] * 36 / p[P["mass"]]
    np.testing.assert_allclose(sdot[3:6], [a, 0, 0], rtol=1e-12, atol=1e-12)


def test_rotor_drag_in_wind(plant):
    """Rotor drag alone (no body drag), level at rest in a 6 m/s wind toward 30 deg: every hub
    sees the same in-plane air velocity, so a = 6 ω K_d V / m along the wind (the vehicle is
    pushed downwind, sign), no vertical force, and no moment for a symmetric rotor layout.
    A vertical wind is along the rotor axes and gives no rotor drag."""
    af, loop = plant
    p = default_params(af)
    assert p[P["K_d"]] > 0
    p[[P["CdA_x"], P["CdA_y"], P["CdA_z"]]] = 0
    s0 = np.zeros(12)
    s0[2] = 3.0
    w = np.full(6, hover_speed(p))
    d = np.radians(30.0)
    wind = 6.0 * np.array([np.cos(d), np.sin(d), 0.0])
    sdot = loop.plant_deriv(s0, w, wind, p)
    a = 6 * w[0] * p[P["K_d"]] * 6.0 / p[P["mass"]]
    np.testing.assert_allclose(sdot[3:6], [a * np.cos(d), a * np.sin(d), 0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sdot[9:12], 0, atol=1e-12)
    sdot = loop.plant_deriv(s0, w, [0, 0, 4.0], p)
    np.testing.assert_allclose(sdot[3:5], 0, atol=1e-12)
    # rotated body (yaw 50 deg, roll 10 deg): the force is still -ω K_d times the in-plane part
    # of the air velocity, expressed in the world with R
    s1 = s0.copy()
    s1[6], s1[8] = np.radians(10.0), np.radians(50.0)
    R = rot_zyx(s1[6], s1[7], s1[8])
    u = R.T @ (-wind)
    F_body = -6 * w[0] * p[P["K_d"]] * np.array([u[0], u[1], 0.0])
    T = 6 * p[P["k"]] * w[0] ** 2
    want = (R @ (np.array([0, 0, T]) + F_body)) / p[P["mass"]] - [0, 0, p[P["g"]]]
    np.testing.assert_allclose(loop.plant_deriv(s1, w, wind, p)[3:6], want, rtol=1e-12, atol=1e-12)


def test_rotor_drag_damps_yaw(plant):
    """A yaw rate r in still air moves every hub at r l tangentially: rotor drag gives the
    moment τz = -Σ ωᵢ K_d l² r (damping, sign) and no net force."""
    af, loop = plant
    p = default_params(af)
    p[[P["CdA_x"], P["CdA_y"], P["CdA_z"]]] = 0
    s0 = np.zeros(12)
    s0[2] = 3.0
    s0[11] = 2.0
    spin = np.array([r.spin_sign for r in af.rotors])
    w = np.sqrt(p[P["mass"]] * p[P["g"]] / 6 / p[P["k"]]) * (1 + 0.1 * spin)  # unequal speeds
    sdot = loop.plant_deriv(s0, w, np.zeros(3), p)
    yaw_reaction = p[P["c"]] * p[P["k"]] * np.sum(spin * w**2)
    tau_z = yaw_reaction - np.sum(w) * p[P["K_d"]] * af.arm_length**2 * 2.0
    np.testing.assert_allclose(sdot[11], tau_z / p[P["Iz"]], rtol=1e-12)
    np.testing.assert_allclose(sdot[3:5], 0, atol=1e-12)


def test_rotor_drag_only_dissipates(plant):
    """Rotor drag never adds energy: with the rotors spinning but no thrust change, the power
    Σ Fᵢ · (hub velocity relative to the air) <= 0 at random states (still air)."""
    af, loop = plant
    p = default_params(af)
    rng = np.random.default_rng(8)
    p_off = p.copy()
    p_off[P["K_d"]] = 0.0
    m = p[P["mass"]]
    I = np.array([p[P["Ix"]], p[P["Iy"]], p[P["Iz"]]])
    for _ in range(100):
        s = np.concatenate([rng.uniform(-5, 5, 6), rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3)])
        w = rng.uniform(200, 900, 6)
        d_on, d_off = loop.plant_deriv(s, w, np.zeros(3), p), loop.plant_deriv(s, w, np.zeros(3), p_off)
        # the rotor-drag part of the rate of kinetic energy: m v·Δv̇ + ω_b·I Δω̇_b
        power = m * s[3:6] @ (d_on[3:6] - d_off[3:6]) + s[9:12] @ (I * (d_on[9:12] - d_off[9:12]))
        assert power <= 1e-9
