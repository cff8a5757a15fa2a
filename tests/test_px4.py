"""The PX4 hand-off: actuator semantics, the allocator's normalisation, the quaternion input and
the module's conversion logic (hexa_px4.c), each against references of its own."""

import ctypes as C
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import AIRFRAME_NAMES
from frames import euler_zyx
from hexagen.verify.flight.cbind import (
    Config,
    ControllerOutput,
    Generated,
    Integrator,
    PX4Estimate,
    PX4Handoff,
    PX4Setpoint,
    Reference,
    State,
)

F3 = C.c_float * 3
F4 = C.c_float * 4


@pytest.fixture(scope="module")
def built(generated_dirs):
    return {n: Generated(folder) for n, folder in generated_dirs.items()}


def px4_output_stage(control, fac):
    """PX4's motor output for a normalised thrust `control` with THR_MDL_FAC = fac, written from
    PX4's parameter documentation: the motor's relative thrust is rel = fac x^2 + (1 - fac) x
    in the output x, and PX4 outputs the x that gives rel = control."""
    control = np.asarray(control, dtype=float)
    if fac == 0:
        return control
    return (-(1 - fac) + np.sqrt((1 - fac) ** 2 + 4 * fac * control)) / (2 * fac)


def motor_thrust(x, fac, f_max):
    """A motor whose thrust curve is the one THR_MDL_FAC describes."""
    return f_max * (fac * x**2 + (1 - fac) * x)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_thrust_normalised_through_px4_gives_the_commanded_thrust(built, designs, name):
    g, d = built[name], designs[name]
    fac, fmax = d.thrust_model_factor, d.rotor_thrust_max_n
    rng = np.random.default_rng(7)
    chan = [c - 1 for c in d.rotor_channels]
    for _ in range(300):
        T = rng.uniform(0.2, 0.9) * 6 * fmax
        tau = rng.uniform(-0.3, 0.3, 3) * np.array(d.torque_limit_nm)
        status, out = g.mixer(T, tau)
        assert status >= 0
        f = np.array(out.thrust[:])  # rotor order
        via_px4 = motor_thrust(px4_output_stage(np.array(out.thrust_normalised[:]), fac), fac, fmax)
        np.testing.assert_allclose(via_px4[chan], f, atol=1e-5 * fmax)
        # command[] drives an ESC directly: the motor alone gives the thrust
        np.testing.assert_allclose(motor_thrust(np.array(out.command[:]), fac, fmax)[chan], f, atol=1e-5 * fmax)


def test_command_through_px4_would_apply_the_curve_twice(built, designs):
    """The pitfall the README warns about: command[] in actuator_motors gives +23 % at s550 hover."""
    d = designs["s550"]
    _, out = built["s550"].mixer(d.mass * d.gravity, [0, 0, 0])
    f = motor_thrust(px4_output_stage(np.array(out.command[:]), d.thrust_model_factor), d.thrust_model_factor,
                     d.rotor_thrust_max_n)
    assert f[0] / out.thrust[0] == pytest.approx(1.229, abs=0.01)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_allocator_scales_closed_form(designs, name):
    """Regular hexagon of radius L, rotors alike: Σ y² = Σ x² = 3 L², so the roll/pitch column of the
    pseudo-inverse has norm² 1 / (3 L² f_max²) over 4 (or 6) rotors; PX4's rule then gives torque 1 =
    √6 L f_max; yaw 1 = 6 c f_max; thrust 1 = 6 f_max."""
    d = designs[name]
    from hexagen.model.airframe import load_airframe

    af = load_airframe(name)
    L, fmax, c = af.arm_length, af.thrust_max, af.yaw_coefficient
    assert 1 / d.px4_torque_scale[0] == pytest.approx(math.sqrt(6) * L * fmax, rel=1e-9)
    assert 1 / d.px4_torque_scale[1] == pytest.approx(math.sqrt(6) * L * fmax, rel=1e-9)
    assert 1 / d.px4_torque_scale[2] == pytest.approx(6 * c * fmax, rel=1e-9)
    assert 1 / d.px4_thrust_scale == pytest.approx(6 * fmax, rel=1e-9)


def test_allocator_scales_from_px4_effectiveness_of_sih_hex():
    """The same rule on PX4's own SIH hexacopter effectiveness (airframe 10044: CA_ROTORn_PX/PY,
    KM ±0.05, unit CT): roll/pitch 1 = √6 · 1 · 1, yaw 1 = 6 · 0.05, independent of hexagen's M."""
    from hexagen.codegen import px4

    pos = [(0.866, 0.5), (0, 1), (-0.866, 0.5), (-0.866, -0.5), (0, -1), (0.866, -0.5)]
    km = [0.05, -0.05, 0.05, -0.05, 0.05, -0.05]
    E = np.zeros((6, 6))
    for i, ((x, y), k) in enumerate(zip(pos, km, strict=True)):
        axis = np.array([0, 0, -1.0])
        E[0:3, i] = np.cross([x, y, 0], axis) - k * axis
        E[3:6, i] = axis
    M = np.array([-E[5], E[0], -E[1], -E[2]])  # hexagen's FLU [T, τx, τy, τz] rows
    tq, th = px4.allocator_scales(M, 1.0)
    assert 1 / tq[0] == pytest.approx(math.sqrt(6), rel=2e-4)
    assert 1 / tq[2] == pytest.approx(0.3, rel=1e-9)
    assert 1 / th == pytest.approx(6.0, rel=1e-9)


