"""Integral action in the design: the augmented system [e; ξ] against matrices written from the
mathematics, its DARE against the independent Hamiltonian solution, its γ range, and the
design with integral action off what it was before integral action existed."""

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm
from test_riccati import hamiltonian_dare

from conftest import ROOT
from hexagen.codegen.design import build_design
from hexagen.codegen.riccati import spectral_radius
from hexagen.model.airframe import Tuning

BEFORE = json.loads((ROOT / "tests/data/gains-before-integral.json").read_text())
"""Every design number of the shipped airframes as computed at commit ab9a355, before
integral action was added (float repr of LAPACK's float64 results on that machine)."""

BEFORE_RTOL = 1e-10
"""The recording is LAPACK's float64 solution on one BLAS kernel; the design now publishes the
exact solution correctly rounded (docs/design.md, "Reproducible numbers"). LAPACK's forward
error, measured as the spread over five OpenBLAS kernels and against the exact value, is at
most 2e-12 relative (P, L, γ_max of s550; X, K below 1e-12); 1e-10 leaves a factor of 50 above
it and is still 10⁴ below what any change of the design's meaning moves (a Q or R entry changed
in its 6th digit moves K by 1e-6)."""

EXACT_KEYS = {"Q", "R", "gamma_limit"}
"""Compared bit for bit: the airframe's weights, and γ_limit, which the C holds (a float32)."""


@pytest.mark.parametrize("name", ["paper-sim", "s550", "typhoon-h480"])
def test_integral_off_is_what_it_was(designs, name):
    for s in designs[name].subsystems:
        assert s.integral is None
        for key, want in BEFORE[name][s.name].items():
            got = getattr(s, key)
            if key in EXACT_KEYS:
                assert got == want, (s.name, key)
            else:
                np.testing.assert_allclose(got, want, rtol=BEFORE_RTOL, atol=0, err_msg=f"{s.name}.{key}")


def test_s550_integral_shares_the_plant_part(designs):
    """Same vehicle: the discrete plant block of each augmented system is s550's; z and psi keep
    the paper's Q, R and γ, x-theta and y-phi the paper's γ (their weights are hexagen's)."""
    for s, p in zip(designs["s550-integral"].subsystems, designs["s550"].subsystems, strict=True):
        n = len(p.states)
        assert np.array_equal(np.array(s.A)[:n, :n], np.array(p.A))
        assert np.array_equal(np.array(s.B)[:n], np.array(p.B))
        assert s.gamma == p.gamma
        if s.name in ("z", "psi"):
            assert np.array_equal(np.array(s.Q)[:n, :n], np.array(p.Q)) and s.R == p.R


def continuous_augmented(name, g):
    """The paper's linearised subsystems (eq 8) with ξ̇ = tracked output, written by hand."""
    if name in ("z", "psi"):
        A = np.array([[0, 1, 0], [0, 0, 0], [1, 0, 0.0]])
        B = np.array([[0], [1], [0.0]])
    else:
        s = 1 if name == "theta" else -1  # ẍ = g θ, ÿ = -g φ
        A = np.zeros((5, 5))
        A[0, 1], A[1, 2], A[2, 3], A[4, 0] = 1, s * g, 1, 1
        B = np.array([[0], [0], [0], [1], [0.0]])
    return A, B


@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_augmented_matrices_from_the_mathematics(airframes, method):
    af = replace(airframes["s550-integral"], discretisation=method)
    d = build_design(af)
    h = af.h
    for s in d.subsystems:
        Ac, Bc = continuous_augmented(s.name, af.gravity)
        n = Ac.shape[0]
        if method == "euler":
            Ad, Bd = np.eye(n) + h * Ac, h * Bc
        else:
            M = np.zeros((n + 1, n + 1))
            M[:n, :n], M[:n, n:] = Ac, Bc
            E = expm(h * M)
            Ad, Bd = E[:n, :n], E[:n, n:]
        np.testing.assert_allclose(s.A, Ad, rtol=0, atol=1e-14, err_msg=s.name)
        np.testing.assert_allclose(s.B, Bd, rtol=0, atol=1e-14, err_msg=s.name)
        assert s.integral["update_state"] == s.A[-1][:-1] and s.integral["update_input"] == s.B[-1][0]
        q = af.tunings[s.name].integral
        assert s.Q[-1][-1] == q and not np.any(np.array(s.Q)[-1, :-1])


@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_augmented_dare_against_hamiltonian(airframes, method):
    d = build_design(replace(airframes["s550-integral"], discretisation=method))
    for s in d.subsystems:
        A, B, Q, R = (np.array(M) for M in (s.A, s.B, s.Q, s.R))
        X = hamiltonian_dare(A, B, Q, R)
        np.testing.assert_allclose(s.X, X, rtol=1e-6, err_msg=s.name)
        K = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)[0]
        np.testing.assert_allclose(s.K, K, rtol=1e-6, err_msg=s.name)
        Abar = A + B @ np.array([s.K])
        P = np.array(s.P)
        assert np.linalg.norm(Abar.T @ P @ Abar - P + Q) <= 1e-9 * np.linalg.norm(P)
        np.testing.assert_allclose(s.L, (B.T @ P @ Abar)[0], rtol=1e-12)
        gm = s.gamma_max
        assert spectral_radius(A + B @ (np.array([s.K]) - gm * (1 - 1e-9) * np.array([s.L]))) < 1
        assert spectral_radius(A + B @ (np.array([s.K]) - gm * (1 + 1e-9) * np.array([s.L]))) >= 1
        assert 0 <= s.gamma < gm and s.rho_robust < 1


