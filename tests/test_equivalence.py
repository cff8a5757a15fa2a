"""The C controller, mixer and PX4 conversion against the independent float64 reference of
verify/oracle/reference.py (written from the mathematics: gain matrix, the design model's CasADi
feedback linearisation, linear programs for the mixer, rotation matrices).

Everything the C outputs is compared: status codes, the wrench, the virtual inputs, rotor
thrusts, speeds, commands (channel order), rotor momentum and saturation flags.

Tolerance (float32 rounding): |c - ref| <= 64 ε · magnitude, ε = 2⁻²⁴. The magnitude is the
first-order error propagation of the C's arithmetic: for the laws Σ (|K| + γ|L|) |e| over
the magnitudes of the error terms; for the feedback linearisation |y| + Σ |∂y/∂inᵢ| |inᵢ| with
the design model's own Jacobian. Each output is a chain of at most 12-term sums and ~6 further
operations and one cosf/sinf (≤ 2 ulp), each contributing at most one ε of its magnitude
(Higham, γ_n = nε/(1 - nε)), constants rounded once to float32: < 32 ε · magnitude; 64 leaves
a factor two. Rotor speeds and commands inherit the thrust bound through √ and the concave
thrust-curve inverse u(·): |√a - √b| ≤ √|a - b|, |u(a) - u(b)| ≤ u(|a - b|). A flag or status
whose deciding quantity lies within the tolerance of its threshold is not compared (the
reference says which); where the yaw error is within rounding of ±π both wraps are accepted.

Sampling is stratified so that every branch is exercised on its own (the quotas below are
asserted, so the counts are true): per airframe, for the controller
CONTROLLER_STRATA (linear region first), then each non-finite and out-of-range input; for the
mixer MIXER_STRATA; for hexa_state_from_px4 PX4_STRATA.
"""

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from conftest import AIRFRAME_NAMES, EQUIV_NAMES
from hexagen.verify.oracle import reference as R

pytestmark = pytest.mark.verify  # part of `hexagen verify`

EPS = 2.0**-24

CONTROLLER_STRATA = {
    "linear": 3000,  # no clamp active, γ inside its range, |ψ - ψ_ref| < π
    "tilt": 200,  # tilt compensation at its limit
    "thrust_high": 200,
    "thrust_low": 200,
    "torque_x": 150,
    "torque_y": 150,
    "torque_z": 150,
    "gamma_clamp": 200,  # some γ beyond γ_limit, negative or NaN
    "yaw_wrap": 200,  # |ψ - ψ_ref| > π: the error wraps
    "gyroscopic": 200,  # |Ω| and the body rates large, no torque clamp
}
POSITION_LIMIT_STRATUM = 300
"""Cases of the stratum "position_limit" (horizontal position error beyond the airframe's
position_error_limit, no other clamp), for airframes that have one."""


def controller_strata(lw) -> dict:
    """CONTROLLER_STRATA, plus "position_limit" where the airframe limits the position error."""
    return {**CONTROLLER_STRATA, **({"position_limit": POSITION_LIMIT_STRATUM} if lw.position_error_limit > 0 else {})}


MIXER_STRATA = {
    "inside": 400,  # M⁺ w inside the rotor box: no flag
    "roll_pitch": 150,  # roll/pitch scaled down
    "thrust_high": 150,
    "thrust_low": 150,
    "yaw": 150,  # only yaw given up
}
LOST_STRATA = {
    "lost_held": 20,  # a rotor lost, the wrench delivered whole (yaw held)
    "lost_yaw": 30,  # yaw moved from its by-product only part of the way: released
    "lost_roll_pitch": 20,  # roll/pitch scaled down on five rotors
    "lost_thrust": 20,  # collective thrust moved into the five rotors' range
}
"""Per lost rotor (output channel 1..6), hexa_mixer_step_lost's cases."""
PX4_STRATA = {"normal": 400, "yaw_wrap": 100, "near_singular": 100}
QUAT_STRATA = {"unit": 300, "scaled": 100, "near_singular": 100, "not_a_rotation": 50}


def f32(x):
    return np.float32(x).astype(np.float64)


# ----------------------------------------------------------------- controller cases


# error scales per stratum: position, velocity, attitude (rad), rate error, yaw error, γ / γ_design
_SCALES = {
    "linear": (0.3, 0.3, 0.3, 0.3, 0.05, 1.5),
    "tilt": (0.1, 0.1, 1.2, 0.1, 0.02, 1.0),
    "thrust_high": (0.2, 0.2, 0.3, 0.1, 0.02, 1.0),
    "thrust_low": (0.2, 0.2, 0.3, 0.1, 0.02, 1.0),
    "torque_x": (1.0, 1.0, 0.8, 8.0, 0.02, -0.95),  # γ up to 0.95 γ_limit
    "torque_y": (1.0, 1.0, 0.8, 8.0, 0.02, -0.95),
    "torque_z": (0.1, 0.1, 0.2, 8.0, 3.0, -0.95),
    "gamma_clamp": (0.3, 0.3, 0.3, 0.3, 0.05, 1.0),
    "yaw_wrap": (0.3, 0.3, 0.3, 0.3, 0.05, 1.0),
    "gyroscopic": (0.1, 0.1, 0.2, 0.2, 0.02, 1.0),
    "position_limit": (5.0, 0.3, 0.3, 0.3, 0.05, 1.0),
}


