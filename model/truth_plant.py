"""The truth plant: the rigid body the controller is verified against (CasADi SX).

It is deliberately not the design model (docs/design.md, "Two models, on purpose"): body rates
with proper ZYX Euler kinematics, ω × Iω, gyroscopic Jp Ω, rotor thrust k ω² with a
first-order motor lag and saturation, quadratic body drag against the relative wind, rotor
drag (the H-force of each rotor, linear in its speed and the in-plane air velocity at its
hub), and parameters that may differ from the design values.

Rigid-body state s = [px, py, pz, vx, vy, vz, φ, θ, ψ, p, q, r] (ENU world position and
velocity, ZYX Euler angles, FLU body rates); rotor speeds ω (6) are the motor state.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from hexagen.model.airframe import Airframe
from hexagen.model.allocation import allocation_expr, rotor_momentum_signs
from hexagen.model.rotation import euler_rates, rotation_zyx

BODY_STATE_NAMES = ("px", "py", "pz", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
PARAM_NAMES = ("mass", "Ix", "Iy", "Iz", "Jp", "k", "c", "tau_motor", "omega_max",
               "CdA_x", "CdA_y", "CdA_z", "rho", "g", "K_d")
"""The plant's parameter vector: everything a scenario may change against the design."""


def default_params(af: Airframe) -> np.ndarray:
    """Plant parameters equal to the airframe's (design) values, in `PARAM_NAMES` order."""
    return np.array([af.mass, *af.inertia, af.rotor_inertia, af.thrust_coefficient,
                     af.yaw_coefficient, af.time_constant, af.omega_max, *af.drag_area,
                     af.air_density, af.gravity, af.rotor_drag], dtype=float)


def truth_dynamics(af: Airframe, s: ca.SX, omega: ca.SX, wind: ca.SX, prm: ca.SX) -> ca.SX:
    """ṡ of the rigid body for rotor speeds ω (rad/s) and wind (m/s, world ENU).

    m v̇ = R (0, 0, Σ k ωᵢ²) - m g ẑ + R F_d,  F_d,j = -½ ρ CdA_j |u_j| u_j,  u = Rᵀ(v - wind);
    I ω̇_b = τ - ω_b × I ω_b - ω_b × (0, 0, Jp Ω);  Euler rates from body rates (ZYX).
    Rotor drag (PX4 SITL Gazebo's motor model, after Martin & Salaün 2010): hub i at rᵢ (body)
    moves through the air at uᵢ = u + ω_b × rᵢ; the rotor feels Fᵢ = -|ωᵢ| K_d (uᵢ,x, uᵢ,y, 0)
    (the part of uᵢ in the rotor plane), applied at the hub: force Σ Fᵢ, moment Σ rᵢ × Fᵢ.
    Rotor geometry (angles, arm, spin) is the airframe's; k, c and K_d are parameters.
    """
    P = dict(zip(PARAM_NAMES, (prm[i] for i in range(len(PARAM_NAMES))), strict=True))
    vel = s[3:6]
    phi, theta, psi = s[6], s[7], s[8]
    rates = s[9:12]
    wrench = allocation_expr(af, P["k"] * omega**2, P["c"])
    T, tau = wrench[0], wrench[1:4]
    Omega = ca.dot(ca.DM(rotor_momentum_signs(af)), omega)
    R = rotation_zyx(phi, theta, psi, ca.sin, ca.cos)
    u = R.T @ (vel - wind)
    CdA = ca.vertcat(P["CdA_x"], P["CdA_y"], P["CdA_z"])
    F_drag = -0.5 * P["rho"] * CdA * ca.fabs(u) * u
    F_rotor, tau_rotor = ca.SX.zeros(3), ca.SX.zeros(3)
    for i, rotor in enumerate(af.rotors):
        a = math.radians(rotor.angle_deg)
        r = ca.DM([af.arm_length * math.cos(a), af.arm_length * math.sin(a), 0.0])
        u_hub = u + ca.cross(rates, r)
        F_i = -ca.fabs(omega[i]) * P["K_d"] * ca.vertcat(u_hub[0], u_hub[1], 0)
        F_rotor += F_i
        tau_rotor += ca.cross(r, F_i)
    tau = tau + tau_rotor
    acc = (R @ (ca.vertcat(0, 0, T) + F_drag + F_rotor)) / P["mass"] - ca.vertcat(0, 0, P["g"])
    I = ca.diag(ca.vertcat(P["Ix"], P["Iy"], P["Iz"]))
    h_rotor = ca.vertcat(0, 0, P["Jp"] * Omega)
    rates_dot = ca.solve(I, tau - ca.cross(rates, I @ rates) - ca.cross(rates, h_rotor))
    eul_dot = ca.vertcat(*euler_rates(phi, theta, rates[0], rates[1], rates[2], ca.sin, ca.cos))
    return ca.vertcat(vel, acc, eul_dot, rates_dot)


def plant_step_function(af: Airframe, dt: float) -> ca.Function:
    """One plant step of length dt: ``step(s[12], w_rotor[6], omega_cmd[6], wind[3], p) -> (s+, w+)``.

    The motor lag ω̇ = (sat(ω_cmd) - ω)/τ is linear and integrated exactly,
    ω(t) = ω_c + (ω₀ - ω_c) e^{-t/τ}; the rigid body is integrated with classical RK4,
    evaluating ω at each stage's time. τ = 0 gives an ideal motor. Wind is held over the step.
    """
    s = ca.SX.sym("s", 12)
    w0 = ca.SX.sym("w_rotor", 6)
    cmd = ca.SX.sym("omega_cmd", 6)
    wind = ca.SX.sym("wind", 3)
    prm = ca.SX.sym("p", len(PARAM_NAMES))
    tau = prm[PARAM_NAMES.index("tau_motor")]
    wmax = prm[PARAM_NAMES.index("omega_max")]
    wc = ca.fmin(ca.fmax(cmd, 0), wmax)
    tau_eff = ca.fmax(tau, 1e-9)

    def omega_at(t):
        return wc + (w0 - wc) * ca.exp(-t / tau_eff)

    def f(x, t):
        return truth_dynamics(af, x, omega_at(t), wind, prm)

    k1 = f(s, 0.0)
    k2 = f(s + dt / 2 * k1, dt / 2)
    k3 = f(s + dt / 2 * k2, dt / 2)
    k4 = f(s + dt * k3, dt)
    s_next = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("hexa_plant_step", [s, w0, cmd, wind, prm], [s_next, omega_at(dt)],
                       ["s", "w_rotor", "omega_cmd", "wind", "p"], ["s_next", "w_rotor_next"])


def truth_function(af: Airframe) -> ca.Function:
    """``truth(s[12], omega[6], wind[3], p) -> sdot[12]``, the continuous rigid-body dynamics."""
    s = ca.SX.sym("s", 12)
    om = ca.SX.sym("omega", 6)
    wind = ca.SX.sym("wind", 3)
    prm = ca.SX.sym("p", len(PARAM_NAMES))
    return ca.Function("truth", [s, om, wind, prm], [truth_dynamics(af, s, om, wind, prm)],
                       ["s", "omega", "wind", "p"], ["sdot"])
