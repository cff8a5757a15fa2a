"""The controller + mixer law as one CasADi expression, for the benchmark's comparison with
C emitted by CasADi's own `Function.generate` (double and float).

Same numbers (the `Design`), same semantics as the generated C on the unsaturated and the
saturated paths: heading-frame errors, u = K e - γ L e, tilt-limited feedback linearisation
and output clamps, then M⁺ with the priority desaturation, whose largest feasible roll/pitch
fraction is written in closed form (pairwise rotor constraints) instead of by bisection.
Benchmark use only; the equivalence tests use `reference`.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np

SUBSYSTEMS = ("z", "psi", "theta", "phi")


def law_function(d: dict, name: str = "hexa_casadi_law") -> ca.Function:
    """``name(x[12], ref[11], Omega, gamma[4]) -> (f[6], command[6])`` for `Design` d (as a
    dict); ref = [position 3, velocity 3, acceleration 3, yaw, yaw rate]."""
    x = ca.SX.sym("x", 12)
    ref = ca.SX.sym("ref", 11)
    om = ca.SX.sym("Omega")
    gam = ca.SX.sym("gamma", 4)
    g, m = d["gravity"], d["mass"]
    Ix, Iy, Iz = d["inertia"]
    Jp = d["rotor_inertia"]
    c, s = ca.cos(x[10]), ca.sin(x[10])
    ex, ey = x[0] - ref[0], x[2] - ref[1]
    evx, evy = x[1] - ref[3], x[3] - ref[4]
    ax, ay = c * ref[6] + s * ref[7], -s * ref[6] + c * ref[7]
    dpsi = x[10] - ref[9]
    e = ca.vertcat(c * ex + s * ey, c * evx + s * evy, -s * ex + c * ey, -s * evx + c * evy,
                   x[4] - ref[2], x[5] - ref[5], x[6] - ax / g, x[7], x[8] + ay / g, x[9],
                   dpsi - 2 * math.pi * ca.floor((dpsi + math.pi) / (2 * math.pi)), x[11] - ref[10])
    u = {}
    for i, sname in enumerate(SUBSYSTEMS):
        sub = next(q for q in d["subsystems"] if q["name"] == sname)
        gi = ca.if_else(gam[i] > 0, ca.fmin(gam[i], sub["gamma_limit"]), 0)
        ei = ca.vertcat(*[e[k] for k in sub["states"]])
        u[sname] = ca.dot(ca.DM(sub["K"]), ei) - gi * ca.dot(ca.DM(sub["L"]), ei)
    tilt = ca.fmin(ca.fmax(ca.cos(x[8]) * ca.cos(x[6]), math.cos(d["max_tilt_rad"])), 1)
    T = ca.fmin(ca.fmax(m * (u["z"] + ref[8] + g) / tilt, d["total_thrust_min_n"]), d["total_thrust_max_n"])
    p, q, r = x[9], x[7], x[11]
    lim = d["torque_limit_nm"]
    tau = [Ix * u["phi"] - (Iy - Iz) * q * r + Jp * q * om,
           Iy * u["theta"] - (Iz - Ix) * p * r - Jp * p * om,
           Iz * u["psi"] - (Ix - Iy) * p * q]
    tau = [ca.fmin(ca.fmax(t, -lm), lm) for t, lm in zip(tau, lim, strict=True)]

    P = np.array(d["allocation_pinv"])
    fmin, fmax = d["rotor_thrust_min_n"], d["rotor_thrust_max_n"]
    dv = P[:, 0]
    rp = [P[i, 1] * tau[0] + P[i, 2] * tau[1] for i in range(6)]
    yv = [P[i, 3] * tau[2] for i in range(6)]
    s_max = 1
    for i in range(6):
        for j in range(6):
            if i != j:
                a = rp[j] / dv[j] - rp[i] / dv[i]
                cij = fmax / dv[j] - fmin / dv[i]
                s_max = ca.fmin(s_max, ca.if_else(a > 0, cij / a, 1))
    lo = ca.mmax(ca.vertcat(*[(fmin - s_max * rp[i]) / dv[i] for i in range(6)]))
    hi = ca.mmin(ca.vertcat(*[(fmax - s_max * rp[i]) / dv[i] for i in range(6)]))
    t = ca.fmin(ca.fmax(T, lo), hi)
    f = [t * dv[i] + s_max * rp[i] for i in range(6)]
    y = 1
    for i in range(6):
        room = ca.if_else(yv[i] > 0, (fmax - f[i]) / yv[i], ca.if_else(yv[i] < 0, (fmin - f[i]) / yv[i], 1))
        y = ca.fmin(y, room)
    y = ca.fmax(y, 0)
    f = [ca.fmin(ca.fmax(f[i] + y * yv[i], fmin), fmax) for i in range(6)]
    fac = d["thrust_model_factor"]
    cmd = [None] * 6
    for i, ch in enumerate(d["rotor_channels"]):
        rel = f[i] / fmax
        cmd[ch - 1] = rel if fac == 0 else ca.fmin(ca.fmax(
            (-(1 - fac) + ca.sqrt((1 - fac) ** 2 + 4 * fac * rel)) / (2 * fac), 0), 1)
    return ca.Function(name, [x, ref, om, gam], [ca.vertcat(*f), ca.vertcat(*cmd)],
                       ["x", "ref", "Omega", "gamma"], ["f", "command"])


def generate(d: dict, out: Path, real: str) -> Path:
    """C of `law_function(d)` by CasADi's code generator with casadi_real = `real` ("double" or
    "float"); returns the .c file."""
    out.mkdir(parents=True, exist_ok=True)
    name = f"hexa_casadi_law_{real}"
    gen = ca.CodeGenerator(f"{name}.c", {"casadi_real": real, "with_header": True})
    gen.add(law_function(d, name))
    gen.generate(str(out) + "/")
    return out / f"{name}.c"
