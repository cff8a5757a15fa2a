"""Float64 running-error reference of the controller step with its integrator (`step`), used by the
integrator tests; the independent reference of everything else is verify/oracle/reference.py.

Float64 NumPy reference of the generated control law, written from the `Design` numbers.

It re-implements, independently of the templates, what the headers specify: the four
subsystem laws u = (K - γL) e (+ the integral action) with heading-frame horizontal errors,
the feedback linearisation with its tilt and thrust limits, the integrator update with its
conditional integration and limit, and the mixer with PX4-priority desaturation, its
directional saturation flags and the THR_MDL_FAC thrust curve. Alongside each value it propagates a
magnitude `scale` (the same expression with every term replaced by its absolute value),
which bounds float32 rounding in the C (Higham's running error analysis).
"""

from __future__ import annotations

import math

import numpy as np

from hexagen.model.vocabulary import SUBSYSTEM_NAMES as SUBSYSTEM_ORDER


def _wrap(a):
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


SAT = {"thrust_high": 0x8, "thrust_low": 0x10, "roll_pos": 0x20, "roll_neg": 0x40, "pitch_pos": 0x80,
       "pitch_neg": 0x100, "yaw_pos": 0x200, "yaw_neg": 0x400}
"""The directional saturation flags (hexa_common.h)."""

AXIS = {"phi": ("roll", 0), "theta": ("pitch", 1), "psi": ("yaw", 2)}


def controller(d: dict, gamma, x, ref: dict, omega_sum: float):
    """(wrench [T, τx, τy, τz], virtual inputs (z, ψ, θ, φ), scale of the wrench) in float64,
    with a zero integrator."""
    r = step(d, gamma, x, ref, omega_sum, np.zeros(4), 0)
    return r["wrench"], r["u"], r["scale"]


