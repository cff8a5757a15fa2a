"""The C controller and mixer against the float64 NumPy reference of verify/reference.py.

Tolerance (float32 rounding): every output must satisfy |c - ref| <= 64 ε · scale with
ε = 2⁻²⁴, where `scale` is the running-error magnitude the reference propagates (the same
expression with absolute values). Each output is a chain of at most 12-term sums and ~6
further operations and one cosf/sinf (≤ 2 ulp), each contributing at most one ε of its own
magnitude (Higham, γ_n = nε/(1 - nε)), and constants rounded once to float32: < 32 ε·scale.
The factor 64 leaves a factor two. Rotor speeds and commands inherit the thrust bound
through √ and the concave thrust-curve inverse u(·): |√a - √b| ≤ √|a - b|,
|u(a) - u(b)| ≤ u(|a - b|).
"""

import math

import numpy as np
import pytest

from conftest import AIRFRAME_NAMES
from frames import euler_zyx, rot_zyx
from hexagen.verify import reference
from hexagen.verify.cbind import Generated

pytestmark = pytest.mark.verify  # part of `hexagen verify`

EPS = 2.0**-24
N = 10_000


def f32(x):
    return np.float32(x).astype(np.float64)


@pytest.fixture(scope="module")
def built(generated_dirs):
    return {n: Generated(folder) for n, folder in generated_dirs.items()}


def random_case(rng, d):
    x = f32(np.concatenate([[rng.uniform(-50, 50), rng.uniform(-10, 10), rng.uniform(-50, 50),
                              rng.uniform(-10, 10), rng.uniform(-5, 60), rng.uniform(-10, 10)],
                             [rng.uniform(-0.9, 0.9), rng.uniform(-4, 4), rng.uniform(-0.9, 0.9),
                              rng.uniform(-4, 4), rng.uniform(-math.pi, math.pi), rng.uniform(-4, 4)]]))
    ref = {"position": f32(rng.uniform(-50, 50, 3)), "velocity": f32(rng.uniform(-10, 10, 3)),
           "acceleration": f32(rng.uniform(-5, 5, 3) * (rng.random() < 0.7)),
           "yaw": float(f32(rng.uniform(-math.pi, math.pi))), "yaw_rate": float(f32(rng.uniform(-2, 2)))}
    om = float(f32(rng.uniform(-1, 1) * 2 * math.sqrt(d["rotor_thrust_max_n"] / d["thrust_coefficient"])))
    gmax = [s["gamma_max"] for s in d["subsystems"]]
    gamma = f32([rng.uniform(0, 1.2 * g) for g in gmax])  # also beyond γ_max: clamped
    return x, ref, om, gamma


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_controller_matches_float64_reference(built, designs, name):
    from dataclasses import asdict

    d = asdict(designs[name])
    g = built[name]
    cfg = g.config()
    rng = np.random.default_rng(10 + AIRFRAME_NAMES.index(name))
    worst = 0.0
    for _ in range(N):
        x, ref, om, gamma = random_case(rng, d)
        for i, gm in enumerate(gamma):
            cfg.gamma[i] = gm
        status, out = g.controller(cfg, x, ref, om)
        assert status in (0, 1)
        want, _, scale = reference.controller(d, gamma, x, ref, om)
        got = np.array([out.wrench.thrust, *out.wrench.torque])
        err = np.abs(got - want) / (64 * EPS * scale + 1e-30)
        worst = max(worst, float(err.max()))
        assert np.all(err <= 1), (x, ref, om, gamma, got, want)
    print(f"{name}: worst controller error {worst:.3f} of the bound")


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_mixer_matches_float64_reference(built, designs, name):
    from dataclasses import asdict

    d = asdict(designs[name])
    g = built[name]
    rng = np.random.default_rng(20 + AIRFRAME_NAMES.index(name))
    Tmax = 6 * d["rotor_thrust_max_n"]
    lim = np.array(d["torque_limit_nm"])
    Mp = np.abs(np.array(d["allocation_pinv"]))
    for _ in range(N):
        w = f32([rng.uniform(-0.1, 1.2) * Tmax, *(rng.uniform(-1.5, 1.5, 3) * lim * rng.random())])
        status, out = g.mixer(w[0], w[1:])
        assert status in (0, 1)
        f, omega, cmd, om_sum, _flags = reference.mixer(d, w)
        tol_f = 64 * EPS * (Mp @ np.abs(w) + d["rotor_thrust_max_n"])
        np.testing.assert_array_less(np.abs(np.array(out.thrust) - f), tol_f + 1e-30)
        tol_w = np.sqrt(tol_f / d["thrust_coefficient"]) + 64 * EPS * omega
        np.testing.assert_array_less(np.abs(np.array(out.omega) - omega), tol_w + 1e-30)
        tol_u = reference.thrust_curve_inverse(tol_f / d["rotor_thrust_max_n"], d["thrust_model_factor"]) + 64 * EPS
        chan = np.array(d["rotor_channels"]) - 1
        np.testing.assert_array_less(np.abs(np.array(out.command)[chan] - cmd[chan]), tol_u + 1e-30)
        assert abs(out.rotor_momentum - om_sum) <= tol_w.sum() + 64 * EPS * np.abs(omega).sum()
        thrust = np.array(out.thrust)
        assert np.all(thrust >= d["rotor_thrust_min_n"]) and np.all(thrust <= d["rotor_thrust_max_n"])
        assert np.all((np.array(out.command) >= 0) & (np.array(out.command) <= 1))


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_hover_gives_equal_thrusts_summing_to_mg(built, designs, name):
    d = designs[name]
    g = built[name]
    x = np.zeros(12)
    x[4] = 3.0
    ref = {"position": [0, 0, 3.0], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}
    status, out = g.controller(g.config(), x, ref, 0.0)
    assert status == 0
    mg = d.mass * d.gravity
    assert out.wrench.thrust == pytest.approx(mg, rel=2e-7)  # m and g rounded to float32
    assert list(out.wrench.torque) == [0.0, 0.0, 0.0]
    status, mix = g.mixer(out.wrench.thrust, out.wrench.torque)
    assert status == 0 and mix.saturation == 0
    np.testing.assert_allclose(mix.thrust, mg / 6, rtol=1e-6)
    assert sum(mix.thrust) == pytest.approx(mg, rel=1e-6)
    np.testing.assert_allclose(mix.omega, math.sqrt(mg / 6 / d.thrust_coefficient), rtol=1e-6)


