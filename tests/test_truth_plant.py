"""The truth plant's dynamics, re-derived in SymPy, and its discrete step's basic physics.

SymPy builds R from elementary rotations, the Euler-rate map by inverting the body-rate
matrix W (ω_b = W η̇), Euler's equations with cross products, and drag from the relative
wind. CasADi's expression and Jacobians must agree to 1e-12 (absolute on entries of order
1..1e3, a few ulps of double at most).
"""

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from hexagen.model.truth_plant import PARAM_NAMES, default_params, truth_function


def sympy_truth(af):
    s = sp.Matrix(sp.symbols("px py pz vx vy vz phi theta psi p q r", real=True))
    om = sp.Matrix(sp.symbols("w1:7", real=True))
    wind = sp.Matrix(sp.symbols("wx wy wz", real=True))
    P = dict(zip(PARAM_NAMES, sp.symbols(" ".join(PARAM_NAMES), real=True), strict=True))
    phi, th, ps = s[6], s[7], s[8]
    R = sp.rot_axis3(ps).T * sp.rot_axis2(th).T * sp.rot_axis1(phi).T
    f = [P["k"] * w**2 for w in om]
    torque = sp.zeros(3, 1)
    Omega = 0
    for i, rotor in enumerate(af.rotors):
        a = sp.rad(sp.Float(rotor.angle_deg, 17))
        r = sp.Matrix([af.arm_length * sp.cos(a), af.arm_length * sp.sin(a), 0])
        torque += r.cross(sp.Matrix([0, 0, f[i]])) + sp.Matrix([0, 0, rotor.spin_sign * P["c"] * f[i]])
        Omega += (1 if rotor.spin == "ccw" else -1) * om[i]
    u = R.T * (sp.Matrix(s[3:6]) - wind)
    CdA = [P["CdA_x"], P["CdA_y"], P["CdA_z"]]
    Fd = sp.Matrix([-P["rho"] * CdA[j] * sp.Abs(u[j]) * u[j] / 2 for j in range(3)])
    # rotor drag: the hub's air velocity u + ω_b × r projected on the rotor plane (I - ẑẑᵀ)
    wb = sp.Matrix(s[9:12])
    Pz = sp.diag(1, 1, 0)
    Fr = sp.zeros(3, 1)
    for i, rotor in enumerate(af.rotors):
        a = sp.rad(sp.Float(rotor.angle_deg, 17))
        r = sp.Matrix([af.arm_length * sp.cos(a), af.arm_length * sp.sin(a), 0])
        Fi = -sp.Abs(om[i]) * P["K_d"] * Pz * (u + wb.cross(r))
        Fr += Fi
        torque += r.cross(Fi)
    acc = R * (sp.Matrix([0, 0, sum(f)]) + Fd + Fr) / P["mass"] - sp.Matrix([0, 0, P["g"]])
    W = sp.Matrix([[1, 0, -sp.sin(th)],
                   [0, sp.cos(phi), sp.sin(phi) * sp.cos(th)],
                   [0, -sp.sin(phi), sp.cos(phi) * sp.cos(th)]])
    eul_dot = W.inv() * wb
    I = sp.diag(P["Ix"], P["Iy"], P["Iz"])
    wdot = I.inv() * (torque - wb.cross(I * wb) - wb.cross(sp.Matrix([0, 0, P["Jp"] * Omega])))
    sdot = sp.Matrix([*s[3:6], *acc, *eul_dot, *wdot])
    return s, om, wind, sp.Matrix(list(P.values())), sdot


@pytest.mark.parametrize("name", ["s550", "typhoon-h480"])
def test_truth_plant_matches_sympy(airframes, name):
    af = airframes[name]
    s, om, wind, prm, sdot = sympy_truth(af)
    args = (s, om, wind, prm)
    f_sym = sp.lambdify(args, sdot, "numpy")
    J_sym = [sp.lambdify(args, sdot.jacobian(v), "numpy") for v in (s, om, wind)]
    F = truth_function(af)
    S, O, Wd, Pp = (ca.SX.sym(n, k) for n, k in (("s", 12), ("o", 6), ("w", 3), ("p", len(PARAM_NAMES))))
    e = F(S, O, Wd, Pp)
    J = ca.Function("J", [S, O, Wd, Pp], [e, ca.jacobian(e, S), ca.jacobian(e, O), ca.jacobian(e, Wd)])
    rng = np.random.default_rng(3)
    p0 = default_params(af)
    hover = (np.zeros(12), np.full(6, np.sqrt(af.mass * af.gravity / (6 * af.thrust_coefficient))),
             np.zeros(3), p0)
    points = [hover]
    for _ in range(20):
        x = np.concatenate([rng.uniform(-5, 5, 6), rng.uniform(-1.2, 1.2, 3), rng.uniform(-3, 3, 3)])
        x[7] = rng.uniform(-1.2, 1.2)  # θ away from ±π/2
        points.append((x, rng.uniform(100, 900, 6), rng.uniform(-6, 6, 3), p0 * rng.uniform(0.7, 1.3, p0.size)))
    for x, w, wi, p in points:
        got = [np.array(M) for M in J(x, w, wi, p)]
        want = [np.array(f_sym(x, w, wi, p), dtype=float)] + [np.array(j(x, w, wi, p), dtype=float) for j in J_sym]
        for g, wv in zip(got, want, strict=True):
            np.testing.assert_allclose(g, wv, rtol=1e-12, atol=1e-12)
