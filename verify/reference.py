"""Float64 NumPy reference of the generated control law, written from the `Design` numbers.

It re-implements, independently of the templates, what DESIGN.md and the headers specify:
the four subsystem laws u = (K - γL) e with heading-frame horizontal errors, the feedback
linearisation with its tilt and thrust limits, and the mixer with PX4-priority
desaturation and the THR_MDL_FAC thrust curve. Alongside each value it propagates a
magnitude `scale` (the same expression with every term replaced by its absolute value),
which bounds float32 rounding in the C (Higham's running error analysis).
"""

from __future__ import annotations

import math

import numpy as np

from hexagen.model.vocabulary import SUBSYSTEM_NAMES as SUBSYSTEM_ORDER


def _wrap(a):
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


def controller(d: dict, gamma, x, ref: dict, omega_sum: float):
    """(wrench [T, τx, τy, τz], virtual inputs (z, ψ, θ, φ), scale of the wrench) in float64."""
    g, m = d["gravity"], d["mass"]
    Ix, Iy, Iz = d["inertia"]
    Jp = d["rotor_inertia"]
    X, VX, Y, VY, Z, VZ, TH, THD, PH, PHD, PS, PSD = (float(v) for v in x)
    c, s = math.cos(PS), math.sin(PS)
    ex, ey = X - ref["position"][0], Y - ref["position"][1]
    evx, evy = VX - ref["velocity"][0], VY - ref["velocity"][1]
    ax_w, ay_w, az = ref["acceleration"]
    ax, ay = c * ax_w + s * ay_w, -s * ax_w + c * ay_w
    e = np.array([c * ex + s * ey, c * evx + s * evy, -s * ex + c * ey, -s * evx + c * evy,
                  Z - ref["position"][2], VZ - ref["velocity"][2], TH - ax / g, THD,
                  PH + ay / g, PHD, _wrap(PS - ref["yaw"]), PSD - ref["yaw_rate"]])
    # magnitudes of the inputs each error is computed from
    se = np.array([
        abs(c) * (abs(X) + abs(ref["position"][0])) + abs(s) * (abs(Y) + abs(ref["position"][1])),
        abs(c) * (abs(VX) + abs(ref["velocity"][0])) + abs(s) * (abs(VY) + abs(ref["velocity"][1])),
        abs(s) * (abs(X) + abs(ref["position"][0])) + abs(c) * (abs(Y) + abs(ref["position"][1])),
        abs(s) * (abs(VX) + abs(ref["velocity"][0])) + abs(c) * (abs(VY) + abs(ref["velocity"][1])),
        abs(Z) + abs(ref["position"][2]), abs(VZ) + abs(ref["velocity"][2]),
        abs(TH) + (abs(ax_w) + abs(ay_w)) / g, abs(THD),
        abs(PH) + (abs(ax_w) + abs(ay_w)) / g, abs(PHD),
        abs(PS) + abs(ref["yaw"]) + 2 * math.pi, abs(PSD) + abs(ref["yaw_rate"]),
    ])
    u, su = {}, {}
    for name in SUBSYSTEM_ORDER:
        sub = next(q for q in d["subsystems"] if q["name"] == name)
        gm = float(gamma[SUBSYSTEM_ORDER.index(name)])
        gm = 0.0 if not gm > 0 else min(gm, sub["gamma_limit"])
        idx = sub["states"]
        K, L = np.array(sub["K"]), np.array(sub["L"])
        u[name] = float(K @ e[idx] - gm * (L @ e[idx]))
        su[name] = float(np.abs(K) @ se[idx] + gm * (np.abs(L) @ se[idx]))
    v = u["z"] + az
    tilt = min(max(math.cos(PH) * math.cos(TH), math.cos(d["max_tilt_rad"])), 1.0)
    T = min(max(m * (v + g) / tilt, 6 * d["rotor_thrust_min_n"]), 6 * d["rotor_thrust_max_n"])
    sT = m * (su["z"] + abs(az) + g) / tilt
    tau = np.array([Ix * u["phi"] - (Iy - Iz) * THD * PSD + Jp * THD * omega_sum,
                    Iy * u["theta"] - (Iz - Ix) * PHD * PSD - Jp * PHD * omega_sum,
                    Iz * u["psi"] - (Ix - Iy) * PHD * THD])
    stau = np.array([Ix * su["phi"] + abs(Iy - Iz) * abs(THD * PSD) + Jp * abs(THD * omega_sum),
                     Iy * su["theta"] + abs(Iz - Ix) * abs(PHD * PSD) + Jp * abs(PHD * omega_sum),
                     Iz * su["psi"] + abs(Ix - Iy) * abs(PHD * THD)])
    lim = np.array(d["torque_limit_nm"])
    tau = np.clip(tau, -lim, lim)
    wrench = np.array([T, *tau])
    return wrench, np.array([u[n] for n in SUBSYSTEM_ORDER]), np.array([sT, *stau])


def _interval(d, rp, s):
    dvec = np.array(d["allocation_pinv"])[:, 0]
    lo = np.max((d["rotor_thrust_min_n"] - s * rp) / dvec)
    hi = np.min((d["rotor_thrust_max_n"] - s * rp) / dvec)
    return lo, hi


def thrust_curve_inverse(rel: np.ndarray, fac: float) -> np.ndarray:
    """u with rel = fac u² + (1 - fac) u (PX4 THR_MDL_FAC), u in [0, 1]."""
    if fac == 0:
        return rel
    lin = 1 - fac
    return np.clip((-lin + np.sqrt(lin * lin + 4 * fac * rel)) / (2 * fac), 0, 1)


def mixer(d: dict, wrench):
    """(rotor thrusts, ω, commands in channel order, Ω, saturation flags) in float64."""
    Mp = np.array(d["allocation_pinv"])
    T, tx, ty, tz = (float(v) for v in wrench)
    rp = Mp[:, 1] * tx + Mp[:, 2] * ty
    yaw = Mp[:, 3] * tz
    flags = 0
    s = 1.0
    lo, hi = _interval(d, rp, s)
    if lo > hi:  # largest feasible fraction of roll/pitch, by bisection to double precision
        a, b = 0.0, 1.0
        for _ in range(60):
            mid = (a + b) / 2
            lo_m, hi_m = _interval(d, rp, mid)
            a, b = (mid, b) if lo_m <= hi_m else (a, mid)
        s = a
        lo, hi = _interval(d, rp, s)
        flags |= 1
    t = min(max(T, lo), hi)
    if t != T:
        flags |= 2
    f = t * Mp[:, 0] + s * rp
    room = [1.0]
    for fi, yi in zip(f, yaw, strict=True):
        if yi > 0 and fi + yi > d["rotor_thrust_max_n"]:
            room.append((d["rotor_thrust_max_n"] - fi) / yi)
        elif yi < 0 and fi + yi < d["rotor_thrust_min_n"]:
            room.append((d["rotor_thrust_min_n"] - fi) / yi)
    y = max(min(room), 0.0)
    if y < 1:
        flags |= 4
    f = np.clip(f + y * yaw, d["rotor_thrust_min_n"], d["rotor_thrust_max_n"])
    omega = np.sqrt(f / d["thrust_coefficient"])
    cmd_rotor = thrust_curve_inverse(f / d["rotor_thrust_max_n"], d["thrust_model_factor"])
    cmd = np.empty(6)
    cmd[np.array(d["rotor_channels"]) - 1] = cmd_rotor
    return f, omega, cmd, float(np.dot(d["rotor_momentum_signs"], omega)), flags