def step(d: dict, gamma, x, ref: dict, omega_sum: float, action, mixer_saturation: int) -> dict:
    """One controller step with integrator `action` (z, ψ, θ, φ): wrench, u, scale, the new
    action, its scale, and `margin`: per subsystem the smallest distance (relative to its
    scale) of a quantity whose sign decides the anti-windup branch; a float32 result may take
    the other branch only where that margin is within rounding."""
    g, m = d["gravity"], d["mass"]
    Ix, Iy, Iz = d["inertia"]
    Jp = d["rotor_inertia"]
    X, VX, Y, VY, Z, VZ, TH, THD, PH, PHD, PS, PSD = (float(v) for v in x)
    c, s = math.cos(PS), math.sin(PS)
    ex, ey = X - ref["position"][0], Y - ref["position"][1]
    pe_limit = d.get("position_error_limit_m", 0.0)
    pe_norm = math.hypot(ex, ey)
    position_limited = pe_limit > 0 and pe_norm > pe_limit
    closing = 0.0
    if position_limited:  # held (x and y do not integrate) while closing at the hold speed or faster
        closing = -(ex * (VX - ref["velocity"][0]) + ey * (VY - ref["velocity"][1])) / pe_norm
        ex, ey = ex * pe_limit / pe_norm, ey * pe_limit / pe_norm
    hold_speed = d.get("position_hold_speed_mps", 0.0)
    position_held = position_limited and closing >= hold_speed
    s_closing = abs(X) + abs(Y) + abs(VX) + abs(VY) + sum(map(abs, ref["velocity"][:2])) + hold_speed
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
    u, su, gms = {}, {}, {}
    for j, name in enumerate(SUBSYSTEM_ORDER):
        sub = next(q for q in d["subsystems"] if q["name"] == name)
        gm = float(gamma[j])
        gm = 0.0 if not gm > 0 else min(gm, sub["gamma_limit"])
        gms[name] = gm
        idx = sub["states"]
        n = len(idx)
        K, L = np.array(sub["K"][:n]), np.array(sub["L"][:n])  # the plant part of [e; ξ]
        a = float(action[j]) if sub["integral"] else 0.0
        u[name] = float(K @ e[idx] - gm * (L @ e[idx])) + a
        su[name] = float(np.abs(K) @ se[idx] + gm * (np.abs(L) @ se[idx])) + abs(a)
    v = u["z"] + az
    c = math.cos(PH) * math.cos(TH)
    tilt = min(max(c, math.cos(d["max_tilt_rad"])), 1.0)
    T_raw = m * (v + g) / tilt
    T = min(max(T_raw, 6 * d["rotor_thrust_min_n"]), 6 * d["rotor_thrust_max_n"])
    sT = m * (su["z"] + abs(az) + g) / tilt
    tau = np.array([Ix * u["phi"] - (Iy - Iz) * THD * PSD + Jp * THD * omega_sum,
                    Iy * u["theta"] - (Iz - Ix) * PHD * PSD - Jp * PHD * omega_sum,
                    Iz * u["psi"] - (Ix - Iy) * PHD * THD])
    stau = np.array([Ix * su["phi"] + abs(Iy - Iz) * abs(THD * PSD) + Jp * abs(THD * omega_sum),
                     Iy * su["theta"] + abs(Iz - Ix) * abs(PHD * PSD) + Jp * abs(PHD * omega_sum),
                     Iz * su["psi"] + abs(Ix - Iy) * abs(PHD * THD)])
    lim = np.array(d["torque_limit_nm"])
    tau_raw = tau
    tau = np.clip(tau, -lim, lim)
    wrench = np.array([T, *tau])
    # integral action: delta = (K_i - γ L_i)(a·e + b u), held back toward a saturated output
    new, snew, margin = np.array(action, dtype=float), np.zeros(4), np.full(4, np.inf)
    for j, name in enumerate(SUBSYSTEM_ORDER):
        sub = next(q for q in d["subsystems"] if q["name"] == name)
        it = sub["integral"]
        if not it:
            continue
        idx, n, gm = sub["states"], len(sub["states"]), gms[name]
        gain = sub["K"][n] - gm * sub["L"][n]
        upd = np.array(it["update_state"])
        delta = gain * (float(upd @ e[idx]) + it["update_input"] * u[name])
        sdelta = abs(gain) * (float(np.abs(upd) @ se[idx]) + abs(it["update_input"]) * su[name])
        if name == "z":
            pos = [(T_raw - 6 * d["rotor_thrust_max_n"], sT), (math.cos(d["max_tilt_rad"]) - c, 1.0)]
            neg = [(6 * d["rotor_thrust_min_n"] - T_raw, sT)]
            pos_sat = T_raw > 6 * d["rotor_thrust_max_n"] or c < math.cos(d["max_tilt_rad"]) or \
                bool(mixer_saturation & SAT["thrust_high"])
            neg_sat = T_raw < 6 * d["rotor_thrust_min_n"] or bool(mixer_saturation & SAT["thrust_low"])
        else:
            ax, i = AXIS[name]
            pos = [(tau_raw[i] - lim[i], stau[i])]
            neg = [(-lim[i] - tau_raw[i], stau[i])]
            held = position_held and name in ("theta", "phi")
            pos_sat = tau_raw[i] > lim[i] or bool(mixer_saturation & SAT[f"{ax}_pos"]) or held
            neg_sat = tau_raw[i] < -lim[i] or bool(mixer_saturation & SAT[f"{ax}_neg"]) or held
            if pe_limit > 0 and name in ("theta", "phi"):
                pos.append((pe_norm - pe_limit, pe_norm + pe_limit))
                if position_limited:
                    pos.append((closing - hold_speed, s_closing))
        limit = it["limit_fraction"] * it["authority"]
        if it["tilt_state"] is not None:
            t_ = it["tilt_state"]
            limit *= abs(sub["K"][t_] - gm * sub["L"][t_])
        a0 = float(action[j])
        if (delta > 0 and pos_sat) or (delta < 0 and neg_sat):
            nxt = a0
        else:
            nxt = min(max(a0 + delta, min(-limit, a0)), max(limit, a0))
        new[j] = nxt
        snew[j] = abs(a0) + sdelta + limit
        rel = [abs(delta) / max(sdelta, 1e-300)]
        rel += [abs(q) / max(sc, 1e-300) for q, sc in pos + neg]
        rel += [abs(abs(a0 + delta) - limit) / max(snew[j], 1e-300)]
        margin[j] = min(rel)
    return {"wrench": wrench, "u": np.array([u[n] for n in SUBSYSTEM_ORDER]), "scale": np.array([sT, *stau]),
            "action": new, "action_scale": snew, "margin": margin}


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
    if flags & 1:
        flags |= SAT["roll_pos"] if tx > 0 else SAT["roll_neg"] if tx < 0 else 0
        flags |= SAT["pitch_pos"] if ty > 0 else SAT["pitch_neg"] if ty < 0 else 0
    t = min(max(T, lo), hi)
    if t != T:
        flags |= 2 | (SAT["thrust_low"] if lo > T else SAT["thrust_high"])
    f = t * Mp[:, 0] + s * rp
    room = [1.0]
    for fi, yi in zip(f, yaw, strict=True):
        if yi > 0 and fi + yi > d["rotor_thrust_max_n"]:
            room.append((d["rotor_thrust_max_n"] - fi) / yi)
        elif yi < 0 and fi + yi < d["rotor_thrust_min_n"]:
            room.append((d["rotor_thrust_min_n"] - fi) / yi)
    y = max(min(room), 0.0)
    if y < 1:
        flags |= 4 | (SAT["yaw_pos"] if tz > 0 else SAT["yaw_neg"])
    f = np.clip(f + y * yaw, d["rotor_thrust_min_n"], d["rotor_thrust_max_n"])
    omega = np.sqrt(f / d["thrust_coefficient"])
    cmd_rotor = thrust_curve_inverse(f / d["rotor_thrust_max_n"], d["thrust_model_factor"])
    cmd = np.empty(6)
    cmd[np.array(d["rotor_channels"]) - 1] = cmd_rotor
    return f, omega, cmd, float(np.dot(d["rotor_momentum_signs"], omega)), flags