def test_px4_setpoints_frames_scales_and_clamps(built, designs):
    g, d = built["s550"], designs["s550"]
    sc, st = np.array(d.px4_torque_scale), d.px4_thrust_scale
    status, th, tq = g.px4_setpoints(20.0, [0.3, -0.2, 0.05])
    assert status == 0
    np.testing.assert_allclose(th, [0, 0, -20.0 * st], rtol=1e-6)
    np.testing.assert_allclose(tq, np.array([0.3, 0.2, -0.05]) * sc, rtol=1e-6)  # FLU -> FRD
    status, th, tq = g.px4_setpoints(1e3, [1e3, 0, 0])
    assert status == 1 and th[2] == -1.0 and tq[0] == 1.0
    status, th, tq = g.px4_setpoints(math.nan, [0, 0, 0])
    assert status == -2 and th[2] == pytest.approx(-d.mass * d.gravity * st, rel=1e-6) and not np.any(tq)


# --- quaternion input ---------------------------------------------------------------------------

T_ENU_NED = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
F_FRD_FLU = np.diag([1, -1, -1.0])


def _q_wxyz(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()  # scipy: scalar last
    return [w, x, y, z]


def _expected(R_nb, rates_frd, pos, vel):
    def euler(Rn):
        return euler_zyx(T_ENU_NED @ Rn @ F_FRD_FLU)

    dt = 1e-4
    ang = euler(R_nb)
    a_plus = euler(R_nb @ Rotation.from_rotvec(np.asarray(rates_frd) * dt).as_matrix())
    a_minus = euler(R_nb @ Rotation.from_rotvec(-np.asarray(rates_frd) * dt).as_matrix())
    rate = ((a_plus - a_minus + np.pi) % (2 * np.pi) - np.pi) / (2 * dt)
    return np.array([pos[1], vel[1], pos[0], vel[0], -pos[2], -vel[2], ang[1], rate[1], ang[0], rate[0],
                     ang[2], rate[2]])


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_state_from_quaternion_against_rotation_matrices(built, name):
    """Random attitudes (scipy's uniform rotations, restricted to |pitch| < 80 deg), as the
    quaternion PX4 publishes (FRD -> NED, w first); also scaled by ±5 % (PX4's q is normalised
    only approximately) and with the sign flipped (q and -q are one rotation)."""
    g = built[name]
    rng = np.random.default_rng(11)
    n = 0
    for R in Rotation.random(3000, random_state=rng).as_matrix():
        if abs(R[2, 0]) > math.sin(math.radians(80)):
            continue
        n += 1
        pos, vel, rates = rng.uniform(-50, 50, 3), rng.uniform(-10, 10, 3), rng.uniform(-2, 2, 3)
        pos, vel, rates = (np.float32(a).astype(float) for a in (pos, vel, rates))
        q = np.array(_q_wxyz(R)) * rng.choice([-1.0, 1.0]) * rng.uniform(0.95, 1.05)
        status, x = g.state_from_px4_quat(pos, vel, q, rates)
        assert status == 0
        want = _expected(R, rates, pos, vel)
        err = np.abs(x - want)
        err[10] = min(err[10], 2 * np.pi - err[10])
        # float32 angles near 80 deg pitch: the Euler rates grow as 1/cos(pitch) (5.8x)
        np.testing.assert_allclose(err, 0, atol=2e-4 * (1 + np.abs(want)).max())
    assert n > 2000


def test_quaternion_near_the_pitch_singularity_is_a_range_error(built):
    g = built["s550"]
    for off in (0.0, 1e-6, 1e-4, 5e-4):
        for sign in (1, -1):
            R = Rotation.from_euler("ZYX", [0.3, sign * (math.pi / 2 - off), 0.2]).as_matrix()
            status, x = g.state_from_px4_quat([0, 0, 0], [0, 0, 0], _q_wxyz(R), [0.1, 0.2, 0.3])
            assert status == -3 and not np.any(x) and np.all(np.isfinite(x)), off
    R = Rotation.from_euler("ZYX", [0.3, math.pi / 2 - 0.01, 0.2]).as_matrix()  # 0.57 deg away: fine
    status, x = g.state_from_px4_quat([0, 0, 0], [0, 0, 0], _q_wxyz(R), [0.1, 0.2, 0.3])
    assert status == 0 and np.all(np.isfinite(x))


@pytest.mark.parametrize("q, status", [([0.5, 0, 0, 0], -3), ([0, 0, 0, 0], -3), ([2, 0, 0, 0], -3),
                                       ([math.nan, 0, 0, 1], -2), ([1, math.inf, 0, 0], -2)])
def test_quaternion_that_is_not_an_attitude(built, q, status):
    s, x = built["s550"].state_from_px4_quat([0, 0, 0], [0, 0, 0], q, [0, 0, 0])
    assert s == status and not np.any(x)


# --- the module's conversion logic ----------------------------------------------------------------

NAN = math.nan


def _est(**kw):
    e = PX4Estimate(xy_valid=True, z_valid=True, v_xy_valid=True, v_z_valid=True)
    for k, v in kw.items():
        setattr(e, k, (C.c_float * len(v))(*v) if isinstance(v, list) else v)
    return e


def _sp(ts, pos=(NAN,) * 3, vel=(NAN,) * 3, acc=(NAN,) * 3, yaw=NAN, yawspeed=NAN):
    return PX4Setpoint(ts, F3(*pos), F3(*vel), F3(*acc), yaw, yawspeed)


class Handoff:
    def __init__(self, g):
        self.lib, self.h = g.lib, PX4Handoff()

    def engage(self, pos, yaw, est):
        return self.lib.hexa_px4_engage(C.byref(self.h), F3(*pos), yaw, C.byref(est))

    def reference(self, sp, now, est, pos):
        ref, flags = Reference(), C.c_uint32()
        st = self.lib.hexa_px4_reference(C.byref(self.h), C.byref(sp), now, C.byref(est), F3(*pos), C.byref(ref),
                                         C.byref(flags))
        r = np.array([*ref.position, *ref.velocity, *ref.acceleration, ref.yaw, ref.yaw_rate])
        return st, r, flags.value


FLAG = {"STALE": 0x01, "HOLD_XY": 0x02, "HOLD_Z": 0x04, "HOLD_YAW": 0x08, "VEL_XY": 0x10, "VEL_Z": 0x20,
        "RESET": 0x400, "NONFINITE": 0x1000, "AHEAD": 0x2000}


@pytest.fixture
def handoff(built):
    h = Handoff(built["s550"])
    assert h.engage([1.0, 2.0, -3.0], 0.5, _est()) == 0
    return h


def test_fresh_setpoint_is_converted_ned_to_enu(handoff):
    sp = _sp(1_000_000, (4.0, 5.0, -6.0), (0.1, 0.2, -0.3), (0.01, 0.02, 0.03), 0.25, 0.4)
    st, r, flags = handoff.reference(sp, 1_100_000, _est(), [0, 0, 0])
    assert st == 0 and flags == 0
    want = [5, 4, 6, 0.2, 0.1, 0.3, 0.02, 0.01, -0.03, math.pi / 2 - 0.25, -0.4]
    np.testing.assert_allclose(r, want, atol=1e-6)


@pytest.mark.parametrize("ts, now, ahead", [(0, 5_000_000, False), (1_000_000, 1_500_001, False),
                                            (1_010_001, 1_000_000, True), (2_000_000, 1_000_000, True)])
def test_missing_stale_or_future_setpoint_holds(handoff, ts, now, ahead):
    """Older than 0.5 s (PX4's default COM_OF_LOSS_T, as HEXA_PX4_SETPOINT_TIMEOUT_US), or stamped more
    than one period (10 ms) after now: hold, and a stamp ahead says so (HEXA_PX4_REF_AHEAD)."""
    st, r, flags = handoff.reference(_sp(ts, (9, 9, 9), (1, 1, 1), yaw=1.0), now, _est(), [0, 0, 0])
    assert st == 0 and flags & FLAG["STALE"] and bool(flags & FLAG["AHEAD"]) == ahead
    np.testing.assert_allclose(r, [2, 1, 3, 0, 0, 0, 0, 0, 0, math.pi / 2 - 0.5, 0], atol=1e-6)


@pytest.mark.parametrize("ts, now", [(1_000_000, 1_500_000), (1_010_000, 1_000_000), (1_000_000, 1_000_000)])
def test_setpoint_at_the_edges_of_its_age_is_fresh(handoff, ts, now):
    """0.5 s old exactly, or stamped up to one period after now (a publish racing the clock's read)."""
    st, r, flags = handoff.reference(_sp(ts, (9, 9, 9), (1, 1, 1), yaw=1.0), now, _est(), [0, 0, 0])
    assert st == 0 and flags == 0
    np.testing.assert_allclose(r[:6], [9, 9, -9, 1, 1, -1], atol=1e-6)


def test_nan_position_with_velocity_tracks_velocity_and_nan_everything_holds(handoff):
    sp = _sp(1_000_000, (NAN, NAN, -6.0), (0.5, -0.5, NAN))
    st, r, flags = handoff.reference(sp, 1_000_000, _est(), [7.0, 8.0, -2.0])
    assert st == 0 and flags == FLAG["VEL_XY"] | FLAG["HOLD_YAW"]
    np.testing.assert_allclose(r[:6], [8, 7, 6, -0.5, 0.5, 0], atol=1e-6)  # position follows the estimate
    assert r[9] == pytest.approx(math.pi / 2 - 0.5)  # yaw held
    st, r, flags = handoff.reference(_sp(1_100_000), 1_100_000, _est(), [0, 0, 0])
    assert flags & FLAG["HOLD_XY"] and flags & FLAG["HOLD_Z"] and flags & FLAG["HOLD_YAW"]
    np.testing.assert_allclose(r[:3], [8, 7, 6], atol=1e-6)  # the last one used is held


def test_estimator_reset_moves_the_hold(handoff):
    est = _est(xy_reset_counter=1, delta_xy=[0.5, -0.25], z_reset_counter=1, delta_z=0.1,
               heading_reset_counter=1, delta_heading=0.2)
    st, r, flags = handoff.reference(_sp(0), 1_000_000, est, [0, 0, 0])
    assert st == 0 and flags & FLAG["RESET"]
    np.testing.assert_allclose(r[:3], [2 - 0.25, 1 + 0.5, 3 - 0.1], atol=1e-6)
    assert r[9] == pytest.approx(math.pi / 2 - 0.7, abs=1e-6)
    st, r2, flags = handoff.reference(_sp(0), 1_010_000, est, [0, 0, 0])  # counted once
    np.testing.assert_allclose(r2, r, atol=1e-7)
    assert not flags & FLAG["RESET"]


def test_not_engaged_and_nonfinite_estimate(built, handoff):
    h = Handoff(built["s550"])
    assert h.reference(_sp(0), 0, _est(), [0, 0, 0])[0] == -3
    assert handoff.engage([NAN, 0, 0], 0.0, _est()) == -2 and not handoff.h.engaged
    assert handoff.reference(_sp(0), 0, _est(), [0, 0, 0])[0] == -3
    assert handoff.engage([0, 0, 0], 0.0, _est()) == 0
    st, r, _ = handoff.reference(_sp(0), 0, _est(), [math.inf, 0, 0])
    assert st == -2 and np.all(np.isfinite(r))
    built["s550"].lib.hexa_px4_disengage(C.byref(handoff.h))
    assert not handoff.h.engaged


def test_invalid_estimate_zeroes_those_errors(built):
    lib = built["s550"].lib
    s = State(x=1, vx=2, y=3, vy=4, z=5, vz=6)
    ref = Reference(F3(10, 20, 30), F3(0.1, 0.2, 0.3), F3(1, 1, 1), 0.0, 0.0)
    flags = lib.hexa_px4_gate_estimate(C.byref(_est(xy_valid=False, v_z_valid=False)), C.byref(s), C.byref(ref))
    assert flags == 0x40 | 0x200
    assert list(ref.position) == [1, 3, 30] and list(ref.velocity)[2] == 6 and list(ref.acceleration) == [1, 1, 0]


@pytest.mark.parametrize("bad", ["x", "z", "vy", "vz", "x-range"])
def test_nonfinite_position_keeps_attitude_control(built, handoff, bad):
    """EKF2's position (or velocity) NaN, its valid flags still set, the attitude valid: the group is
    taken as invalid and the held point (or zero velocity) stands in, so the state converts and the law
    still answers a tilt with a torque against it, the position error of that group zeroed; the
    others' errors kept. Not engaged, nothing is replaced (no engagement without a position)."""
    lib = built["s550"].lib
    pos, vel = [5.0, 6.0, -2.0], [0.0, 0.0, 0.0]
    k = {"x": 0, "z": 2, "vy": 1, "vz": 2, "x-range": 0}[bad]
    value = 2e6 if bad == "x-range" else NAN
    (vel if bad.startswith("v") else pos)[k] = value
    p, v, est = F3(*pos), F3(*vel), _est()
    flags = lib.hexa_px4_guard_estimate(C.byref(handoff.h), C.byref(est), p, v)
    assert flags == FLAG["NONFINITE"]
    group = {"x": "xy_valid", "x-range": "xy_valid", "z": "z_valid", "vy": "v_xy_valid", "vz": "v_z_valid"}[bad]
    assert [getattr(est, f) for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid")] == [
        f != group for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid")]
    held = [1.0, 2.0, -3.0]  # the fixture's engagement point
    if bad in ("x", "x-range"):
        assert list(p) == [held[0], held[1], -2.0]
    elif bad == "z":
        assert list(p) == [5.0, 6.0, held[2]]
    else:
        assert list(p) == [5.0, 6.0, -2.0] and list(v) == [0.0, 0.0, 0.0]
    # the chain the module runs: state (rolled 0.1 rad right), reference, gate, controller
    s = State()
    q = F4(math.cos(0.05), math.sin(0.05), 0.0, 0.0)
    assert lib.hexa_state_from_px4_quat(p, v, q, F3(0, 0, 0), C.byref(s)) == 0
    ref, rf = Reference(), C.c_uint32()
    assert lib.hexa_px4_reference(C.byref(handoff.h), C.byref(_sp(0)), 1_000_000, C.byref(est), p, C.byref(ref),
                                  C.byref(rf)) == 0
    gate = lib.hexa_px4_gate_estimate(C.byref(est), C.byref(s), C.byref(ref))
    assert gate == {"xy_valid": 0x40, "z_valid": 0x80, "v_xy_valid": 0x100, "v_z_valid": 0x200}[group]
    cfg, integ, out = Config(), Integrator(), ControllerOutput()
    lib.hexa_controller_config_init(C.byref(cfg))
    lib.hexa_integrator_init(C.byref(integ))
    assert lib.hexa_controller_step(C.byref(cfg), C.byref(integ), C.byref(s), C.byref(ref), 0.0, 0, C.byref(out)) >= 0
    assert out.wrench.torque[0] < -0.05  # rolled right (FRD roll +): a torque to roll back left (FLU roll -)
    assert all(math.isfinite(x) for x in out.wrench.torque)
    # not engaged: flagged, nothing replaced
    fresh = PX4Handoff()
    p2, est2 = F3(NAN, 0.0, -1.0), _est()
    assert lib.hexa_px4_guard_estimate(C.byref(fresh), C.byref(est2), p2, F3(0, 0, 0)) == FLAG["NONFINITE"]
    assert math.isnan(p2[0]) and not est2.xy_valid
    assert lib.hexa_px4_guard_estimate(C.byref(handoff.h), C.byref(_est()), F3(0, 0, 0), F3(0, 0, 0)) == 0
    assert lib.hexa_px4_guard_estimate(None, C.byref(_est()), F3(0, 0, 0), F3(0, 0, 0)) == 0


def test_design_json_holds_the_px4_constants(generated_dirs):
    folder = generated_dirs["s550"]
    d = json.loads((folder / "design.json").read_text())
    text = (folder / "hexa_px4.h").read_text()
    for name, v in (("ROLL", d["px4_torque_scale"][0]), ("YAW", d["px4_torque_scale"][2]),
                    ("THRUST", d["px4_thrust_scale"])):
        macro = f"HEXA_PX4_TORQUE_SCALE_{name}" if name != "THRUST" else "HEXA_PX4_THRUST_SCALE"
        lit = text.split(f"#define {macro} ")[1].split("f")[0]
        assert np.float32(float(lit)) == np.float32(v)


def test_allocator_saturation_as_directional_flags(built):
    """control_allocator_status (FRD, unallocated = setpoint - allocated) as the FLU flags the
    anti-windup reads: roll keeps its sign, pitch and yaw flip; thrust z < 0 unallocated (FRD up)
    is thrust delivered below the command."""
    lib = built["s550"].lib
    lib.hexa_px4_allocator_saturation.argtypes = [C.c_bool, C.POINTER(C.c_float), C.c_bool, C.POINTER(C.c_float)]
    lib.hexa_px4_allocator_saturation.restype = C.c_uint32
    sat = {"THRUST_HIGH": 0x8, "THRUST_LOW": 0x10, "ROLL_POS": 0x20, "ROLL_NEG": 0x40, "PITCH_POS": 0x80,
           "PITCH_NEG": 0x100, "YAW_POS": 0x200, "YAW_NEG": 0x400}

    def flags(t_ok, tq, f_ok, th):
        return lib.hexa_px4_allocator_saturation(t_ok, F3(*tq), f_ok, F3(*th))

    assert flags(False, [0.1, 0.1, 0.1], False, [0, 0, -0.1]) == (sat["ROLL_POS"] | sat["PITCH_NEG"] | sat["YAW_NEG"]
                                                                 | sat["THRUST_HIGH"])
    assert flags(False, [-0.1, -0.1, -0.1], False, [0, 0, 0.1]) == (sat["ROLL_NEG"] | sat["PITCH_POS"]
                                                                   | sat["YAW_POS"] | sat["THRUST_LOW"])
    assert flags(True, [0.1, 0.1, 0.1], True, [0, 0, -0.1]) == 0  # achieved: nothing reduced
    assert flags(False, [1e-9, math.nan, 0], False, [0, 0, math.inf]) == 0


def _stand_in_px4_tree(root):
    """The few files of a PX4-Autopilot tree that `hexagen px4 install` edits, as PX4 has them."""
    (root / "boards/px4/sitl").mkdir(parents=True)
    (root / "boards/px4/sitl/default.px4board").write_text("CONFIG_MODULES_MC_RATE_CONTROL=y\n")
    (root / "src/lib").mkdir(parents=True)
    (root / "src/lib/CMakeLists.txt").write_text("add_subdirectory(adsb EXCLUDE_FROM_ALL)\n")
    (root / "msg").mkdir()
    (root / "msg/CMakeLists.txt").write_text("set(msg_files\n\tActuatorMotors.msg\n)\n")
    (root / "src/modules/logger").mkdir(parents=True)
    (root / "src/modules/logger/logged_topics.cpp").write_text(
        'void LoggedTopics::add_default_topics()\n{\n\tadd_topic_multi("vehicle_torque_setpoint", 20, 2);\n}\n')
    airframes = root / "ROMFS/px4fmu_common/init.d/airframes"
    airframes.mkdir(parents=True)
    (airframes / "CMakeLists.txt").write_text(
        "px4_add_romfs_files(\n\t\t# [6000, 6999] Hexarotor x\n\t\t6001_hexa_x\n\t\t6002_draco_r\n\n"
        "\t\t# [7000, 7999] Hexarotor +\n\t\t7001_hexa_+\n)\n")
    (root / "ROMFS/px4fmu_common/init.d/rc.mc_apps").write_text(
        "land_detector start multicopter\n\nif param compare -s MC_RAPTOR_ENABLE 1\nthen\n\tmc_raptor start\nfi\n")
    gate = ("\t\t\tvehicle_status_s vehicle_status{};\n\t\t\t_vehicle_status_sub.copy(&vehicle_status);\n\n"
            "\t\t\tif (vehicle_status.nav_state == vehicle_status_s::NAVIGATION_STATE_OFFBOARD) {\n"
            "\t\t\t\t// only publish setpoint once in OFFBOARD\n\t\t\t\tsetpoint.timestamp = hrt_absolute_time();\n"
            "\t\t\t\t_trajectory_setpoint_pub.publish(setpoint);\n\t\t\t}\n")
    (root / "src/modules/mavlink").mkdir(parents=True)
    (root / "src/modules/mavlink/mavlink_receiver.cpp").write_text(
        '#include "mavlink_receiver.h"\n\nvoid local_ned()\n{\n' + gate + '}\n\nvoid global_int()\n{\n' + gate + '}\n')
    # PX4's SIH (main 02e73e3b): the parameter update, the fixed Hexa-X's terms, SIH's parameters,
    # and the SITL airframes listed beside its hexacopter
    sih = root / "src/modules/simulation/simulator_sih"
    sih.mkdir(parents=True)
    (sih / "sih.cpp").write_text(
        '#include "sih.hpp"\n\nvoid Sih::parameters_updated()\n{\n\t_T_TAU = _sih_thrust_tau.get();\n}\n\n'
        "void Sih::generate_force_and_torques(const float dt)\n{\n"
        "\t} else if (_vehicle == VehicleType::Hexacopter) {\n"
        "\t\t_T_B = Vector3f(0.0f, 0.0f, -_T_MAX * (+_u[0] + _u[1] + _u[2] + _u[3] + _u[4] + _u[5]));\n"
        "\t\t_Mt_B = Vector3f(_L_ROLL * _T_MAX * (-.5f * _u[0] - _u[1] - .5f * _u[2] + .5f * _u[3] + _u[4]"
        " + .5f * _u[5]),\n"
        "\t\t\t\t _L_PITCH * _T_MAX * (M_SQRT3_F / 2.f) * (+_u[0] - _u[2] - _u[3] + _u[5]),\n"
        "\t\t\t\t _Q_MAX * (+_u[0] - _u[1] + _u[2] - _u[3] + _u[4] - _u[5]));\n"
        "\t\t_Fa_E = -_KDV * _v_E; // first order drag to slow down the aircraft\n"
        "\t\t_Ma_B = -_KDW * _w_B; // first order angular damper\n\n"
        "\t} else if (_vehicle == VehicleType::FixedWing) {\n\t}\n}\n")
    (sih / "sih_params.c").write_text("PARAM_DEFINE_FLOAT(SIH_MASS, 1.0f);\n")
    posix = root / "ROMFS/px4fmu_common/init.d-posix/airframes"
    posix.mkdir(parents=True)
    (posix / "CMakeLists.txt").write_text("px4_add_romfs_files(\n\t10043_sihsim_standard_vtol\n\t10044_sihsim_hex\n)\n")


def test_install_into_a_px4_tree_is_idempotent_and_incremental(tmp_path):
    import os

    from conftest import ROOT
    from hexagen.verify.px4.sitl import PX4Error, install

    tree = tmp_path / "px4"
    _stand_in_px4_tree(tree)
    done = install(ROOT / "generated", tree, test_reference=True)
    assert done == ["src/lib/hexa_control", "src/modules/hexa_robust_control", "src/modules/hexa_sitl_reference",
                    "src/modules/hexa_sitl_relay", "ROMFS/px4fmu_common/init.d/airframes/7900_hexagen_s550",
                    "src/modules/simulation/simulator_sih/sih.cpp", "src/modules/simulation/simulator_sih/sih_params.c",
                    "ROMFS/px4fmu_common/init.d-posix/airframes/7900_hexagen_s550",
                    "ROMFS/px4fmu_common/init.d/rc.mc_apps", "src/modules/mavlink/mavlink_receiver.cpp",
                    "msg/HexaControlStatus.msg"]
    # the PX4 airframe: listed beside PX4's own Hexarotor + airframes, started from rc.mc_apps behind HEXA_EN
    airframes = tree / "ROMFS/px4fmu_common/init.d/airframes"
    assert "\t\t7001_hexa_+\n\t\t7900_hexagen_s550  # hexagen\n" in (airframes / "CMakeLists.txt").read_text()
    af = (airframes / "7900_hexagen_s550").read_text()
    assert "param set-default CA_ROTOR_COUNT 6\n" in af and "param set-default HEXA_EN 1\n" in af
    assert "if param compare -s HEXA_EN 1\nthen\n\thexa_robust_control start\nfi" in (
        tree / "ROMFS/px4fmu_common/init.d/rc.mc_apps").read_text()
    # SIH flies the generated airframe: its hexacopter's fixed terms replaced by the airframe's rotors and
    # thrust curve (SIH_T_FAC defined), a SITL airframe that runs the ROMFS one, listed beside SIH's hexacopter
    sih = (tree / "src/modules/simulation/simulator_sih/sih.cpp").read_text()
    assert sih.count("hexagen_rotors(_u, _T_MAX, _Q_MAX, _L_ROLL, _L_PITCH") == 1
    posix_only = sih.split("#if defined(__PX4_POSIX)")  # SITL only: a NuttX board keeps SIH's own terms
    assert len(posix_only) == 7 and all("#endif" in part for part in posix_only[1:])
    terms = [p for p in posix_only if "hexagen_rotors(_u" in p.split("#else")[0] and "(M_SQRT3_F / 2.f)" in p]
    assert len(terms) == 1
    # and the wind (sih_wind.py): drag on the air-relative velocity, SIH's own drag on a NuttX board
    drag = [p for p in posix_only if "_Fa_E = hexagen_air(dt" in p.split("#else")[0]
            and "_Fa_E = -_KDV * _v_E;" in p.split("#else")[-1]]
    assert len(drag) == 1 and sih.count("_Fa_E = -_KDV * _v_E;") == 1
    assert sih.index("static matrix::Vector3f hexagen_air(") < sih.index("void Sih::parameters_updated()")
    assert 'param_get(param_find("SIH_WIND_N"), &hexagen_wind[0]);' in sih
    assert sih.index("static void hexagen_rotors(") < sih.index("void Sih::parameters_updated()")
    assert 'param_get(param_find("SIH_T_FAC"), &hexagen_thrust_factor);' in sih
    params = (tree / "src/modules/simulation/simulator_sih/sih_params.c").read_text()
    assert "PARAM_DEFINE_FLOAT(SIH_T_FAC, 0.0f);" in params
    # the wind's parameters: the SITL-only test relay's (a NuttX board building SIH keeps its own)
    relay = (tree / "src/modules/hexa_sitl_relay/sih_wind_params.c").read_text()
    wind = ("SIH_WIND_N", "SIH_WIND_E", "SIH_KDV2_X", "SIH_KDV2_Y", "SIH_KDV2_Z", "SIH_GUST_W20", "SIH_GUST_ALT")
    assert all(f"PARAM_DEFINE_FLOAT({n}, " in relay and n not in params for n in wind)
    assert "PARAM_DEFINE_INT32(SIH_GUST_SEED, 1);" in relay
    used = set(__import__("re").findall(r'param_find\("(SIH_(?:WIND|KDV2|GUST)_\w+)"\)', sih))
    assert used == {*wind, "SIH_GUST_SEED"}, used
    posix = tree / "ROMFS/px4fmu_common/init.d-posix/airframes"
    assert "\t10044_sihsim_hex\n\t7900_hexagen_s550  # hexagen\n" in (posix / "CMakeLists.txt").read_text()
    wrapper = (posix / "7900_hexagen_s550").read_text()
    assert "param set SIH_VEHICLE_TYPE 4\n" in wrapper
    assert wrapper.endswith(". ${R}etc/init.d/airframes/7900_hexagen_s550\n")
    # MAVLink offboard setpoints reach a mode standing in for Offboard: both gates opened, nothing else
    receiver = (tree / "src/modules/mavlink/mavlink_receiver.cpp").read_text()
    assert receiver.count("|| offboard_replaced(vehicle_status)) { // hexagen") == 2
    assert receiver.count("static bool offboard_replaced(") == 1
    assert (tree / "src/lib/hexa_control/px4/CMakeLists.txt").is_file()
    assert not (tree / "src/lib/hexa_control/px4/hexa_robust_control").exists()
    assert (tree / "src/modules/hexa_robust_control/HexaRobustControl.cpp").is_file()
    files = [p for p in tree.rglob("*") if p.is_file()]
    before = {p: os.stat(p).st_mtime_ns for p in files}
    text = {p: p.read_text() for p in files}
    install(ROOT / "generated", tree, test_reference=True)  # again: nothing changes, no file is rewritten
    assert {p: os.stat(p).st_mtime_ns for p in files} == before and {p: p.read_text() for p in files} == text
    board = (tree / "boards/px4/sitl/default.px4board").read_text()
    assert board.count("CONFIG_MODULES_HEXA_ROBUST_CONTROL=y") == 1
    assert "\tHexaControlStatus.msg\n" in (tree / "msg/CMakeLists.txt").read_text()
    assert (tree / "src/lib/CMakeLists.txt").read_text().count("add_subdirectory(hexa_control/px4 hexa_control)") == 1
    assert 'add_topic("hexa_control_status", 0);' in (tree / "src/modules/logger/logged_topics.cpp").read_text()
    (tree / "src/modules/logger/logged_topics.cpp").write_text("// another PX4\n")
    with pytest.raises(PX4Error, match="not the PX4 version hexagen was written for"):
        install(ROOT / "generated", tree)
    # a tree it does not know is refused before anything is written
    other = tmp_path / "other"
    _stand_in_px4_tree(other)
    (other / "src/modules/mavlink/mavlink_receiver.cpp").write_text("// another PX4\n")
    before = {p: p.read_bytes() for p in other.rglob("*") if p.is_file()}
    with pytest.raises(PX4Error, match="offboard setpoint gates"):
        install(ROOT / "generated", other, test_reference=True)
    assert {p: p.read_bytes() for p in other.rglob("*") if p.is_file()} == before
    with pytest.raises(PX4Error, match="not a PX4-Autopilot tree"):
        install(ROOT / "generated", tmp_path)


def test_install_enables_the_module_in_the_board_named(tmp_path):
    """`hexagen px4 install --board px4_fmu-v6x_default` enables the module in that board's
    configuration (PX4's layout boards/VENDOR/MODEL/LABEL.px4board) and nowhere else; a target
    that is not VENDOR_MODEL_LABEL, or a board the tree does not have, is one clear error."""
    from conftest import ROOT
    from hexagen.verify.px4.sitl import PX4Error, board_file, install

    assert board_file("px4_fmu-v6x_default") == "boards/px4/fmu-v6x/default.px4board"
    assert board_file("px4_sitl_default") == "boards/px4/sitl/default.px4board"
    assert board_file("cubepilot_cubeorange_default") == "boards/cubepilot/cubeorange/default.px4board"
    tree = tmp_path / "px4"
    _stand_in_px4_tree(tree)
    (tree / "boards/px4/fmu-v6x").mkdir(parents=True)
    (tree / "boards/px4/fmu-v6x/default.px4board").write_text("CONFIG_MODULES_MC_RATE_CONTROL=y\n")
    install(ROOT / "generated", tree, board="px4_fmu-v6x_default")
    assert "CONFIG_MODULES_HEXA_ROBUST_CONTROL=y" in (tree / "boards/px4/fmu-v6x/default.px4board").read_text()
    assert "HEXA_ROBUST" not in (tree / "boards/px4/sitl/default.px4board").read_text()
    with pytest.raises(PX4Error, match="no such board"):
        install(ROOT / "generated", tree, board="px4_fmu-v5_default")
    with pytest.raises(PX4Error, match="not a PX4 build target"):
        install(ROOT / "generated", tree, board="fmu-v6x")
    with pytest.raises(PX4Error, match="SITL test's reference module"):
        install(ROOT / "generated", tree, test_reference=True, board="px4_fmu-v6x_default")


@pytest.mark.parametrize("name", ["s550", "s550-integral"])
def test_module_prints_fixed_width_integers_portably(designs, name):
    """PX4 builds NuttX boards with -Werror -Wformat, and there uint32_t is unsigned long: the
    module's messages (freshly rendered) print no integer with a bare %u or %lu (PRIu32 and
    friends instead). Seen here: fmu-v6x refuses `period %u us` of PERIOD_US and builds PRIu32."""
    import re

    from hexagen.codegen.render import render

    files = render(designs[name])
    sources = [t for f, t in files.items() if f.startswith("px4/hexa_robust_control/") and f.endswith(".cpp")]
    assert sources
    calls = [fmt for text in sources for fmt in re.findall(r'PX4_(?:INFO|WARN|ERR)\((".*?)\);', text, flags=re.S)]
    assert calls
    for fmt in calls:
        assert not re.search(r"%l?u", fmt), fmt


def test_cli_install_with_test_modules_puts_them_into_sitl_only(tmp_path):
    """`hexagen px4 install --test-modules --board px4_sitl_default --board px4_fmu-v6x_default`, as
    CI types it: the SIH tests' modules enabled in SITL's board (so that the tests' own install leaves
    the board configuration as built: no re-configure, no whole rebuild), not in the NuttX board's;
    without the flag, neither board gets them."""
    import subprocess
    import sys

    from conftest import ROOT

    def cli(tree, *extra):
        (tree / "boards/px4/fmu-v6x").mkdir(parents=True, exist_ok=True)
        (tree / "boards/px4/fmu-v6x/default.px4board").touch()
        r = subprocess.run([sys.executable, "-m", "hexagen", "px4", "install", "--tree", str(tree), "--airframe",
                            "s550", "--generated", str(ROOT / "generated"), "--board", "px4_sitl_default",
                            "--board", "px4_fmu-v6x_default", *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        return [(tree / f"boards/px4/{b}/default.px4board").read_text() for b in ("sitl", "fmu-v6x")]

    _stand_in_px4_tree(tmp_path / "a")
    sitl, v6x = cli(tmp_path / "a", "--test-modules")
    assert "CONFIG_MODULES_HEXA_SITL_REFERENCE=y" in sitl and "CONFIG_MODULES_HEXA_SITL_RELAY=y" in sitl
    assert "HEXA_SITL" not in v6x and "CONFIG_MODULES_HEXA_ROBUST_CONTROL=y" in v6x
    _stand_in_px4_tree(tmp_path / "b")
    sitl, v6x = cli(tmp_path / "b")
    assert "HEXA_SITL" not in sitl + v6x


def test_each_px4_verb_has_its_own_help():
    """`hexagen px4 VERB --help`, as a user types it, prints that verb's usage and options alone
    (install's has --test-modules and not --laps; sitl's --speed and --laps, not --board), exit 0."""
    import subprocess
    import sys

    from hexagen.__main__ import PX4_VERBS

    own = {"install": ["--board", "--test-modules"], "build": ["--board"], "size": ["--board"],
           "sitl": ["--laps", "--speed", "--record", "--wind"], "failsafe": ["--speed"],
           "analyse": ["--ulog", "--record", "--wind"], "noise": ["--ulog", "--predict", "--order"],
           "boots": ["--record"], "winds": ["--record"], "rotors": ["--ulog", "--record"],
           "envelope": ["--ulog", "--record"]}
    assert set(own) == set(PX4_VERBS)
    every = {o for opts in own.values() for o in opts}
    for verb, opts in own.items():
        r = subprocess.run([sys.executable, "-m", "hexagen", "px4", verb, "--help"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith(f"usage: hexagen px4 {verb} "), r.stdout[:80]
        for o in every:
            assert (o in r.stdout) == (o in opts), (verb, o)


def test_install_refuses_a_sih_another_hexagen_patched(tmp_path):
    """A tree whose SIH holds another version of hexagen's rotor or wind patch (an earlier hexagen's)
    is refused with what to do, one line naming the file, and nothing in the tree is written."""
    from conftest import ROOT
    from hexagen.verify.px4.sitl import PX4Error, install

    for old, new in (("hexagen_rotors(_u, _T_MAX, _Q_MAX, _L_ROLL, _L_PITCH, _T_B, _Mt_B);",
                      "hexagen_rotors(_u, _T_MAX, _Q_MAX, _L_ROLL, _L_ROLL, _T_B, _Mt_B);"),
                     ("&hexagen_gust_seed);", "&hexagen_seed);")):
        tree = tmp_path / old[:12].strip("_(&")
        _stand_in_px4_tree(tree)
        install(ROOT / "generated", tree, test_reference=True)
        sih = tree / "src/modules/simulation/simulator_sih/sih.cpp"
        assert sih.read_text().count(old) == 1
        sih.write_text(sih.read_text().replace(old, new))
        lib = tree / "src/lib/hexa_control"
        for p in lib.rglob("*.h"):
            p.unlink()
        with pytest.raises(PX4Error, match=r"sih\.cpp: SIH holds another version of hexagen's .* patch"):
            install(ROOT / "generated", tree, test_reference=True)
        assert not any(lib.rglob("*.h")), "written before the refusal"


def _record_verb(verb: str, path):
    """`hexagen px4 VERB --record PATH` as a user types it (a verb of SIH records: rotors, envelope)."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "hexagen", "px4", verb, "--record", str(path)],
                          capture_output=True, text=True)


def test_px4_rotors_prints_the_table_and_judges_the_records(tmp_path):
    """`hexagen px4 rotors --record FILE`, as a user types it: the docs' table of the recorded rotor
    losses, exit 0; a record whose hexagen loss went farther than the stock's: a FAIL line, exit 1; a
    missing file: one error line, exit 2."""
    from conftest import ROOT

    records = ROOT / "docs" / "px4-sih-rotor-losses.json"

    def rotors(path):
        return _record_verb("rotors", path)

    r = rotors(records)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() in (ROOT / "docs" / "px4.md").read_text()
    bad = json.loads(records.read_text())
    hexa = next(x for x in bad[0]["losses"] if x["who"] == "hexagen" and x["path"] == "hover")
    hexa["pushed_m"] = 5.0
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    r = rotors(tmp_path / "bad.json")
    assert r.returncode == 1 and "FAIL:" in r.stdout and "pushed 5.00 m" in r.stdout, r.stdout[-400:]
    r = rotors(tmp_path / "none.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr


def test_px4_envelope_prints_the_table_and_judges_the_records(tmp_path):
    """`hexagen px4 envelope --record FILE`, as a user types it: docs/envelope.md's SIH table of the
    recorded boots, exit 0; a record whose cruise fell short of the cruise needed, or whose estimate
    was off past ESTIMATE_ERROR_MAX_MPS: a FAIL line each, exit 1; a missing file: one error line, exit 2."""
    from conftest import ROOT

    records = ROOT / "docs" / "px4-sih-envelope.json"

    def envelope(path):
        return _record_verb("envelope", path)

    r = envelope(records)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() in (ROOT / "docs" / "envelope.md").read_text()
    for key, value, why in (("cruise_mps", 0.9, "cruise 0.90 m/s < 0.9"), ("error_z_mps", 0.46, "past 0.45 m/s")):
        bad = json.loads(records.read_text())
        bad[1]["manoeuvres"]["3 m descent"][key] = value
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        r = envelope(tmp_path / "bad.json")
        assert r.returncode == 1 and r.stdout.count("FAIL:") == 1 and why in r.stdout, r.stdout[-400:]
    r = envelope(tmp_path / "none.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error: "), r.stderr


def test_cli_px4_noise_refuses_a_bad_order_and_a_missing_log(tmp_path):
    """`hexagen px4 noise` as a user types it: --order outside 1-10 is one line naming the flag and
    its range, a ULog that is not there one line naming it; both a non-zero exit."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "hexagen", "px4", "noise", "--ulog", str(tmp_path / "a.ulg"),
                        "--order", "0", "--predict", "s550-tuned"], capture_output=True, text=True)
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0 and "--order 0" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "hexagen", "px4", "noise", "--ulog", str(tmp_path / "a.ulg"),
                        "--predict", "s550-tuned"], capture_output=True, text=True)
    assert r.returncode != 0 and r.stderr.strip().count("\n") == 0 and "a.ulg" in r.stderr, r.stderr