def _controller_proposal(rng, lw, stratum):
    """A random case aimed at `stratum`; it is accepted only if the reference classifies it so."""
    af = lw.af
    sp, sv, sa, sr, sy, sg = _SCALES[stratum]
    ref = {"position": rng.uniform(-50, 50, 3), "velocity": rng.uniform(-10, 10, 3),
           "acceleration": rng.uniform(-3, 3, 3) * (rng.random() < 0.7)}
    x = np.empty(12)
    x[[0, 2, 4]] = ref["position"] + rng.uniform(-sp, sp, 3)
    x[[1, 3, 5]] = ref["velocity"] + rng.uniform(-sv, sv, 3)
    x[[6, 8]] = rng.uniform(-sa, sa, 2)
    x[[7, 9]] = rng.uniform(-sr, sr, 2)
    x[10] = rng.uniform(-math.pi, math.pi)
    ref["yaw"] = x[10] + rng.uniform(-sy, sy)
    ref["yaw_rate"] = rng.uniform(-2, 2)
    x[11] = ref["yaw_rate"] + rng.uniform(-sr, sr)
    if stratum == "yaw_wrap":  # ψ and ψ_ref on either side of ±π
        side = rng.choice([-1, 1])
        x[10] = side * rng.uniform(math.pi - 0.05, math.pi)
        ref["yaw"] = -side * rng.uniform(math.pi - 0.05, math.pi)
    if stratum == "thrust_high":
        x[5] = ref["velocity"][2] - rng.uniform(1, 10)
        x[4] = ref["position"][2] - rng.uniform(0.5, 10)
    if stratum == "thrust_low":
        x[5] = ref["velocity"][2] + rng.uniform(1, 10)
        x[4] = ref["position"][2] + rng.uniform(0.5, 10)
    om_max = 2 * math.sqrt(af.thrust_max / af.thrust_coefficient)
    om = rng.uniform(-0.2, 0.2) * om_max
    if stratum == "gyroscopic":
        om = rng.choice([-1, 1]) * rng.uniform(0.3, 1.0) * om_max
        x[[7, 9]] = rng.choice([-1, 1], 2) * rng.uniform(2, 6, 2)
        x[11] = ref["yaw_rate"] = rng.uniform(-3, 3)
    design_gamma = {n: s for n, s in zip(R.SUBSYSTEM_ORDER, _design_gammas(lw), strict=True)}
    top = {n: (sg * design_gamma[n] if sg > 0 else -sg * lw.gains[n][3]) for n in R.SUBSYSTEM_ORDER}
    gamma = np.array([rng.uniform(0, top[n]) for n in R.SUBSYSTEM_ORDER])
    if stratum.startswith("torque"):  # no vertical error: the thrust stays inside its range
        x[4], x[5] = ref["position"][2], ref["velocity"][2]
    if stratum == "gamma_clamp":
        i = rng.integers(4)
        gamma[i] = rng.choice([-1.0, math.nan, 1.5 * lw.gains[R.SUBSYSTEM_ORDER[i]][3], 1e30])
    for k in ("position", "velocity", "acceleration"):
        ref[k] = f32(ref[k])
    ref["yaw"], ref["yaw_rate"] = float(f32(ref["yaw"])), float(f32(ref["yaw_rate"]))
    return f32(x), ref, float(f32(om)), f32(gamma)


def _design_gammas(lw):
    return [lw.af.tunings[n].gamma for n in R.SUBSYSTEM_ORDER]


def _controller_stratum(lw, res, x, ref, om, gamma):
    """The stratum a case belongs to by the reference's own classification (None: discard)."""
    c = res.clamps
    if res.status_ambiguous or res.alternatives:
        return None
    limits = [lw.gains[n][3] for n in R.SUBSYSTEM_ORDER]
    gamma_out = any(not (0 <= g <= lim) for g, lim in zip(gamma, limits, strict=True))
    wrap = abs(x[10] - ref["yaw"]) > math.pi
    any_clamp = c["position"] or c["tilt"] or c["thrust_high"] or c["thrust_low"] or any(c["torque"])
    if gamma_out:
        return "gamma_clamp"
    if wrap:
        return "yaw_wrap"
    for axis, hit in zip("xyz", c["torque"], strict=True):
        if hit:
            return f"torque_{axis}"
    if c["thrust_high"]:
        return "thrust_high"
    if c["thrust_low"]:
        return "thrust_low"
    if c["tilt"]:
        return "tilt" if not c["position"] else None
    if c["position"]:
        return "position_limit"
    if not any_clamp:
        om_max = 2 * math.sqrt(lw.af.thrust_max / lw.af.thrust_coefficient)
        gyro = abs(om) > 0.25 * om_max and np.abs(x[[7, 9]]).max() > 2.0
        return "gyroscopic" if gyro else "linear"
    return None