def test_pure_roll_torque_gives_eq3_pattern(built, designs):
    """Paper geometry: τφ = l cos30° (f1 + f5 - f6 - f2): a pure roll torque raises rotors
    1 and 5 and lowers 2 and 6 by the same amount, leaving 3 and 4 at hover."""
    d = designs["s550"]
    g = built["s550"]
    mg = d.mass * d.gravity
    tau = 0.5
    status, mix = g.mixer(mg, [tau, 0.0, 0.0])
    assert status == 0
    f = np.array(mix.thrust)
    df = tau / (4 * 0.2675 * math.cos(math.radians(30)))
    np.testing.assert_allclose(f - mg / 6, [df, -df, 0, 0, df, -df], atol=2e-6)


def test_saturation_priority_keeps_roll_gives_up_yaw(built, designs):
    d = designs["s550"]
    g = built["s550"]
    status, mix = g.mixer(6 * d.rotor_thrust_max_n * 0.95, [1.0, 0.0, 0.3])
    assert status == 1
    # directional flags: thrust delivered below the command, positive yaw given up
    assert mix.saturation & 0x8 and mix.saturation & 0x200
    assert not mix.saturation & (0x10 | 0x400 | 0x20 | 0x40 | 0x80 | 0x100)
    _, low = g.mixer(0.0, [-0.2, 0.0, -0.3])  # no thrust: rolling needs some of it
    assert low.saturation & 0x10 and low.saturation & 0x400 and not low.saturation & 0x8
    M = np.array(d.allocation)
    w = M @ np.array(mix.thrust)
    assert w[1] == pytest.approx(1.0, rel=1e-5)  # roll kept whole
    assert w[0] < 6 * d.rotor_thrust_max_n * 0.95  # thrust moved down to make room
    assert abs(w[3]) < 0.3 and mix.saturation & 0x4  # yaw given up


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_inputs_give_safe_outputs(built, designs, bad):
    d = designs["s550"]
    g = built["s550"]
    ref = {"position": [0, 0, 3.0], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}
    for i in range(12):
        x = np.zeros(12)
        x[i] = bad
        status, out = g.controller(g.config(), x, ref, 0.0)
        assert status == -2
        assert out.wrench.thrust == pytest.approx(d.mass * d.gravity, rel=1e-6)
        assert list(out.wrench.torque) == [0, 0, 0]
    status, out = g.controller(g.config(), np.zeros(12), ref, bad)
    assert status == -2
    status, mix = g.mixer(bad, [0, 0, 0])
    assert status == -2 and list(mix.thrust) == [d.rotor_thrust_min_n] * 6 and list(mix.command) == [0] * 6
    status, mix = g.mixer(10.0, [0, bad, 0])
    assert status == -2


