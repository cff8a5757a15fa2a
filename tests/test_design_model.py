"""The design model and its linearisation, re-derived independently in SymPy.

SymPy builds R from elementary rotations, the rotational dynamics from Euler's equations
with vector cross products, and the feedback linearisation by solving for the wrench; then
differentiates. CasADi's Jacobians must agree to 1e-12 (both are exact derivatives of the
same function evaluated in double precision; 1e-12 leaves room for a few ulps on entries
of order 10).
"""

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from hexagen.codegen.linearise import linearise_at_hover
from hexagen.model.design_model import design_functions


def sympy_design_model(af):
    x = sp.Matrix(sp.symbols("x1:13", real=True))
    w = sp.Matrix(sp.symbols("v a_th a_ph a_ps", real=True))
    Om = sp.Symbol("Omega", real=True)
    m, g, Jp = sp.Float(af.mass, 17), sp.Float(af.gravity, 17), sp.Float(af.rotor_inertia, 17)
    Ix, Iy, Iz = (sp.Float(i, 17) for i in af.inertia)
    th, thd, ph, phd, ps, psd = x[6], x[7], x[8], x[9], x[10], x[11]
    Rx = sp.rot_axis1(ph).T  # sympy's rot_axis* are passive (transposed) rotations
    Ry = sp.rot_axis2(th).T
    Rz = sp.rot_axis3(ps).T
    T, tx, ty, tz = sp.symbols("T tx ty tz", real=True)
    acc = (Rz * Ry * Rx) * sp.Matrix([0, 0, T]) / m - sp.Matrix([0, 0, g])
    I = sp.diag(Ix, Iy, Iz)
    om = sp.Matrix([phd, thd, psd])  # Euler rates used as body rates (paper's simplification)
    omdot = I.inv() * (sp.Matrix([tx, ty, tz]) - om.cross(I * om) - om.cross(sp.Matrix([0, 0, Jp * Om])))
    # Feedback linearisation: solve z'' = v and angular accelerations = commands for the wrench.
    sol = sp.solve([acc[2] - w[0], omdot[1] - w[1], omdot[0] - w[2], omdot[2] - w[3]],
                   [T, ty, tx, tz], dict=True)[0]
    acc_cl = acc.subs(sol)
    f = sp.Matrix([x[1], acc_cl[0], x[3], acc_cl[1], x[5], acc_cl[2],
                   thd, w[1], phd, w[2], psd, w[3]])
    return x, w, Om, f


@pytest.mark.parametrize("name", ["paper-sim", "typhoon-h480"])
def test_jacobian_matches_sympy(airframes, name):
    af = airframes[name]
    x, w, Om, f = sympy_design_model(af)
    Jx = sp.lambdify((x, w, Om), f.jacobian(x), "numpy")
    Jw = sp.lambdify((x, w, Om), f.jacobian(w), "numpy")
    lin = design_functions(af)["linearised"]
    X = ca.SX.sym("x", 12)
    W = ca.SX.sym("w", 4)
    O = ca.SX.sym("O")
    J = ca.Function("J", [X, W, O], [ca.jacobian(lin(X, W, O), X), ca.jacobian(lin(X, W, O), W)])
    rng = np.random.default_rng(1)
    points = [(np.zeros(12), np.zeros(4), 0.0)]
    for _ in range(20):
        xs = rng.uniform(-0.6, 0.6, 12)
        points.append((xs, rng.uniform(-3, 3, 4), float(rng.uniform(-500, 500))))
    for xs, ws, om in points:
        Ax, Bw = (np.array(M) for M in J(xs, ws, om))
        np.testing.assert_allclose(Ax, np.array(Jx(xs, ws, om), dtype=float), rtol=0, atol=1e-12)
        np.testing.assert_allclose(Bw, np.array(Jw(xs, ws, om), dtype=float), rtol=0, atol=1e-12)


def test_continuous_linearisation_at_hover(airframes):
    """At hover: double integrators, ẍ = g θ and ÿ = -g φ (docs/design.md conventions)."""
    af = airframes["s550"]
    A, B = linearise_at_hover(af)
    A_ref = np.zeros((12, 12))
    for i in range(0, 12, 2):
        A_ref[i, i + 1] = 1
    A_ref[1, 6] = af.gravity
    A_ref[3, 8] = -af.gravity
    B_ref = np.zeros((12, 4))
    B_ref[5, 0] = B_ref[7, 1] = B_ref[9, 2] = B_ref[11, 3] = 1
    np.testing.assert_array_equal(A, A_ref)
    np.testing.assert_array_equal(B, B_ref)


def test_feedback_linearisation_inverts_dynamics(airframes):
    """dynamics(x, FL(x, w)) gives z'' = v and angular accelerations = w at arbitrary states."""
    af = airframes["s550"]
    F = design_functions(af)
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = rng.uniform(-0.5, 0.5, 12)
        w = rng.uniform(-5, 5, 4)
        om = rng.uniform(-2000, 2000)
        xd = np.array(F["dynamics"](x, F["feedback_linearisation"](x, w, om), om)).ravel()
        np.testing.assert_allclose(xd[[5, 7, 9, 11]], w, rtol=0, atol=1e-10)