def controller_cases(lw, seed):
    """Yields (stratum, x, ref, Ω, γ) until every quota of CONTROLLER_STRATA is filled, then the
    non-finite and out-of-range cases of every input."""
    rng = np.random.default_rng(seed)
    strata = controller_strata(lw)
    need = dict(strata)
    for stratum in strata:
        tries = 0
        while need[stratum] > 0:
            tries += 1
            assert tries < 200 * strata[stratum], f"stratum {stratum} cannot be filled"
            x, ref, om, gamma = _controller_proposal(rng, lw, stratum)
            res = R.controller(lw, gamma, x, ref, om)
            got = _controller_stratum(lw, res, x, ref, om, gamma)
            if got == stratum:
                need[stratum] -= 1
                yield stratum, x, ref, om, gamma, res
    base_x = np.zeros(12)
    base_x[4] = 3.0
    base = R.controller_inputs(base_x, {"position": [0, 0, 3.0], "velocity": [0, 0, 0],
                                        "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}, 0.0)
    gamma = f32([lw.gains[n][3] * 0.5 for n in R.SUBSYSTEM_ORDER])
    specials = []
    for i, kind in enumerate(R.CONTROLLER_INPUT_KINDS):
        for bad in (math.nan, math.inf, -math.inf):
            specials.append(("nonfinite", {i: bad}))
        for sign in (1, -1):
            specials.append(("range", {i: sign * 1.5 * lw.limits[kind]}))
        specials.append(("nonfinite_and_range", {i: math.nan, (i + 7) % 24: 3e38}))
    for stratum, change in specials:
        v = base.copy()
        for i, val in change.items():
            v[i] = val
        x, ref, om = _unpack_inputs(v)
        yield stratum, x, ref, om, gamma, R.controller(lw, gamma, x, ref, om)


def _unpack_inputs(v):
    ref = {"position": v[12:15], "velocity": v[15:18], "acceleration": v[18:21], "yaw": float(v[21]),
           "yaw_rate": float(v[22])}
    return v[:12].copy(), ref, float(v[23])


def _matches(got_w, got_u, res):
    return (np.all(np.abs(got_w - res.wrench) <= res.tol_wrench + 1e-30)
            and np.all(np.abs(got_u - res.virtual) <= res.tol_virtual + 1e-30))


def check_controller(lw, res, status, got_w, got_u, case) -> float:
    """Assert one controller output against the reference; returns the error as a fraction of the bound."""
    if res.status < 0:
        assert status == res.status, case
        assert got_w.tolist() == [np.float32(lw.af.mass * lw.af.gravity), 0, 0, 0] and not got_u.any(), case
        return 0.0
    candidates = [res, *res.alternatives]
    assert any(_matches(got_w, got_u, c) for c in candidates), (case, got_w, res.wrench, got_u, res.virtual)
    if not res.status_ambiguous:
        assert status == res.status, (case, res.clamps)
    return float(np.max(np.abs(got_w - res.wrench) / (res.tol_wrench + 1e-30)))


@pytest.mark.parametrize("name", EQUIV_NAMES)
def test_controller_matches_reference_per_stratum(built, laws, name):
    g, lw = built[name], laws[name]
    cfg = g.config()
    counts, worst = Counter(), 0.0
    for stratum, x, ref, om, gamma, res in controller_cases(lw, 10 + EQUIV_NAMES.index(name)):
        for i, gm in enumerate(gamma):
            cfg.gamma[i] = gm
        status, out = g.controller(cfg, x, ref, om)
        got_w = np.array([out.wrench.thrust, *out.wrench.torque])
        got_u = np.array(out.virtual_input)
        worst = max(worst, check_controller(lw, res, status, got_w, got_u, (stratum, x.tolist(), ref, om, gamma)))
        counts[stratum] += 1
    for stratum, n in controller_strata(lw).items():
        assert counts[stratum] == n
    assert counts["nonfinite"] == 72 and counts["range"] == 48 and counts["nonfinite_and_range"] == 24
    print(f"{name}: controller cases per stratum {dict(counts)}; worst wrench error {worst:.3f} of the bound")


# ----------------------------------------------------------------- mixer cases


def _mixer_proposal(rng, lw, stratum):
    af = lw.af
    fmin, fmax = af.thrust_min, af.thrust_max
    if stratum == "inside":
        f = rng.uniform(fmin + 0.02 * (fmax - fmin), fmax - 0.02 * (fmax - fmin), 6)
        return f32(lw.M @ f)
    tmin, tmax = lw.thrust_range
    lim = lw.torque_limit
    T = rng.uniform(tmin + 0.2 * (tmax - tmin), tmax - 0.2 * (tmax - tmin))
    tau = rng.uniform(-0.2, 0.2, 3) * lim
    if stratum == "roll_pitch":
        tau[:2] = rng.uniform(-2.0, 2.0, 2) * lim[:2]
    elif stratum == "thrust_high":
        T = rng.uniform(0.9, 1.5) * tmax
    elif stratum == "thrust_low":
        T = tmin - rng.uniform(0.0, 0.5) * tmax
    elif stratum == "yaw":
        tau[2] = rng.choice([-1, 1]) * rng.uniform(0.5, 3.0) * lim[2]
    return f32([T, *tau])


def _mixer_stratum(res):
    if res.ambiguous:
        return None
    f = res.saturation
    if f == 0:
        return "inside"
    if f & R.SAT_ROLL_PITCH:
        return "roll_pitch"
    if f & R.SAT_THRUST:
        return "thrust"
    return "yaw" if (f & 0x7) == R.SAT_YAW else None


def mixer_cases(lw, seed):
    rng = np.random.default_rng(seed)
    tmin, tmax = lw.thrust_range
    for stratum, quota in MIXER_STRATA.items():
        n = tries = 0
        while n < quota:
            tries += 1
            assert tries < 200 * quota, f"stratum {stratum} cannot be filled"
            w = _mixer_proposal(rng, lw, stratum)
            res = R.mixer(lw, w)
            got = _mixer_stratum(res)
            if got == "thrust":
                got = "thrust_high" if w[0] > 0.5 * (tmin + tmax) else "thrust_low"
            if got == stratum:
                n += 1
                yield stratum, w, res
    for j in range(4):
        for bad in (math.nan, math.inf, -math.inf):
            w = np.array([10.0, 0.1, 0.1, 0.01])
            w[j] = bad
            yield "nonfinite", w, R.mixer(lw, w)
        for sign in (1, -1):
            w = np.array([10.0, 0.1, 0.1, 0.01])
            w[j] = sign * 2 * lw.limits["mixer_input"]
            yield "range", w, R.mixer(lw, w)


def _lost_proposal(rng, lw, stratum, dead):
    af = lw.af
    fmin, fmax = af.thrust_min, af.thrust_max
    if stratum == "lost_held":  # five live rotors inside their box, the dead one at zero
        f = rng.uniform(fmin + 0.02 * (fmax - fmin), fmax - 0.02 * (fmax - fmin), 6)
        f[dead] = 0.0
        w = lw.M @ f
        w[3] *= rng.uniform(0.0, 0.3)  # a yaw the five rotors' null direction can still reach
        return f32(w)
    weight = af.mass * af.gravity
    T = rng.uniform(0.6, 1.6) * weight
    tau = rng.uniform(-0.1, 0.1, 3) * lw.torque_limit
    if stratum == "lost_roll_pitch":
        tau[:2] = rng.uniform(-1.5, 1.5, 2) * lw.torque_limit[:2]
    elif stratum == "lost_thrust":
        T = rng.choice([rng.uniform(0.0, 0.3), rng.uniform(4.5, 7.0)]) * weight
    elif stratum == "lost_yaw":
        tau[2] = rng.uniform(-1.0, 1.0) * lw.torque_limit[2]
    return f32([T, *tau])


def _lost_stratum(res):
    """The six-rotor strata (_mixer_stratum), named for a lost rotor: "inside" is the wrench held whole."""
    s = _mixer_stratum(res)
    return None if s is None else "lost_held" if s == "inside" else f"lost_{s}"


def lost_mixer_cases(lw, seed):
    """(stratum, wrench, lost channel, reference) for each output channel and LOST_STRATA, then a
    channel out of range."""
    rng = np.random.default_rng(seed)
    for ch in range(1, 7):
        dead = int(np.flatnonzero(lw.channel == ch - 1)[0])
        for stratum, quota in LOST_STRATA.items():
            n = tries = 0
            while n < quota:
                tries += 1
                assert tries < 400 * quota, f"channel {ch}: stratum {stratum} cannot be filled"
                w = _lost_proposal(rng, lw, stratum, dead)
                res = R.mixer(lw, w, ch)
                if _lost_stratum(res) == stratum:
                    n += 1
                    yield stratum, w, ch, res
    for ch in (7, 255):
        w = f32([10.0, 0.1, 0.1, 0.01])
        yield "range", w, ch, R.mixer(lw, w, ch)


def check_mixer(lw, res, status, saturation, thrust, omega, cmd, normalised, momentum, case) -> float:
    """Assert one mixer output against the reference; returns the rotor-thrust error as a fraction of the bound."""
    if res.status < 0:
        assert status == res.status and saturation == 0, case
    elif not res.ambiguous:
        assert status == res.status, case
    assert (saturation & ~res.ambiguous) == (res.saturation & ~res.ambiguous), (case, saturation, res)
    assert np.all(np.abs(thrust - res.thrust) <= res.tol_thrust), (case, thrust, res.thrust)
    assert np.all(np.abs(omega - res.omega) <= res.tol_omega), (case, omega, res.omega)
    assert np.all(np.abs(cmd - res.command) <= res.tol_command), (case, cmd, res.command)
    assert np.all(np.abs(normalised - res.thrust_normalised) <= res.tol_normalised), (case, normalised, res)
    assert abs(momentum - res.rotor_momentum) <= res.tol_momentum, case
    assert np.all((thrust >= f32(lw.af.thrust_min)) & (thrust <= f32(lw.af.thrust_max))), case  # float32 limits
    assert np.all((cmd >= 0) & (cmd <= 1)), case
    return float(np.max(np.abs(thrust - res.thrust) / res.tol_thrust))


@pytest.mark.parametrize("name", EQUIV_NAMES)
def test_mixer_matches_reference_per_stratum(built, laws, name):
    g, lw = built[name], laws[name]
    counts, worst = Counter(), 0.0
    for stratum, w, res in mixer_cases(lw, 20 + EQUIV_NAMES.index(name)):
        status, out = g.mixer(w[0], w[1:])
        err = check_mixer(lw, res, status, out.saturation, np.array(out.thrust), np.array(out.omega),
                          np.array(out.command), np.array(out.thrust_normalised), out.rotor_momentum,
                          (stratum, w.tolist()))
        worst = max(worst, err)
        counts[stratum] += 1
    for stratum, n in MIXER_STRATA.items():
        assert counts[stratum] == n
    assert counts["nonfinite"] == 12 and counts["range"] == 8
    print(f"{name}: mixer cases per stratum {dict(counts)}; worst rotor-thrust error {worst:.3f} of the bound")


@pytest.mark.parametrize("name", EQUIV_NAMES)
def test_lost_rotor_mixer_matches_reference_per_stratum(built, laws, name):
    """hexa_mixer_step_lost against the reference's own five-rotor mixer (its allocation, scipy's
    pinv and null space, LPs), for every lost channel and stratum; the dead rotor idle."""
    g, lw = built[name], laws[name]
    counts, worst = Counter(), 0.0
    for stratum, w, ch, res in lost_mixer_cases(lw, 60 + EQUIV_NAMES.index(name)):
        status, out = g.mixer(w[0], w[1:], ch)
        err = check_mixer(lw, res, status, out.saturation, np.array(out.thrust), np.array(out.omega),
                          np.array(out.command), np.array(out.thrust_normalised), out.rotor_momentum,
                          (stratum, ch, w.tolist()))
        worst = max(worst, err)
        counts[stratum] += 1
        if stratum != "range":
            assert out.lost_channel == ch and out.command[ch - 1] == np.float32(R.command_of(lw, lw.af.thrust_min
                                                                                            / lw.af.thrust_max))
    for stratum, n in LOST_STRATA.items():
        assert counts[stratum] == 6 * n
    assert counts["range"] == 2
    print(f"{name}: lost-rotor mixer cases per stratum {dict(counts)}; worst rotor-thrust error {worst:.3f} "
          "of the bound")


def test_lost_rotor_mixer_holds_hover_heading_on_five_rotors(built, laws):
    """At hover with no torque asked, five rotors of the alternating hexacopter hold the heading only
    on the boundary (Du et al.: the opposite rotor at zero, the other four a rectangle): the mixer
    reaches it exactly, yaw torque zero, every lost channel."""
    g, lw = built["s550"], laws["s550"]
    weight = lw.af.mass * lw.af.gravity
    for ch in range(1, 7):
        _, out = g.mixer(weight, [0.0, 0.0, 0.0], ch)
        f = np.array(out.thrust, dtype=float)
        assert abs(lw.M[0] @ f - weight) <= 1e-5 * weight
        assert np.all(np.abs(lw.M[1:] @ f) <= 1e-5), (ch, f)
        assert np.sum(f <= lw.af.thrust_min + 1e-6) == 2, (ch, f)  # the lost rotor and its opposite


@pytest.mark.parametrize("name", ["s550", "s550-permuted"])
def test_lost_channel_of_every_failure_mask(built, laws, name):
    """hexa_mixer_lost_channel over every mask of the six motors and some bits above: none lost gives
    0, exactly one the channel (the reference's five-rotor mixer exists for each), two or more the
    hand-over answer; bits above the six motors are no rotor of the airframe."""
    g, lw = built[name], laws[name]
    none_fits = 0xFF
    for mask in range(1 << 8):
        ours = [c for c in range(1, 7) if mask >> (c - 1) & 1]
        want = 0 if not ours else ours[0] if len(ours) == 1 else none_fits
        if len(ours) == 1:
            assert R.lost_rotor_table(lw, int(np.flatnonzero(lw.channel == ours[0] - 1)[0])) is not None
        assert g.mixer_lost_channel(mask) == want, (name, bin(mask))
    assert g.mixer_lost_channel(1 << 31) == 0


# ----------------------------------------------------------------- PX4 conversion cases


def px4_cases(lw, seed):
    rng = np.random.default_rng(seed)
    for stratum, n in PX4_STRATA.items():
        for _ in range(n):
            pos, vel = f32(rng.uniform(-50, 50, 3)), f32(rng.uniform(-10, 10, 3))
            roll, pitch, yaw = rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
            if stratum == "yaw_wrap":
                yaw = rng.uniform(-1000, 1000)
            if stratum == "near_singular":  # |cos pitch| around the 1e-3 threshold
                c = lw.pitch_singular * math.exp(rng.uniform(math.log(0.3), math.log(10)))
                pitch = rng.choice([-1, 1]) * math.acos(c)
            rates = f32(rng.uniform(-2, 2, 3))
            yield stratum, pos, vel, *(float(f32(v)) for v in (roll, pitch, yaw)), rates
    base = np.zeros(12)
    kinds = ["position"] * 3 + ["velocity"] * 3 + ["angle"] * 3 + ["rate"] * 3
    for i, kind in enumerate(kinds):
        for bad in (math.nan, math.inf, -math.inf, 1.5 * lw.limits[kind], -1.5 * lw.limits[kind]):
            v = base.copy()
            v[i] = bad
            yield ("nonfinite" if not math.isfinite(bad) else "range"), v[0:3], v[3:6], v[6], v[7], v[8], v[9:12]


def check_px4(lw, case, status, x) -> str:
    """Assert one hexa_state_from_px4 output against the reference; returns the case's stratum
    (near_singular_refused for a refused near-singular case, threshold where the two sides of
    the pitch threshold cannot be told apart in float32)."""
    stratum, pos, vel, roll, pitch, yaw, rates = case
    want_status, want = R.state_from_px4(lw, pos, vel, roll, pitch, yaw, rates)
    c = abs(math.cos(pitch)) if math.isfinite(pitch) else 1.0
    if abs(c - lw.pitch_singular) > 4 * EPS:
        assert status == want_status, case
    if status != 0:
        assert not np.any(x), case
        if stratum == "near_singular":
            stratum = "near_singular_refused"
        return stratum if status == want_status else "threshold"
    err = np.abs(x - want)
    err[10] = min(err[10], 2 * np.pi - err[10])  # yaw wraps
    mag = np.ones(12) + np.abs(want)
    mag[[7, 9, 11]] += np.abs(rates).sum() / c**2  # Euler rates scale with tan θ / cos θ
    mag[10] += abs(yaw)
    assert np.all(err <= 64 * EPS * mag), (case, x, want)
    return stratum


@pytest.mark.parametrize("name", EQUIV_NAMES)
def test_state_from_px4_matches_rotation_matrices(built, laws, name):
    """hexa_state_from_px4 against `reference.state_from_px4` (rotation matrices and the
    Euler-rate kinematics solved as a linear system). Tolerance: float32 with the 1/cos θ
    amplification of the Euler rates (θ̇, φ̇, ψ̇ scale with tan θ / cos θ near ±90°)."""
    g = built[name]
    counts = Counter()
    for case in px4_cases(laws[name], 30 + EQUIV_NAMES.index(name)):
        status, x = g.state_from_px4(*case[1:])
        counts[check_px4(laws[name], case, status, x)] += 1
    assert counts["nonfinite"] == 36 and counts["range"] == 24
    total = sum(counts[s] for s in (*PX4_STRATA, "near_singular_refused", "threshold"))
    assert total == sum(PX4_STRATA.values())
    assert counts["near_singular"] > 10 and counts["near_singular_refused"] > 10  # both sides of the threshold
    print(f"{name}: hexa_state_from_px4 cases per stratum {dict(counts)}")


def quat_cases(lw, seed):
    """(stratum, position, velocity, q (w, x, y, z), rates): random attitudes, the same scaled by up
    to ±5 % (PX4 normalises its estimate only approximately), pitch near ±90°, squared norms
    outside the documented range, and every entry non-finite."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    lo, hi = lw.quat_norm2
    for stratum, n in QUAT_STRATA.items():
        for _ in range(n):
            if stratum == "near_singular":
                c = lw.pitch_singular * math.exp(rng.uniform(math.log(0.3), math.log(10)))
                angles = [rng.uniform(-3, 3), rng.choice([-1, 1]) * math.acos(c), rng.uniform(-1, 1)]
                x, y, z, w = Rotation.from_euler("ZYX", angles).as_quat()
            else:
                x, y, z, w = Rotation.random(random_state=rng).as_quat()
            q = np.array([w, x, y, z])
            if stratum == "scaled":
                q *= rng.uniform(0.95, 1.05)
            if stratum == "not_a_rotation":
                q *= math.sqrt(rng.choice([rng.uniform(0, 0.9 * lo), rng.uniform(1.1 * hi, 4 * hi)]))
            pos, vel, rates = f32(rng.uniform(-50, 50, 3)), f32(rng.uniform(-10, 10, 3)), f32(rng.uniform(-2, 2, 3))
            yield stratum, pos, vel, f32(q), rates
    for i in range(4):
        for bad in (math.nan, math.inf, -math.inf):
            q = np.array([1.0, 0, 0, 0])
            q[i] = bad
            yield "nonfinite", np.zeros(3), np.zeros(3), q, np.zeros(3)


@pytest.mark.parametrize("name", ("s550", "typhoon-h480"))
def test_state_from_px4_quat_matches_scipy_rotation(built, laws, name):
    """hexa_state_from_px4_quat against `reference.state_from_px4_quat` (scipy's quaternion
    rotation, its ZYX angles, then the rotation-matrix reference); stratified, counts asserted.
    Tolerance as for hexa_state_from_px4, with the quaternion's own rounding (a few ε of the
    angles, amplified by 1/cos θ near the singularity) in the angle magnitudes."""
    g, lw = built[name], laws[name]
    counts = Counter()
    for stratum, pos, vel, q, rates in quat_cases(lw, 50 + EQUIV_NAMES.index(name)):
        status, x = g.state_from_px4_quat(pos, vel, q, rates)
        want_status, want = R.state_from_px4_quat(lw, pos, vel, q, rates)
        case = (stratum, pos, vel, q, rates)
        n2 = float(q @ q) if np.all(np.isfinite(q)) else 1.0
        pitch = -want[6] if want_status == 0 else 0.0
        c = abs(math.cos(pitch))
        # float32 rounding of sin(pitch) = 2(wy - xz) moves cos(pitch) by ~ε / cos(pitch) near ±90°
        near = (abs(c - lw.pitch_singular) <= 64 * EPS / max(c, 1e-6)
                or min(abs(n2 - lw.quat_norm2[0]), abs(n2 - lw.quat_norm2[1])) < 1e-6)
        if not near:
            assert status == want_status, case
        if status != 0:
            assert not np.any(x), case
            counts[f"{stratum} (refused)" if stratum == "near_singular" else stratum] += 1
            continue
        if want_status != 0:
            continue  # at a threshold float32 cannot decide
        err = np.abs(x - want)
        err[10] = min(err[10], 2 * np.pi - err[10])
        mag = np.ones(12) + np.abs(want)
        mag[[6, 8, 10]] += 8 / c  # the angles from a float32 quaternion: δθ ~ ε / cos θ
        mag[[7, 9, 11]] += np.abs(rates).sum() / c**2
        # the Euler rates scale with 1/cos θ and their sensitivity to θ with 1/cos² θ: the
        # quaternion's δθ ~ 4ε / cos θ moves them by up to |ω| 4ε / cos³ θ
        tol = 64 * EPS * mag
        tol[[7, 9, 11]] += np.abs(rates).sum() * 4 * EPS / c**3
        assert np.all(err <= tol), (case, x, want)
        counts[stratum] += 1
    assert counts["unit"] == QUAT_STRATA["unit"] and counts["scaled"] == QUAT_STRATA["scaled"]
    assert counts["not_a_rotation"] == QUAT_STRATA["not_a_rotation"] and counts["nonfinite"] == 12
    assert counts["near_singular"] > 10 and counts["near_singular (refused)"] > 10
    print(f"{name}: hexa_state_from_px4_quat cases per stratum {dict(counts)}")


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


# ----------------------------------------------------------------- the integrator


INTEGRATOR_STRATA = {
    "inside_limit": 1500,  # normal flight: position error inside the limit, no clamp, no flag: all integrate
    "limit_reached": 150,  # an action pushed onto its limit stops there
    "beyond_limit": 100,  # an action beyond its (lowered) limit may shrink, never grow
    "thrust_high": 100,  # z held up: the thrust beyond the collective range
    "thrust_low": 100,
    "tilt": 100,  # z held up: the tilt compensation at its limit, the thrust inside its range
    **{f"torque_{ax}_{d}": 60 for ax in "xyz" for d in ("pos", "neg")},  # ψ, θ, φ held by their torque clamp
    **{f"mixer_{f}": 50 for f in ("thrust_high", "thrust_low", "roll_pos", "roll_neg", "pitch_pos", "pitch_neg",
                                   "yaw_pos", "yaw_neg")},  # held by the last mixer step's flag alone
    "held_position": 150,  # x, y held: the error limited and closing at the hold speed or faster
    "push": 150,  # limited and closing slower: x, y integrate the limited error
    "shaped": 100,  # the caller's HEXA_SAT_SHAPED: z, x, y held in both directions, psi integrates
}
"""Integrator cases per stratum (airframes with integral action), each accepted only when the
reference's own branches say it is that case; the counts are asserted."""

_MIXER_FLAG = {"thrust_high": R.SAT_THRUST_HIGH, "thrust_low": R.SAT_THRUST_LOW, "roll_pos": R.SAT_ROLL_POS,
               "roll_neg": R.SAT_ROLL_NEG, "pitch_pos": R.SAT_PITCH_POS, "pitch_neg": R.SAT_PITCH_NEG,
               "yaw_pos": R.SAT_YAW_POS, "yaw_neg": R.SAT_YAW_NEG}
_AXIS_SUBSYSTEM = {"x": "phi", "y": "theta", "z": "psi", "roll": "phi", "pitch": "theta", "yaw": "psi"}
_ROW = {n: i for i, n in enumerate(R.SUBSYSTEM_ORDER)}


def _integrator_proposal(rng, lw, stratum):
    """(x, ref, Ω, γ, action, mixer flags) aimed at `stratum` (near hover unless the stratum needs more)."""
    ref = {"position": rng.uniform(-50, 50, 3), "velocity": rng.uniform(-3, 3, 3),
           "acceleration": rng.uniform(-1, 1, 3) * (rng.random() < 0.5)}
    x = np.empty(12)
    e = {"p": 0.25, "v": 0.3, "a": 0.05, "r": 0.2}
    if stratum.startswith("torque"):
        e["r"] = 0.5
    x[[0, 2, 4]] = ref["position"] + rng.uniform(-e["p"], e["p"], 3)
    x[[1, 3, 5]] = ref["velocity"] + rng.uniform(-e["v"], e["v"], 3)
    x[[6, 8]] = rng.uniform(-e["a"], e["a"], 2)
    x[[7, 9]] = rng.uniform(-e["r"], e["r"], 2)
    x[10] = rng.uniform(-math.pi, math.pi)
    ref["yaw"] = x[10] + rng.uniform(-0.02, 0.02)
    ref["yaw_rate"] = rng.uniform(-0.5, 0.5)
    x[11] = ref["yaw_rate"] + rng.uniform(-0.05, 0.05)
    gamma = np.array([lw.af.tunings[n].gamma * rng.uniform(0.5, 1.0) for n in R.SUBSYSTEM_ORDER])
    lims = np.array([R.integral_limit(lw, n, g) if n in lw.integral else 1.0
                     for n, g in zip(R.SUBSYSTEM_ORDER, gamma, strict=True)])
    action = rng.uniform(-0.5, 0.5, 4) * lims
    flags = 0
    side = rng.choice([-1.0, 1.0])
    if stratum in ("limit_reached", "beyond_limit"):
        i = rng.integers(4)
        action[i] = side * lims[i] * (rng.uniform(0.9999, 0.99999) if stratum == "limit_reached"
                                      else rng.uniform(1.05, 1.5))
    elif stratum == "thrust_high":
        x[4], x[5] = ref["position"][2] - rng.uniform(0.5, 5), ref["velocity"][2] - rng.uniform(1, 8)
    elif stratum == "thrust_low":
        x[4], x[5] = ref["position"][2] + rng.uniform(0.5, 5), ref["velocity"][2] + rng.uniform(1, 8)
    elif stratum == "tilt":
        x[[6, 8]] = rng.uniform(-1.2, 1.2, 2)
    elif stratum.startswith("torque"):
        _, ax, _d = stratum.split("_")
        if ax == "z":
            x[11] = ref["yaw_rate"] + side * rng.uniform(2, 8)
        else:  # roll and pitch have 10 times yaw's torque: a fast rotation away from level
            angle, rate = {"x": (8, 9), "y": (6, 7)}[ax]
            x[angle], x[rate] = side * rng.uniform(0.2, 0.6), side * rng.uniform(10, 20)
        x[{"x": 2, "y": 0, "z": 10}[ax]] += rng.uniform(-0.5, 0.5)  # the tracked output's error, either sign
    elif stratum.startswith("mixer"):
        flags = _MIXER_FLAG[stratum[len("mixer_"):]]
    elif stratum == "shaped":
        flags = R.SAT_SHAPED
    elif stratum in ("held_position", "push"):
        lim = lw.position_error_limit
        r, th = rng.uniform(1.2 * lim, 10 * lim), rng.uniform(-math.pi, math.pi)
        u = np.array([math.cos(th), math.sin(th)])
        x[[0, 2]] = ref["position"][:2] + r * u
        fast = stratum == "held_position"
        speed = (rng.uniform(1.05, 4) if fast else rng.uniform(-2, 0.95)) * lw.hold_speed
        x[[1, 3]] = ref["velocity"][:2] - speed * u + rng.uniform(-0.02, 0.02, 2)
    for k in ("position", "velocity", "acceleration"):
        ref[k] = f32(ref[k])
    ref["yaw"], ref["yaw_rate"] = float(f32(ref["yaw"])), float(f32(ref["yaw_rate"]))
    om = float(f32(rng.uniform(-0.1, 0.1) * 2 * math.sqrt(lw.af.thrust_max / lw.af.thrust_coefficient)))
    return f32(x), ref, om, f32(gamma), f32(action), flags


def _is_integrator_stratum(lw, ir, action, flags, stratum) -> bool:
    """Whether the reference's own branches make this case one of `stratum`."""
    if any(ir.ambiguous):
        return False
    res, b = ir.controller, dict(zip(R.SUBSYSTEM_ORDER, ir.branch, strict=True))
    quiet = res.status == R.OK  # no clamp of any kind (nor the position limit)
    has = [n for n in R.SUBSYSTEM_ORDER if n in lw.integral]
    within = all(abs(action[_ROW[n]]) <= ir.limit[_ROW[n]] for n in has)
    w, (lo, hi) = res.raw_wrench, lw.thrust_range
    if stratum == "inside_limit":
        return quiet and flags == 0 and within and all(b[n] == "integrate" for n in has)
    if stratum == "limit_reached":
        return quiet and flags == 0 and within and any(b[n] == "limit" for n in has)
    if stratum == "beyond_limit":
        return quiet and flags == 0 and not within
    if flags == 0 and stratum in ("thrust_high", "thrust_low", "tilt"):
        if stratum == "thrust_high":
            return b.get("z") == "held_pos" and w[0] > hi
        if stratum == "thrust_low":
            return b.get("z") == "held_neg" and w[0] < lo
        return b.get("z") == "held_pos" and res.clamps["tilt"] and lo <= w[0] <= hi
    if stratum.startswith("torque") and flags == 0:
        _, ax, d = stratum.split("_")
        i = "xyz".index(ax)
        beyond = w[1 + i] > lw.torque_limit[i] if d == "pos" else w[1 + i] < -lw.torque_limit[i]
        return b.get(_AXIS_SUBSYSTEM[ax]) == f"held_{d}" and beyond
    if stratum.startswith("mixer"):
        what, d = stratum[len("mixer_"):].rsplit("_", 1)
        n = "z" if what == "thrust" else _AXIS_SUBSYSTEM[what]
        return quiet and b.get(n) == f"held_{'pos' if d == 'high' or d == 'pos' else 'neg'}"
    if stratum == "shaped":
        return (quiet and flags == R.SAT_SHAPED and b.get("psi") in ("integrate", "limit", None)
                and all(b.get(n) == "held_position" for n in ("z", "theta", "phi") if n in lw.integral))
    if stratum == "held_position":
        return flags == 0 and b.get("theta") == b.get("phi") == "held_position"
    if stratum == "push":
        return (flags == 0 and res.clamps["position"] and res.closing < lw.hold_speed
                and all(b.get(n) in ("integrate", "limit") for n in ("theta", "phi")))
    return False


def integrator_cases(lw, seed):
    """Yields (stratum, x, ref, Ω, γ, action, flags, reference result) until every quota is filled."""
    rng = np.random.default_rng(seed)
    strata = {k: v for k, v in INTEGRATOR_STRATA.items()
              if lw.position_error_limit > 0 or k not in ("held_position", "push")}
    for stratum, quota in strata.items():
        need, tries = quota, 0
        while need > 0:
            tries += 1
            assert tries < 100 * quota, f"integrator stratum {stratum} cannot be filled ({quota - need} of {quota})"
            x, ref, om, gamma, action, flags = _integrator_proposal(rng, lw, stratum)
            ir = R.integrate(lw, gamma, x, ref, om, action, flags)
            if _is_integrator_stratum(lw, ir, action, flags, stratum):
                need -= 1
                yield stratum, x, ref, om, gamma, action, flags, ir


INTEGRAL_NAMES = tuple(n for n in EQUIV_NAMES if n.endswith("-integral"))


@pytest.mark.parametrize("name", INTEGRAL_NAMES)
def test_integrator_matches_reference_per_stratum(built, laws, name):
    """The C's wrench (with the integral action) and its new action against the independent reference
    (verify/oracle/reference.py: the integral state's update from the augmented chain, the anti-windup
    from the documented rules on the reference's own clamps), stratified over normal flight and every
    anti-windup branch; the new action within 64 ε of |action| + |Δ| + limit."""
    g, lw = built[name], laws[name]
    cfg = g.config()
    counts = Counter()
    for stratum, x, ref, om, gamma, action, flags, ir in integrator_cases(lw, 70 + EQUIV_NAMES.index(name)):
        for i, gm in enumerate(gamma):
            cfg.gamma[i] = gm
        integ = g.integrator()
        for i in range(4):
            integ.action[i] = action[i]
        status, out = g.controller(cfg, x, ref, om, integ, flags)
        case = (stratum, x.tolist(), ref, om, gamma.tolist(), action.tolist(), flags, ir.branch)
        check_controller(lw, ir.controller, status, np.array([out.wrench.thrust, *out.wrench.torque]),
                         np.array(out.virtual_input), case)
        new = np.array(integ.action)
        assert np.all(np.abs(new - ir.action) <= ir.tol), (case, new.tolist(), ir.action.tolist())
        counts[stratum] += 1
    want = {k: v for k, v in INTEGRATOR_STRATA.items()
            if lw.position_error_limit > 0 or k not in ("held_position", "push")}
    assert dict(counts) == want
    print(f"{name}: integrator cases per stratum {dict(counts)}")


@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_design_integrator_is_the_augmented_chains(tmp_path, method):
    """The Design's integrator update (what the C integrates), its limits and the hold speed against the
    reference's, computed from the continuous chains (scipy's expm for a zero-order hold)."""
    from dataclasses import asdict

    from conftest import airframe_path
    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import load_airframe

    text = Path(airframe_path("s550-integral")).read_text()
    assert 'discretisation = "euler"' in text
    path = tmp_path / "s550-integral.toml"
    path.write_text(text.replace('discretisation = "euler"', f'discretisation = "{method}"'))
    af = load_airframe(path)
    d = asdict(build_design(af))
    lw = R.law(af, d)
    assert set(lw.integral) == {"z", "psi", "theta", "phi"}
    for s in d["subsystems"]:
        it, ref = s["integral"], lw.integral[s["name"]]
        assert np.allclose(it["update_state"], ref.update_state, rtol=1e-12, atol=1e-15), s["name"]
        assert it["update_input"] == pytest.approx(ref.update_input, rel=1e-12, abs=1e-18), s["name"]
        assert it["limit_at_design_gamma"] == pytest.approx(R.integral_limit(lw, s["name"], s["gamma"]), rel=1e-12)
    assert d["position_hold_speed_mps"] == pytest.approx(lw.hold_speed, rel=1e-12)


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


def test_docs_count_the_integrator_strata():
    """docs/verification.md's integrator case and stratum counts are INTEGRATOR_STRATA's."""
    import re

    from conftest import ROOT

    text = (ROOT / "docs" / "verification.md").read_text()
    m = re.search(r"over ([\d,]+) cases in (\d+) asserted strata: normal flight inside the position\s+"
                  r"limit \(([\d,]+)\)", text)
    assert m, "docs/verification.md: the integrator strata sentence is gone"
    cases, strata, inside = (int(g.replace(",", "")) for g in m.groups())
    assert (cases, strata, inside) == (sum(INTEGRATOR_STRATA.values()), len(INTEGRATOR_STRATA),
                                       INTEGRATOR_STRATA["inside_limit"])


def test_docs_count_the_equivalence_strata():
    """docs/verification.md's airframe and case counts of the controller, mixer and PX4-conversion
    comparisons are the quotas above (each asserted by its test)."""
    import re

    from conftest import ROOT

    text = " ".join((ROOT / "docs" / "verification.md").read_text().split())

    def num(pattern):
        m = re.search(pattern, text)
        assert m, f"docs/verification.md: no match for {pattern!r}"
        return [int(g.replace(",", "")) for g in m.groups()]

    words = {"four": 4, "five": 5, "six": 6}
    m = re.search(r"on (\w+) airframes \(the shipped (\w+) and", text)
    assert m and (words[m.group(1)], words[m.group(2)]) == (len(EQUIV_NAMES), len(AIRFRAME_NAMES))
    total, linear = num(r"per airframe ([\d,]+) controller cases \(([\d,]+) in the linear region")
    assert (total, linear) == (sum(CONTROLLER_STRATA.values()), CONTROLLER_STRATA["linear"])
    assert num(r"(\d+) more beyond the position error limit") == [POSITION_LIMIT_STRATUM]
    assert num(r"plus (\d+) NaN/Inf/out-of-range cases") == [72 + 48 + 24]
    mixer, inside = num(r"([\d,]+) mixer cases \((\d+) inside the rotor box")
    assert (mixer, inside) == (sum(MIXER_STRATA.values()), MIXER_STRATA["inside"])
    assert num(r"thrust low, yaw\) plus (\d+) non-finite") == [12 + 8]
    assert num(r"(\d+) `hexa_state_from_px4` cases \((\d+) ordinary, (\d+) yaw windings, (\d+) around") == [
        sum(PX4_STRATA.values()), PX4_STRATA["normal"], PX4_STRATA["yaw_wrap"], PX4_STRATA["near_singular"]]
    assert num(r"pitch threshold\) plus (\d+) non-finite") == [36 + 24]
    assert num(r"(\d+) `hexa_state_from_px4_quat` cases against scipy's quaternion rotation \((\d+) unit, "
               r"(\d+) scaled by ±5 %, (\d+) near ±90° pitch, (\d+) that are no rotation\) plus (\d+) non-finite") == [
        sum(QUAT_STRATA.values()), *QUAT_STRATA.values(), 12]


@pytest.mark.parametrize("name", EQUIV_NAMES)
def test_the_oracle_designs_for_itself_and_agrees(equiv, name):
    """The reference's gains are its own (verify/oracle/reference.py `own_design`: the chain model,
    scipy's DARE and Lyapunov solvers, γ_max bisected on eigenvalues), never the Design's: they
    agree with the Design's to 1e-9 (measured: 1.4e-12 at most), the γ clamp to the float32, and
    the states and inputs from the vocabulary are the Design's."""
    from hexagen.model.design_model import VIRTUAL_INPUTS
    from hexagen.verify.oracle.reference import own_design

    afs, ds, _ = equiv
    own = own_design(afs[name])
    for s in ds[name].subsystems:
        o = own[s.name]
        assert o.states == s.states and VIRTUAL_INPUTS[o.input] == s.input
        np.testing.assert_allclose(o.K, s.K, rtol=1e-9)
        np.testing.assert_allclose(o.L, s.L, rtol=1e-9)
        assert o.gamma_max == pytest.approx(s.gamma_max if s.gamma_max is not None else math.inf, rel=1e-9)
        assert o.gamma_limit == s.gamma_limit