def test_absurd_inputs_give_range_status(built, designs):
    g = built["s550"]
    ref = {"position": [0, 0, 3.0], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}
    x = np.zeros(12)
    x[0] = 3e38
    status, out = g.controller(g.config(), x, ref, 0.0)
    assert status == -3 and math.isfinite(out.wrench.thrust)
    status, mix = g.mixer(1e30, [0, 0, 0])
    assert status == -3 and all(math.isfinite(v) for v in mix.omega)


def test_gamma_runtime_clamp(built, designs):
    import ctypes

    g = built["s550"]
    cfg = g.config()
    d = designs["s550"]
    assert [cfg.gamma[i] for i in range(4)] == [np.float32(s.gamma) for s in d.subsystems]
    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 2, 1e9) == 1
    assert cfg.gamma[2] == np.float32(d.subsystem("theta").gamma_limit) < d.subsystem("theta").gamma_max
    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 0, -1.0) == 1 and cfg.gamma[0] == 0
    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 0, math.nan) == -2 and cfg.gamma[0] == 0
    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 7, 1.0) == -3
    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 1, 3.0) == 0 and cfg.gamma[1] == 3.0


def test_state_from_px4_against_rotation_matrices(built):
    """Independent reference: build R_NED←FRD, change frames with the permutation matrices
    (ENU←NED, FRD←FLU), read the ZYX angles back; Euler rates by a central difference of the
    angles along the attitude propagated with the FRD body rates (Rodrigues).
    Tolerance: float32 (angles ~1e-6 rad) plus the O(dt²) difference error (dt = 1e-4 s)."""
    g = built["s550"]
    T = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    Fm = np.diag([1, -1, -1.0])
    rng = np.random.default_rng(30)

    def expm_so3(w, dt):
        th = np.linalg.norm(w) * dt
        k = w / np.linalg.norm(w)
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx

    for _ in range(500):
        pos, vel = f32(rng.uniform(-50, 50, 3)), f32(rng.uniform(-10, 10, 3))
        roll, pitch, yaw = (float(f32(v)) for v in (rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)))
        rates = f32(rng.uniform(-2, 2, 3))
        status, x = g.state_from_px4(pos, vel, roll, pitch, yaw, rates)
        assert status == 0
        Rn = rot_zyx(roll, pitch, yaw)
        ang = euler_zyx(T @ Rn @ Fm)
        dt = 1e-4
        a_plus = euler_zyx(T @ Rn @ expm_so3(rates, dt) @ Fm)
        a_minus = euler_zyx(T @ Rn @ expm_so3(rates, -dt) @ Fm)
        d = (a_plus - a_minus + np.pi) % (2 * np.pi) - np.pi
        rate = d / (2 * dt)
        want = np.array([pos[1], vel[1], pos[0], vel[0], -pos[2], -vel[2], ang[1], rate[1], ang[0], rate[0],
                         ang[2], rate[2]])
        err = np.abs(x - want)
        err[10] = min(err[10], 2 * np.pi - err[10])  # yaw wraps
        np.testing.assert_allclose(err, 0, atol=2e-5 * (1 + np.abs(want)).max())
    assert g.state_from_px4([0, 0, 0], [0, 0, 0], 0.0, math.pi / 2, 0.0, [0, 0, 0])[0] == -3
    status, x = g.state_from_px4([math.nan, 0, 0], [0, 0, 0], 0.0, 0.0, 0.0, [0, 0, 0])
    assert status == -2 and not np.any(x)
    # found by the fuzzer: a yaw of 4e18 rad cannot be wrapped in float32; it is out of range
    status, x = g.state_from_px4([0, 0, 0], [0, 0, 0], 0.0, 0.0, 4.0058678e18, [0, 0, 0])
    assert status == -3 and not np.any(x)