def test_integral_removes_a_constant_input_disturbance(designs):
    """Linear check of what integral action is for: with u = (K - γL) x + d, d constant, the
    closed loop settles with zero tracked-output error (the PD-like law keeps an offset)."""
    for s, p in zip(designs["s550-integral"].subsystems, designs["s550"].subsystems, strict=True):
        for sub, has_integral in ((s, True), (p, False)):
            A, B = np.array(sub.A), np.array(sub.B)
            Acl = A + B @ np.array([sub.robust_gain])
            x_ss = np.linalg.solve(np.eye(len(A)) - Acl, B[:, 0] * 1.0)
            if has_integral:
                assert abs(x_ss[0]) < 1e-9, s.name
            else:
                assert abs(x_ss[0]) > 1e-3, s.name


def test_integral_weight_changes_the_design(airframes):
    af = airframes["s550"]
    t = dict(af.tunings)
    t["z"] = Tuning(t["z"].Q, t["z"].R, t["z"].gamma, 5.0, 1.0)
    z5 = build_design(replace(af, tunings=t)).subsystem("z")
    t["z"] = Tuning(t["z"].Q, t["z"].R, t["z"].gamma, 500.0, 1.0)
    z500 = build_design(replace(af, tunings=t)).subsystem("z")
    assert abs(z500.K[2]) > abs(z5.K[2]) > 0  # a heavier integral weight, a stronger integrator


def test_integrator_limit_rule(designs, airframes):
    """The documented rule, from the airframe's own numbers: z: integral_limit x the smaller of
    the vertical acceleration the rotors can add (6 f_max/m - g) or remove (g - 6 f_min/m);
    psi: x the largest yaw torque (three rotors of one spin at f_max, c f each, the others at
    f_min) over Iz; x-theta, y-phi: x the maximum tilt (rad)."""
    af = airframes["s550-integral"]
    d = designs["s550-integral"]
    t = af.tunings
    z = min(6 * af.thrust_max / af.mass - af.gravity, af.gravity - 6 * af.thrust_min / af.mass)
    assert d.subsystem("z").integral["limit"] == pytest.approx(t["z"].integral_limit * z, rel=1e-12)
    yaw = af.yaw_coefficient * 3 * (af.thrust_max - af.thrust_min)
    assert d.subsystem("psi").integral["limit"] == pytest.approx(t["psi"].integral_limit * yaw / af.inertia[2],
                                                                 rel=1e-9)
    for name in ("theta", "phi"):
        s = d.subsystem(name)
        assert s.integral["limit"] == pytest.approx(t[name].integral_limit * np.radians(af.max_tilt_deg), rel=1e-12)
        assert s.state_names[s.integral["tilt_state"]] == name


def test_far_step_analysis_scales_with_the_limit():
    """The limited loop is positively homogeneous in (state, limit, hold speed): a step of 30
    limits flown here with the limit written out (ℓ = 0.37 m, the hold speed scaled with it; a
    loop of this test's own) peaks at ℓ times what the design's unit-limit analysis gives; the
    hold speed is half the slower loop's cruise speed |K - γL|_x ℓ / |K - γL|_v; and
    s550-integral's 0.6 m is admissible."""
    from hexagen.codegen.design import build_design, clipped_step
    from hexagen.model.airframe import load_airframe

    d = build_design(load_airframe("s550-integral"))  # in the body: a design that refuses fails here
    cruise = min(abs(d.subsystem(n).robust_gain[0] / d.subsystem(n).robust_gain[1]) for n in ("theta", "phi"))
    assert d.position_hold_speed_mps == pytest.approx(0.5 * 0.6 * cruise, rel=1e-12)
    unit_hold = d.position_hold_speed_mps / 0.6
    for name in ("theta", "phi"):
        sub = d.subsystem(name)
        A, B, G = np.array(sub.A), np.array(sub.B)[:, 0], np.array(sub.robust_gain)
        ell, x = 0.37, np.zeros(5)
        x[0] = 30 * ell
        peak, held_steps, integrating_steps = 0.0, 0, 0
        for _ in range(20000):
            e = x.copy()
            limited = abs(e[0]) > ell
            if limited:
                e[0] = np.sign(e[0]) * ell
            u = G @ e
            closing = -np.sign(x[0]) * x[1]
            held = limited and closing >= unit_hold * ell
            xi = x[4]
            x = A @ x + B * u
            x[4] = xi if held else A[4] @ e + B[4] * u
            held_steps += held
            integrating_steps += limited and not held
            peak = max(peak, abs(x[2]))
        assert held_steps > 1000 and integrating_steps > 10  # both branches are flown
        unit = clipped_step(sub, 30.0, unit_hold)["peak_angle"]
        assert peak == pytest.approx(ell * unit, rel=1e-9)
        q = d.position_error_step[name]
        assert q["peak_tilt_deg"] == pytest.approx(np.degrees(q["peak_tilt_rad_per_m"] * 0.6), rel=1e-12)
        assert q["peak_tilt_deg"] < d.max_tilt_deg and q["admissible_limit_m"] > 0.6
    s550 = build_design(load_airframe("s550"))
    assert s550.position_error_step is None and s550.position_error_limit_m == 0.0
    assert s550.position_hold_speed_mps == 0.0