def integral_limits(d, gamma):
    """The documented limit of each integral action at γ (None: no integral action)."""
    out = []
    for s, gm in zip(d["subsystems"], gamma, strict=True):
        it = s["integral"]
        if not it:
            out.append(None)
            continue
        gm = 0.0 if not gm > 0 else min(float(gm), s["gamma_limit"])
        lim = it["limit_fraction"] * it["authority"]
        if it["tilt_state"] is not None:
            lim *= abs(s["K"][it["tilt_state"]] - gm * s["L"][it["tilt_state"]])
        out.append(lim)
    return out


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_integrator_matches_float64_reference(built, designs, name):
    """Random states, integrator actions (also beyond their limits) and mixer saturation flags:
    the wrench with the integral action and the new action agree with the float64 reference
    within 64 ε of their scales. Where the reference's anti-windup decision is within rounding
    of its boundary (margin < 1e-4) float32 may take the other branch: those few cases are
    counted, not compared."""
    from dataclasses import asdict

    d = asdict(designs[name])
    g = built[name]
    cfg = g.config()
    rng = np.random.default_rng(40 + AIRFRAME_NAMES.index(name))
    ambiguous = 0
    n_cases = N // 2
    for _ in range(n_cases):
        x, ref, om, gamma = random_case(rng, d)
        x[4] = ref["position"][2] + f32(rng.uniform(-3, 3))  # keep z errors moderate: thrust not always clamped
        for i, gm in enumerate(gamma):
            cfg.gamma[i] = gm
        lims = integral_limits(d, gamma)
        action = f32([rng.uniform(-1.3, 1.3) * (lim if lim else 1.0) for lim in lims])
        flags = int(rng.integers(0, 0x800)) & int(rng.choice([0, 0x7F8]))
        integ = g.integrator()
        for i in range(4):
            integ.action[i] = action[i]
        status, out = g.controller(cfg, x, ref, om, integ, flags)
        assert status in (0, 1)
        r = reference.step(d, gamma, x, ref, om, action, flags)
        got = np.array([out.wrench.thrust, *out.wrench.torque])
        assert np.all(np.abs(got - r["wrench"]) <= 64 * EPS * r["scale"] + 1e-30), (x, ref, action, got, r)
        new = np.array(integ.action)
        for i, lim in enumerate(lims):
            if lim is None:
                assert new[i] == action[i]  # no integral action: the field is never touched
            elif r["margin"][i] < 1e-4:
                ambiguous += 1
            else:
                assert abs(new[i] - r["action"][i]) <= 64 * EPS * r["action_scale"][i], (i, x, ref, action, flags)
    print(f"{name}: {ambiguous} of {n_cases * 4} integrator updates at a branch boundary")
    assert ambiguous <= 0.01 * n_cases * 4


def _hover(d, z=3.0):
    x = np.zeros(12)
    x[4] = z
    ref = {"position": [0, 0, 3.0], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}
    return x, ref


def test_integrator_integrates_and_holds_back(built, designs):
    """s550-integral: below the reference the z action grows by (K_i - γ L_i) h e per step
    (Euler); with the mixer reporting thrust delivered below the command it does not grow,
    while a flag of the other direction does not hold it; it stops at its limit."""
    d = designs["s550-integral"]
    g = built["s550-integral"]
    z = d.subsystem("z")
    cfg = g.config()
    x, ref = _hover(d, z=2.9)  # 10 cm low: e_z = -0.1
    integ = g.integrator()
    status, _ = g.controller(cfg, x, ref, 0.0, integ)
    gain = z.K[2] - z.gamma * z.L[2]
    assert status == 0
    assert integ.action[0] == pytest.approx(gain * d.h * -0.1, rel=1e-5) and integ.action[0] > 0
    assert list(integ.action)[1:] == [0, 0, 0]
    before = integ.action[0]
    g.controller(cfg, x, ref, 0.0, integ, 0x8)  # HEXA_SAT_THRUST_HIGH: hold
    assert integ.action[0] == before
    g.controller(cfg, x, ref, 0.0, integ, 0x10)  # thrust low does not block pushing up
    assert integ.action[0] > before
    limit = z.integral["limit_fraction"] * z.integral["authority"]
    for _ in range(20000):
        g.controller(cfg, x, ref, 0.0, integ)
    assert integ.action[0] == pytest.approx(limit, rel=1e-6)


def test_integrator_untouched_on_errors(built, designs):
    g = built["s550-integral"]
    cfg = g.config()
    x, ref = _hover(designs["s550-integral"], z=2.5)
    integ = g.integrator()
    for i in range(4):
        integ.action[i] = 0.25 * (i + 1)
    before = list(integ.action)
    for bad, want in ((math.nan, -2), (math.inf, -2), (3e38, -3)):
        xb = x.copy()
        xb[0] = bad
        status, _out = g.controller(cfg, xb, ref, 0.0, integ)
        assert status == want and list(integ.action) == before
    integ.action[2] = math.nan  # a corrupted integrator is an input error, and stays as it was
    status, _ = g.controller(cfg, x, ref, 0.0, integ)
    assert status == -2 and math.isnan(integ.action[2])


def test_gamma_change_is_bumpless(built, designs):
    """Changing γ keeps the accumulated action: the output changes only by the proportional
    part, (L e) Δγ, and nothing integrated so far is rescaled."""
    d = designs["s550-integral"]
    g = built["s550-integral"]
    cfg = g.config()
    x, ref = _hover(d, z=2.95)
    integ = g.integrator()
    for _ in range(300):
        g.controller(cfg, x, ref, 0.0, integ)
    acc = integ.action[0]
    probe = g.integrator()
    probe.action[0] = acc
    _, out_a = g.controller(cfg, x, ref, 0.0, probe)
    import ctypes

    assert g.lib.hexa_controller_set_gamma(ctypes.byref(cfg), 0, 10.0) == 0
    probe = g.integrator()
    probe.action[0] = acc
    _, out_b = g.controller(cfg, x, ref, 0.0, probe)
    z = d.subsystem("z")
    e = np.array([-0.05, 0.0])
    dp = -(10.0 - z.gamma) * float(np.array(z.L[:2]) @ e)  # change of (K - γL) e
    assert out_b.virtual_input[0] - out_a.virtual_input[0] == pytest.approx(dp, rel=1e-4)


def test_integrator_reset(built, designs):
    import ctypes

    d = designs["s550-integral"]
    g = built["s550-integral"]
    cfg = g.config()
    integ = g.integrator()
    lims = integral_limits(asdict_design(d), [s.gamma for s in d.subsystems])
    want = (ctypes.c_float * 4)(0.5, -0.1, 0.2, -0.3)
    assert g.lib.hexa_integrator_reset(ctypes.byref(integ), ctypes.byref(cfg), want) == 0
    assert list(integ.action) == [np.float32(v) for v in (0.5, -0.1, 0.2, -0.3)]
    big = (ctypes.c_float * 4)(1e3, -1e3, 1e3, -1e3)
    assert g.lib.hexa_integrator_reset(ctypes.byref(integ), ctypes.byref(cfg), big) == 1
    np.testing.assert_allclose(list(integ.action), [lims[0], -lims[1], lims[2], -lims[3]], rtol=1e-6)
    nan = (ctypes.c_float * 4)(0, math.nan, 0, 0)
    before = list(integ.action)
    assert g.lib.hexa_integrator_reset(ctypes.byref(integ), ctypes.byref(cfg), nan) == -2
    assert list(integ.action) == before
    assert g.lib.hexa_integrator_reset(ctypes.byref(integ), ctypes.byref(cfg), None) == 0
    assert list(integ.action) == [0, 0, 0, 0]
    # without integral action (s550) a reset leaves every action 0
    g0 = built["s550"]
    integ0 = g0.integrator()
    assert g0.lib.hexa_integrator_reset(ctypes.byref(integ0), ctypes.byref(g0.config()), want) == 0
    assert list(integ0.action) == [0, 0, 0, 0]


def asdict_design(d):
    from dataclasses import asdict

    return asdict(d)
