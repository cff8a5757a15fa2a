"""The flight envelope: the airframe's [envelope], the generated shaper and thrust bounds, and the
large setpoints flown through them in the compiled plant (verify/flight/envelope.py).

References, each independent of the code it checks: PX4's own parameter defaults (the numbers of
its sources, written out here), the shaper's limits from their defining formulas in float64, the
shaper's properties (speed, acceleration and jerk bounds, no overshoot, a feasible reference passed
through) measured on its output, the controller's thrust bounds against the float64 reference of
verify/oracle/reference.py with its thrust range narrowed, and the flights judged on the plant's
own state.
"""

from __future__ import annotations

import ctypes as C
import dataclasses
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from conftest import airframe_path
from hexagen.model.airframe import AirframeError, load_airframe
from hexagen.verify.flight import envelope as E
from hexagen.verify.flight.cbind import ENVELOPE_FIELDS, Envelope, Shaper, ShaperLimits, State
from hexagen.verify.oracle import reference as R

EPS = 2.0**-24
ENVELOPE_C = ("s550", "s550-integral")
"""The airframes whose C these tests load: the paper's law and one with integral action (the
mutation gate re-runs each test in a copy, so they build only these, not conftest's `built`)."""


@pytest.fixture(scope="module")
def designs(airframes):
    from hexagen.codegen.design import build_design

    return {n: build_design(airframes[n]) for n in ENVELOPE_C}


@pytest.fixture(scope="module")
def built(designs, tmp_path_factory):
    from hexagen.codegen.render import generate
    from hexagen.verify.flight.cbind import Generated

    out = {}
    for n, d in designs.items():
        folder = tmp_path_factory.mktemp(f"env-{n}") / "out"
        generate(d, folder)
        out[n] = Generated(folder)
    return out


@pytest.fixture(scope="module")
def laws(airframes, designs):
    return {n: R.law(airframes[n], dataclasses.asdict(designs[n])) for n in ENVELOPE_C}
PX4_DEFAULTS = {"speed_xy": 12.0, "speed_up": 3.0, "speed_down": 1.5, "accel_xy": 5.0, "accel_up": 4.0,
                "accel_down": 3.0, "jerk": 4.0, "thrust_min": 0.12, "thrust_max": 1.0}
"""PX4 main 02e73e3b's MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR_MAX, MPC_ACC_UP/DOWN_MAX,
MPC_JERK_AUTO, MPC_THR_MIN/MAX defaults (src/modules/mc_pos_control/*_params.c), read there."""


def _write(tmp_path, extra: str) -> str:
    text = Path(airframe_path("s550-tuned")).read_text() + "\n" + extra
    p = tmp_path / "af.toml"
    p.write_text(text)
    return str(p)


# ----------------------------------------------------------------- the airframe's [envelope]


def test_envelope_defaults_are_px4s(airframes):
    af = airframes["s550"]
    assert {k: af.envelope[k] for k in PX4_DEFAULTS} == PX4_DEFAULTS
    assert af.envelope["tilt_max_deg"] == min(45.0, af.max_tilt_deg)  # PX4's 45, capped at the compensation limit


@pytest.mark.parametrize("extra, field, rule", [
    ("[envelope]\nspeed_xy = 25.0\n", "envelope.speed_xy", "must be in [0.1, 20]"),
    ("[envelope]\ntilt_max_deg = 40.0\n", "envelope.tilt_max_deg", "must be in [5, 35]"),
    ("[envelope]\nthrust_min = 0.3\n", "envelope.thrust_min", "must be in [0, 0.248"),
    ("[envelope]\nthrust_max = 0.4\n", "envelope.thrust_max", "must be in [0.47"),
    ("[envelope]\njerk = 0.5\n", "envelope.jerk", "must be in [1, 80]"),
    ("[envelope]\nspeed = 3.0\n", "envelope.speed", "unknown key"),
    ("[envelope]\nspeed_xy = \"3\"\n", "envelope.speed_xy", "must be a number"),
])
def test_envelope_rules(tmp_path, extra, field, rule):
    path = _write(tmp_path, extra)
    with pytest.raises(AirframeError) as err:
        load_airframe(path)
    assert err.value.field == field and err.value.rule.startswith(rule), str(err.value)
    assert str(err.value).startswith(f"{path}: {field}: ")


def test_envelope_given_values_reach_the_c(tmp_path, built):
    af = load_airframe(_write(tmp_path, "[envelope]\nspeed_xy = 4.5\ntilt_max_deg = 20.0\n"))
    from hexagen.codegen.design import build_design

    d = build_design(af)
    assert d.envelope_speed_xy_mps == 4.5 and d.envelope_tilt_max_rad == pytest.approx(math.radians(20.0))
    env = built["s550"].envelope()  # s550: no [envelope], so PX4's defaults in the C
    assert env.speed_xy_mps == 12.0 and env.jerk_mps3 == 4.0 and env.thrust_min == np.float32(0.12)


# ----------------------------------------------------------------- hexa_envelope_check, _apply, limits


def test_envelope_check_clamps_and_defaults(built, designs):
    g, d = built["s550"], designs["s550"]
    env = g.envelope()
    assert g.lib.hexa_envelope_check(env) == 0  # the airframe's own envelope is admitted
    env = g.envelope(speed_xy_mps=math.nan, tilt_max_rad=1.2, thrust_min=-1.0, jerk_mps3=math.inf)
    assert g.lib.hexa_envelope_check(env) == 1  # HEXA_SATURATED
    assert env.speed_xy_mps == np.float32(d.envelope_speed_xy_mps)  # NaN: the airframe's value
    assert env.jerk_mps3 == np.float32(d.envelope_jerk_mps3)
    assert env.tilt_max_rad == np.float32(d.envelope_tilt_ceiling_rad)  # at most the compensation limit
    assert env.thrust_min == np.float32(d.envelope_thrust_floor)
    assert g.lib.hexa_envelope_check(None) == -1


def test_envelope_apply_sets_the_controllers_thrust_bounds(built, designs):
    g, d = built["s550"], designs["s550"]
    cfg = g.config()
    assert (cfg.thrust_min_n, cfg.thrust_max_n) == (np.float32(d.total_thrust_min_n), np.float32(d.total_thrust_max_n))
    env = g.envelope(thrust_min=0.2, thrust_max=0.9)
    assert g.lib.hexa_envelope_apply(env, cfg) == 0
    assert cfg.thrust_min_n == pytest.approx(0.2 * d.total_thrust_max_n, rel=4 * EPS)
    assert cfg.thrust_max_n == pytest.approx(0.9 * d.total_thrust_max_n, rel=4 * EPS)


@pytest.mark.parametrize("tilt_deg, thr_min, thr_max", [(25.0, 0.12, 1.0), (10.0, 0.2, 0.6), (35.0, 0.0, 0.5)])
def test_shaper_limits_follow_their_formulas(built, designs, tilt_deg, thr_min, thr_max):
    g, d = built["s550"], designs["s550"]
    env = g.envelope(tilt_max_rad=math.radians(tilt_deg), thrust_min=thr_min, thrust_max=thr_max,
                     accel_xy_mps2=15.0, accel_up_mps2=15.0, accel_down_mps2=15.0)
    lim = ShaperLimits()
    assert g.lib.hexa_shaper_limits(env, lim) in (0, 1)
    gr, m, tmax = d.gravity, d.mass, d.total_thrust_max_n
    want_xy = gr * math.tan(0.4 * math.radians(tilt_deg))  # the documented 40 % of the tilt
    want_up = 0.7 * (thr_max * tmax * math.cos(math.radians(tilt_deg)) / m - gr)
    want_dn = 0.7 * (gr - thr_min * tmax / m)
    assert lim.accel_xy == pytest.approx(want_xy, rel=1e-5)
    assert (lim.speed_xy, lim.speed_up, lim.speed_down) == pytest.approx(  # the documented 90 % of each
        (0.9 * env.speed_xy_mps, 0.9 * env.speed_up_mps, 0.9 * env.speed_down_mps), rel=1e-6)
    assert lim.accel_up == pytest.approx(max(want_up, 0.1), rel=1e-5)
    assert lim.accel_down == pytest.approx(want_dn, rel=1e-5)
    # the horizontal lead: the tilt the acceleration leaves (60 %), over the steady tilt per metre of
    # position error, from the x-theta and y-phi laws' gains (u = 0 at rest: G_x + G_angle angle = 0)
    per_m = max(abs((s.K[0] - s.gamma * s.L[0]) / (s.K[2] - s.gamma * s.L[2]))
                for s in d.subsystems if s.name in ("theta", "phi"))
    assert lim.lead_xy == pytest.approx(0.6 * math.radians(tilt_deg) / per_m, rel=1e-5)


def test_controller_thrust_bounds_match_the_reference(built, laws):
    """The C with the envelope's thrust bounds in its config against the float64 reference whose
    collective range is narrowed to the same bounds: outputs and the clamp statuses, per stratum."""
    from test_equivalence import _controller_proposal, _controller_stratum, check_controller

    for name in ("s550", "s550-integral"):
        g, lw0 = built[name], laws[name]
        lo, hi = 0.15 * lw0.thrust_range[1], 0.7 * lw0.thrust_range[1]
        lw = dataclasses.replace(lw0, thrust_range=(float(np.float32(lo)), float(np.float32(hi))))
        cfg = g.config()
        cfg.thrust_min_n, cfg.thrust_max_n = lo, hi
        rng = np.random.default_rng(5)
        counts = Counter()
        quota = {"linear": 200, "thrust_high": 150, "thrust_low": 150}
        for stratum in quota:
            tries = 0
            while counts[stratum] < quota[stratum]:
                tries += 1
                assert tries < 500 * quota[stratum], (name, stratum)
                x, ref, om, gamma = _controller_proposal(rng, lw, stratum)
                res = R.controller(lw, gamma, x, ref, om)
                if _controller_stratum(lw, res, x, ref, om, gamma) != stratum:
                    continue
                for i, gm in enumerate(gamma):
                    cfg.gamma[i] = gm
                status, out = g.controller(cfg, x, ref, om)
                check_controller(lw, res, status, np.array([out.wrench.thrust, *out.wrench.torque]),
                                 np.array(out.virtual_input), (name, stratum))
                counts[stratum] += 1
        # a crossed or non-finite pair falls back to the rotors' whole range
        cfg.thrust_min_n, cfg.thrust_max_n = hi, lo
        x = np.zeros(12)
        x[4] = 3.0
        ref = {"position": [0, 0, 13.0], "velocity": [0, 0, 0], "acceleration": [0, 0, 0], "yaw": 0.0, "yaw_rate": 0.0}
        status, out = g.controller(cfg, x, ref, 0.0)
        full = R.controller(lw0, [cfg.gamma[i] for i in range(4)], x, ref, 0.0)
        assert out.wrench.thrust == pytest.approx(full.wrench[0], rel=1e-5)


def test_integrator_holds_at_the_envelopes_thrust_bounds(built, laws):
    """The z integrator's anti-windup at the config's thrust bounds (not the rotors' range): the C's new
    action against the reference's with its collective range narrowed to the same bounds, in the
    strata where z is held up and down, and in normal flight."""
    from test_equivalence import _integrator_proposal, _is_integrator_stratum

    g, lw0 = built["s550-integral"], laws["s550-integral"]
    lo, hi = 0.3 * lw0.thrust_range[1], 0.45 * lw0.thrust_range[1]  # hover (0.31 of full) just inside
    lw = dataclasses.replace(lw0, thrust_range=(float(np.float32(lo)), float(np.float32(hi))))
    cfg = g.config()
    cfg.thrust_min_n, cfg.thrust_max_n = lo, hi
    rng = np.random.default_rng(8)
    counts = Counter()
    quota = {"inside_limit": 150, "thrust_high": 100, "thrust_low": 100}
    full = lw0.thrust_range
    for stratum, n in quota.items():
        tries = 0
        while counts[stratum] < n:
            tries += 1
            assert tries < 400 * n, stratum
            x, ref, om, gamma, action, flags = _integrator_proposal(rng, lw, "inside_limit")
            if stratum != "inside_limit":  # a mild push: beyond the config's bound, inside the rotors' range
                sign = 1.0 if stratum == "thrust_low" else -1.0
                x[4] = np.float32(ref["position"][2] + sign * rng.uniform(0.02, 0.6))
                x[5] = np.float32(ref["velocity"][2] + sign * rng.uniform(0.0, 0.6))
            ir = R.integrate(lw, gamma, x, ref, om, action, flags)
            if not _is_integrator_stratum(lw, ir, action, flags, stratum):
                continue
            if stratum != "inside_limit" and not full[0] < ir.controller.raw_wrench[0] < full[1]:
                continue  # held by the rotors' range as well: it would not tell the two bounds apart
            for i, gm in enumerate(gamma):
                cfg.gamma[i] = gm
            integ = g.integrator()
            for i in range(4):
                integ.action[i] = action[i]
            g.controller(cfg, x, ref, om, integ, flags)
            new = np.array(integ.action)
            assert np.all(np.abs(new - ir.action) <= ir.tol), (stratum, new.tolist(), ir.action.tolist(), ir.branch)
            counts[stratum] += 1


# ----------------------------------------------------------------- the shaper's properties


def _run(g, env, sh, targets, mode=0):
    out = []
    for t in targets:
        st, r = g.shaper_step(env, sh, t, mode)
        assert st >= 0
        out.append(r)
    return out


def _hover(p):
    return {"position": list(p), "velocity": [0.0] * 3, "acceleration": [0.0] * 3, "yaw": 0.0, "yaw_rate": 0.0}


def _start(g, p):
    sh = Shaper()
    st = State(*([0.0] * 12))
    st.x, st.y, st.z = p
    assert g.lib.hexa_shaper_reset(sh, st) == 0
    return sh


@pytest.mark.parametrize("seed", range(40))
def test_shaper_keeps_its_limits_and_arrives_without_overshoot(built, seed):
    """Random steps (any direction, 0.1-40 m) and envelopes: the shaped reference's speed,
    acceleration and jerk stay within the limits (float32 rounding aside), it reaches the target and
    never passes it by more than 1 % of the step."""
    g = built["s550"]
    rng = np.random.default_rng(seed)
    env = g.envelope(tilt_max_rad=math.radians(rng.uniform(10, 35)), speed_xy_mps=rng.uniform(0.5, 15),
                     speed_up_mps=rng.uniform(0.5, 5), speed_down_mps=rng.uniform(0.5, 3),
                     jerk_mps3=rng.uniform(1, 20))
    lim = ShaperLimits()
    g.lib.hexa_shaper_limits(env, lim)
    h = 0.01
    start = rng.uniform(-50, 50, 3)
    step = rng.normal(size=3) * rng.uniform(0.1, 40) / math.sqrt(3)
    sh = _start(g, start)
    size = float(np.linalg.norm(step))
    n = int((size / min(lim.speed_xy, lim.speed_down) + 40.0) / h)  # long enough to arrive at any limit
    out = _run(g, env, sh, [_hover(start + step)] * n)
    p = np.array([o["position"] for o in out])
    v = np.array([o["velocity"] for o in out])
    a = np.array([o["acceleration"] for o in out])
    tol = 1e-4
    assert np.hypot(v[:, 0], v[:, 1]).max() <= lim.speed_xy * (1 + tol)
    assert v[:, 2].max() <= lim.speed_up * (1 + tol) and -v[:, 2].min() <= lim.speed_down * (1 + tol)
    assert np.hypot(a[:, 0], a[:, 1]).max() <= lim.accel_xy * (1 + tol) + tol
    assert a[:, 2].max() <= lim.accel_up * (1 + tol) + tol and -a[:, 2].min() <= lim.accel_down * (1 + tol) + tol
    da = np.diff(np.vstack([np.zeros(3), a]), axis=0)
    assert np.hypot(da[:, 0], da[:, 1]).max() <= lim.jerk * h * (1 + tol) + tol
    assert np.abs(da[:, 2]).max() <= lim.jerk * h * (1 + tol) + tol
    # velocity and position integrate the acceleration (the feed-forward agrees with the motion)
    assert np.allclose(np.diff(p, axis=0), v[1:] * h, atol=1e-4)
    progress = (p - start) @ (step / size)
    assert progress.max() <= size * 1.01 + 1e-3
    assert np.linalg.norm(p[-1] - (start + step)) <= 1e-3 * max(size, 1.0)


def test_shaper_passes_a_feasible_reference_through(built):
    """The paper's circle (r = 4 m, 0.09 rad/s) started on the circle: the shaped reference stays on
    it (within 1 mm and 1 mm/s over two laps), so flights inside the envelope are not changed."""
    g = built["s550"]
    env = g.envelope()
    r, w, h = 4.0, 0.09, 0.01
    n = int(2 * 2 * math.pi / w / h)
    t = np.arange(n) * h
    targets = [{"position": [r * math.cos(w * k), r * math.sin(w * k), 3.0],
                "velocity": [-r * w * math.sin(w * k), r * w * math.cos(w * k), 0.0],
                "acceleration": [-r * w * w * math.cos(w * k), -r * w * w * math.sin(w * k), 0.0],
                "yaw": 0.0, "yaw_rate": 0.0} for k in t]
    sh = Shaper()  # not started: it starts on the target
    out = _run(g, env, sh, targets)
    dp = max(np.linalg.norm(np.array(o["position"]) - tg["position"]) for o, tg in zip(out, targets, strict=True))
    dv = max(np.linalg.norm(np.array(o["velocity"]) - tg["velocity"]) for o, tg in zip(out, targets, strict=True))
    assert dp < 1e-3 and dv < 1e-3, (dp, dv)


@pytest.mark.parametrize("target", [(4.0, 0.0, 3.0), (-3.3, 7.1, 3.0), (0.0, 0.0, 8.0), (0.0, 0.0, 0.5)])
def test_shaper_at_rest_on_its_target_is_not_limiting(built, target):
    """Once the reference has arrived the shaper stops reporting HEXA_SATURATED (for which the caller
    holds the integrators): within 4 s of the approach's end, and for good. Measured in SIH before
    the jerk cap was written without its float32 cancellation: limited for 40 s of hover after a
    manoeuvre, the integrators held on a stale trim, 0.4 m off the setpoint."""
    g = built["s550-integral"]
    env = g.envelope(tilt_max_rad=math.radians(25.0), speed_xy_mps=3.0)
    sh = _start(g, (0.0, 0.0, 3.0))
    status = []
    for _ in range(6000):
        st, r = g.shaper_step(env, sh, _hover(target))
        status.append(st)
    limited = [k for k, st in enumerate(status) if st == 1]
    assert limited and limited[-1] < 1500, limited[-5:]  # 10 m/s-scale moves end within 15 s
    assert np.linalg.norm(np.array(r["position"], dtype=float) - target) < 1e-4
    assert np.linalg.norm(np.array(r["velocity"], dtype=float)) < 1e-4


def test_shaper_velocity_mode_follows_the_velocity_alone(built):
    g = built["s550"]
    env = g.envelope(speed_xy_mps=3.0)
    sh = _start(g, (0.0, 0.0, 10.0))
    target = {"position": [7.0, 7.0, 10.0], "velocity": [15.0, 0.0, 0.0], "acceleration": [0.0] * 3,
              "yaw": 0.3, "yaw_rate": 0.1}
    out = _run(g, env, sh, [target] * 500, mode=0x1)
    assert out[-1]["velocity"][0] == pytest.approx(0.9 * 3.0, rel=1e-5)  # the shaper's share of the limit, not 15 m/s
    # the position is the setpoint's (the estimate's) from the first period on, not the shaper's start,
    # plus a lead that grows while the estimate stays behind (a vehicle drag holds back), up to lead_xy
    lim = ShaperLimits()
    g.lib.hexa_shaper_limits(env, lim)
    assert lim.lead_xy > 0.1, lim.lead_xy
    lead = np.array([np.hypot(o["position"][0] - 7.0, o["position"][1] - 7.0) for o in out])
    assert lead.max() <= lim.lead_xy * (1 + 1e-5)  # the shaper's start 9.9 m away: within the band at once
    sh = _start(g, (7.0, 7.0, 10.0))
    out = _run(g, env, sh, [target] * 500, mode=0x1)
    assert out[0]["position"][:2].tolist() == [7.0, 7.0]
    lead = np.array([np.hypot(o["position"][0] - 7.0, o["position"][1] - 7.0) for o in out])
    assert lead.max() <= lim.lead_xy * (1 + 1e-5) and lead[-1] == pytest.approx(lim.lead_xy, rel=1e-5)
    assert out[-1]["position"][1] == pytest.approx(7.0, abs=1e-5)  # along the velocity
    # the setpoint turns to a hold where the vehicle is: the reference starts within the lead of it,
    # not where an unbanded reference would have run to (13.5 m on after 5 s)
    first = _run(g, env, sh, [_hover((7.0, 7.0, 10.0))], mode=0)[0]
    assert np.hypot(first["position"][0] - 7.0, first["position"][1] - 7.0) <= lim.lead_xy * (1 + 1e-5), first
    # an estimate that keeps up with the reference sees no lead beyond the period's step
    sh = _start(g, (7.0, 7.0, 10.0))
    p = np.array([7.0, 7.0])
    for _ in range(500):
        _, r = g.shaper_step(env, sh, {**target, "position": [p[0], p[1], 10.0]}, 0x1)
        assert np.hypot(*(r["position"][:2] - p)) <= 0.01 * 2.7 + 1e-4
        p = np.array(r["position"][:2], dtype=float) + 0.01 * np.array(r["velocity"][:2], dtype=float)
    assert (out[-1]["yaw"], out[-1]["yaw_rate"]) == (np.float32(0.3), np.float32(0.1))
    # a velocity goal below the speed limit is reached without overshooting it: the jerk limit's
    # ramp back to the target's acceleration is begun in time (hexa_jerk_cap)
    sh = _start(g, (0.0, 0.0, 10.0))
    slow = {**target, "velocity": [2.5, 0.0, 0.0]}  # below the 2.7 m/s the shaper may use
    v = np.array([o["velocity"][0] for o in _run(g, env, sh, [slow] * 500, mode=0x1)])
    assert v.max() <= 2.5 + 1e-3 and v[-1] == pytest.approx(2.5, abs=1e-3), v.max()


def test_shaper_climb_rate_reference_leads_the_estimate_by_the_band_at_most(built, designs):
    """A descent setpoint (velocity only) on a vehicle the ground holds (the estimate does not move): the
    reference runs down to the band below the estimate and stays there, so the law is pushed to its
    least thrust; in free flight (the estimate following) it integrates the climb rate."""
    g, d = built["s550"], designs["s550"]
    band = d.shaper_velocity_band_m
    env = g.envelope()
    sh = _start(g, (0.0, 0.0, 0.3))
    ground = {"position": [0.0, 0.0, 0.3], "velocity": [0.0, 0.0, -0.7], "acceleration": [0.0] * 3}
    out = _run(g, env, sh, [ground] * 500, mode=0x2)
    assert out[-1]["position"][2] == pytest.approx(0.3 - band, abs=1e-6)
    assert min(o["position"][2] for o in out) >= 0.3 - band - 1e-6
    assert out[-1]["velocity"][2] == pytest.approx(-0.7, rel=1e-5)
    # the setpoint turns to a hold where the vehicle sits: the reference starts within the band of it,
    # not where an unbanded reference would have run to (3.5 m below after 5 s)
    hold = {"position": [0.0, 0.0, 0.3], "velocity": [0.0] * 3, "acceleration": [0.0] * 3}
    first = _run(g, env, sh, [hold], mode=0)[0]
    assert first["position"][2] >= 0.3 - band - 1e-6, first
    sh = _start(g, (0.0, 0.0, 5.0))
    z = 5.0
    for _ in range(300):  # the estimate follows the reference exactly: no band reached
        _, r = g.shaper_step(env, sh, {"position": [0.0, 0.0, z], "velocity": [0.0, 0.0, -0.7],
                                        "acceleration": [0.0] * 3}, 0x2)
        z = float(r["position"][2])
    assert z < 5.0 - 0.7 * 2.0  # three seconds at up to 0.7 m/s down, after the ramp


def test_shaper_refuses_nonfinite_targets_and_holds(built):
    g = built["s550"]
    env = g.envelope()
    sh = _start(g, (1.0, 2.0, 3.0))
    _run(g, env, sh, [_hover((5.0, 2.0, 3.0))] * 50)
    held = list(sh.position)
    st, r = g.shaper_step(env, sh, {**_hover((math.nan, 2.0, 3.0))})
    assert st == -2 and r["position"].tolist() == held and not r["velocity"].any()
    assert g.lib.hexa_shaper_step(None, sh, None, 0, None) == -1
    bad = State(*([0.0] * 12))
    bad.x = math.inf
    assert g.lib.hexa_shaper_reset(Shaper(), bad) == -2


def test_px4_envelope_reads_px4_units(built, designs):
    import ctypes as C

    g, d = built["s550"], designs["s550"]
    env = Envelope()
    values = [25.0, 3.0, 2.0, 1.0, 4.0, 3.5, 2.5, 6.0, 0.15, 0.9]
    assert g.lib.hexa_px4_envelope((C.c_float * 10)(*values), env) == 0
    got = [getattr(env, k) for k in ENVELOPE_FIELDS]
    assert got[0] == pytest.approx(math.radians(25.0), rel=1e-6)  # MPC_TILTMAX_AIR is in degrees
    assert got[1:] == pytest.approx(values[1:], rel=1e-6)
    nan = [math.nan] * 10
    assert g.lib.hexa_px4_envelope((C.c_float * 10)(*nan), env) == 0  # absent: the airframe's
    assert env.speed_xy_mps == np.float32(d.envelope_speed_xy_mps)
    assert g.lib.hexa_px4_envelope((C.c_float * 10)(90.0, *values[1:]), env) == 1  # beyond: clamped
    assert env.tilt_max_rad == np.float32(d.envelope_tilt_ceiling_rad)


def test_on_the_ground_the_horizontal_reference_follows_the_state(built):
    """hexa_px4_ground: the horizontal position and velocity errors and every feed-forward zeroed (the
    vehicle on its legs cannot answer them but by tilting), the height's left to the law."""
    from hexagen.verify.flight.cbind import Reference

    g = built["s550"]
    st = State(*([0.0] * 12))
    st.x, st.vx, st.y, st.vy, st.z, st.vz = 1.5, 0.2, -2.0, -0.1, 0.05, 0.0
    ref = Reference((C.c_float * 3)(4.0, 5.0, -0.7), (C.c_float * 3)(1.0, 1.0, -0.7), (C.c_float * 3)(0.3, 0.3, 0.2),
                    0.1, 0.0)
    assert g.lib.hexa_px4_ground(st, ref) == 0x800
    assert list(ref.position) == pytest.approx([1.5, -2.0, -0.7])
    assert list(ref.velocity) == pytest.approx([0.2, -0.1, -0.7])
    assert list(ref.acceleration) == [0.0, 0.0, 0.0] and ref.yaw == pytest.approx(0.1)
    assert g.lib.hexa_px4_ground(None, ref) == 0


def test_on_the_ground_the_tilt_loops_integrators_are_released(built):
    """hexa_px4_ground_integrators: x-theta's and y-phi's integral action zeroed (held, on the legs, it
    leans the vehicle), z's and psi's kept; the subsystems in the paper's order z, psi, x-theta, y-phi."""
    from hexagen.verify.flight.cbind import Integrator

    g = built["s550"]
    it = Integrator()
    for i, v in enumerate((0.5, -0.25, 7.0, -9.0)):
        it.action[i] = v
    g.lib.hexa_px4_ground_integrators(it)
    assert list(it.action) == [0.5, -0.25, 0.0, 0.0]
    g.lib.hexa_px4_ground_integrators(None)  # no crash


def test_shaper_follows_estimator_resets(built):
    from hexagen.verify.flight.cbind import PX4Estimate, PX4Handoff

    g = built["s550"]
    sh = _start(g, (1.0, 2.0, 3.0))
    h, est = PX4Handoff(), PX4Estimate()
    est.xy_reset_counter, est.z_reset_counter = 1, 1
    est.delta_xy[0], est.delta_xy[1], est.delta_z = 0.5, -0.25, 0.2  # NED
    assert g.lib.hexa_px4_shaper_follow_resets(h, est, sh) == 0x400
    assert list(sh.position) == pytest.approx([1.0 - 0.25, 2.0 + 0.5, 3.0 - 0.2])  # ENU
    h.xy_reset_counter, h.z_reset_counter = 1, 1
    assert g.lib.hexa_px4_shaper_follow_resets(h, est, sh) == 0  # applied once


# ----------------------------------------------------------------- the manoeuvres in the plant

ENVELOPE_AIRFRAMES = ("s550-tuned", "s550-integral")
"""Judged: the airframe to fly and its untuned parent (integral action). The paper's PD law
(s550, paper-sim, typhoon-h480) is shown in docs/envelope.md's table, not judged: without
integral action it lags the accelerating reference and overshoots its speed by up to 30 %."""


@pytest.mark.parametrize("name", ENVELOPE_AIRFRAMES)
@pytest.mark.parametrize("manoeuvre", [m.name for m in E.MANOEUVRES])
def test_manoeuvre_keeps_the_envelope(name, manoeuvre):
    af = load_airframe(name)
    m = next(m for m in E.MANOEUVRES if m.name == manoeuvre)
    env = E.px4_envelope(af)
    f = E.fly(af, m, env)
    failed = E.judge(f, env, af)
    assert not failed, failed


def test_the_law_alone_is_refused():
    """Without the shaper (the law as it was): the 10 m step never reaches 80 % of MPC_XY_VEL_MAX 3
    (the 0.5 m position error limit sets its speed), the climb overshoots the climb rate, and the
    15 m/s velocity setpoint is not survived. The judge refuses each."""
    af = load_airframe("s550-tuned")
    env = E.px4_envelope(af)
    verdicts = {m.name: E.judge(E.fly(af, m, None), env, af) for m in E.MANOEUVRES}
    assert any(line.startswith("cruise (xy)") for line in verdicts["10 m step"]), verdicts
    assert any(line.startswith("climb rate") for line in verdicts["5 m climb"]), verdicts
    assert any(line.startswith("error path") for line in verdicts["15 m/s velocity"]), verdicts


def _synthetic(m, env, h, *, tilt=10.0, speed=None, overshoot=0.0, status=0):
    """A flight of manoeuvre m along its axis at `speed` (default: the limit), with the given peak
    tilt and overshoot: what the judge sees, without a plant."""
    n = 2000
    t = np.arange(n + 1) * h
    axis = {"xy": np.array([1.0, 0.0, 0.0]), "up": np.array([0.0, 0.0, 1.0]), "down": np.array([0.0, 0.0, -1.0])}
    u = axis[m.binding]
    limit = {"xy": env["speed_xy_mps"], "up": env["speed_up_mps"], "down": env["speed_down_mps"]}[m.binding]
    v_c = limit if speed is None else speed
    size = float(np.linalg.norm(m.vector)) if m.kind == "position" else 10.0
    peak = size * (1 + overshoot)
    t_back = peak / v_c + 1.0  # up at v_c, one second at the peak, back at half of v_c, then at rest
    s = np.where(t < t_back, np.minimum(v_c * t, peak), np.maximum(peak - 0.5 * v_c * (t - t_back), size))
    vel = np.gradient(s, h)
    pos = np.outer(s, u)
    stat = np.zeros(n, dtype=int)
    stat[5] = status
    return E.EnvelopeFlight(m, env, t, pos, np.outer(vel, u), np.full(n + 1, tilt), stat, True)


@pytest.mark.parametrize("manoeuvre", [m.name for m in E.MANOEUVRES])
def test_envelope_judge_refuses_just_past_each_threshold(manoeuvre):
    af = load_airframe("s550-tuned")
    env = E.px4_envelope(af)
    m = next(m for m in E.MANOEUVRES if m.name == manoeuvre)
    limit = {"xy": env["speed_xy_mps"], "up": env["speed_up_mps"], "down": env["speed_down_mps"]}[m.binding]
    need = limit  # the binding speed: the limit, or what the accelerations and jerk allow over the step
    if m.kind == "position":
        acc = E.shaper_limits(af, env)
        start, stop = {"xy": ("xy", "xy"), "up": ("up", "down"), "down": ("down", "up")}[m.binding]
        need = min(limit, E.reachable_speed(float(np.linalg.norm(m.vector)), acc[start], acc[stop], acc["jerk"]))
    tilt_lim = math.degrees(env["tilt_max_rad"]) + 2.0
    assert not E.judge(_synthetic(m, env, af.h), env, af)
    assert not E.judge(_synthetic(m, env, af.h, tilt=tilt_lim - 0.05), env, af)
    assert E.judge(_synthetic(m, env, af.h, tilt=tilt_lim + 0.05), env, af)[0].startswith("tilt")
    assert not E.judge(_synthetic(m, env, af.h, speed=limit * 1.09), env, af)
    assert any("speed" in x or "rate" in x for x in E.judge(_synthetic(m, env, af.h, speed=limit * 1.11), env, af))
    assert not E.judge(_synthetic(m, env, af.h, speed=need * 0.81), env, af)
    assert any(x.startswith("cruise") for x in E.judge(_synthetic(m, env, af.h, speed=need * 0.79), env, af))
    assert E.judge(_synthetic(m, env, af.h, status=-2), env, af)[-1].startswith("error path")
    if m.kind == "position":
        assert not E.judge(_synthetic(m, env, af.h, overshoot=0.19), env, af)
        assert any(x.startswith("overshoot") for x in E.judge(_synthetic(m, env, af.h, overshoot=0.21), env, af))


@pytest.mark.parametrize("manoeuvre", [m.name for m in E.MANOEUVRES])
def test_an_estimates_allowance_moves_each_speed_threshold_by_itself_on_its_axis(manoeuvre):
    """Flown on an estimate (SIH), each speed limit is widened and the cruise needed lowered by the
    estimate's error on that criterion's axis, and by nothing else: a flight just past a threshold
    passes with an allowance a little larger than its excess and fails with one a little smaller,
    and an allowance on the other axis leaves the verdict as without one."""
    import dataclasses

    af = load_airframe("s550-tuned")
    env = E.px4_envelope(af)
    m = next(m for m in E.MANOEUVRES if m.name == manoeuvre)
    limit = {"xy": env["speed_xy_mps"], "up": env["speed_up_mps"], "down": env["speed_down_mps"]}[m.binding]
    need = limit
    if m.kind == "position":
        acc = E.shaper_limits(af, env)
        start, stop = {"xy": ("xy", "xy"), "up": ("up", "down"), "down": ("down", "up")}[m.binding]
        need = min(limit, E.reachable_speed(float(np.linalg.norm(m.vector)), acc[start], acc[stop], acc["jerk"]))
    own, other = ("xy", "z") if m.binding == "xy" else ("z", "xy")

    def verdict(f, allow_own, allow_other=0.0):
        return E.judge(dataclasses.replace(f, allowance={own: allow_own, other: allow_other}), env, af)

    fast = _synthetic(m, env, af.h, speed=limit * 1.2)  # 0.1 x limit past the fastest allowed
    slow = _synthetic(m, env, af.h, speed=need * 0.7)  # 0.1 x need short of the cruise needed
    for f, excess, word in ((fast, 0.1 * limit, ("speed", "rate")), (slow, 0.1 * need, ("cruise",))):
        assert not verdict(f, excess * 1.05), (f.manoeuvre.name, word)
        assert any(w in x for x in verdict(f, excess * 0.95) for w in word)
        assert any(w in x for x in verdict(f, 0.0, excess * 2.0) for w in word)


def test_the_estimates_error_is_its_largest_speed_difference_from_the_truth_per_axis():
    """edges.estimate_error against a log made up for it: the estimate 0.1 m/s fast horizontally
    with one 0.25 m/s sample, 0.05 m/s slow vertically, the truth at other instants (interpolated)."""
    from types import SimpleNamespace

    from hexagen.verify.px4.edges import estimate_error

    t = np.arange(0, 2_000_000, 8_000)
    tg = np.arange(0, 2_000_000, 3_000) + 1_000
    vx_g = 2.0 + 0.5 * np.sin(tg * 1e-6)
    vx = 2.0 + 0.5 * np.sin(t * 1e-6) + 0.1
    vx[100] += 0.15
    vz_g = -1.0 + 0.0 * tg
    local = {"timestamp": t, "vx": vx, "vy": 0.0 * t, "vz": -0.95 + 0.0 * t}
    gt = {"timestamp": tg, "vx": vx_g, "vy": 0.0 * tg, "vz": vz_g}
    e = estimate_error(SimpleNamespace(local=local, local_gt=gt), 0, 2_000_000)
    assert e["xy"] == pytest.approx(0.25, abs=2e-3) and e["z"] == pytest.approx(0.05, abs=1e-9)
    e = estimate_error(SimpleNamespace(local=local, local_gt=gt), 0, 700_000)  # the window only
    assert e["xy"] == pytest.approx(0.1, abs=2e-3)
    assert estimate_error(SimpleNamespace(local=local, local_gt=None), 0, 2_000_000) == {"xy": 0.0, "z": 0.0}


@pytest.mark.parametrize("a, j", [(3.0, 4.0), (4.0, 4.0), (1.5, 20.0), (5.0, 1.0)])
def test_s_curve_distance_matches_a_simulated_jerk_profile(a, j):
    """The closed form against integrating the time-optimal profile itself: jerk +j until the
    acceleration reaches a (or half the speed is gained), hold, then -j to 0 at v, at 1 ms."""
    for v in (0.3, 1.5, 3.0, 8.0):
        dt, vel, acc, dist, down = 1e-5, 0.0, 0.0, 0.0, False
        while True:
            down = down or vel + acc * acc / (2 * j) >= v  # from here the ramp to 0 gains the rest
            acc = max(acc - j * dt, 0.0) if down else min(acc + j * dt, a)
            if acc <= 0.0:
                break
            vel += acc * dt
            dist += vel * dt
        # the profile ends at vel (v within the step's rounding): the closed form there
        assert vel == pytest.approx(v, rel=1e-3)
        assert E._s_curve_distance(vel, a, j) == pytest.approx(dist, rel=2e-3), (v, a, j)


def test_docs_table_is_what_hexagen_envelope_prints():
    """docs/envelope.md's table against a fresh `hexagen envelope` (every figure within 2 %)."""
    from conftest import ROOT, figures_close

    doc = (ROOT / "docs" / "envelope.md").read_text()
    begin, end = "<!-- hexagen envelope -->\n", "\n<!-- end of hexagen envelope -->"
    shown = doc[doc.index(begin) + len(begin):doc.index(end)].splitlines()
    af = load_airframe("s550-tuned")
    fresh, ok = E.table(af, E.px4_envelope(af))
    assert ok
    fresh = fresh.splitlines()
    assert len(shown) == len(fresh)
    for a, b in zip(shown, fresh, strict=True):
        ca, cb = a.split("|"), b.split("|")
        assert len(ca) == len(cb) and all(figures_close(x.strip(), y.strip()) or x.strip() == y.strip()
                                          for x, y in zip(ca, cb, strict=True)), (a, b)


def test_cli_envelope_end_to_end():
    """`hexagen envelope` as a user types it: the shaped table and exit 0; a --tilt beyond the design's
    tilt compensation limit is one line naming the flag, the file and the range, exit 2."""
    import subprocess
    import sys

    ok = subprocess.run([sys.executable, "-m", "hexagen", "envelope", "--shaped-only", "--speed-xy", "4"],
                        capture_output=True, text=True, timeout=600)
    assert ok.returncode == 0, ok.stderr
    assert "speed xy 4 up 3 down 1.5 m/s" in ok.stdout and ok.stdout.count("| shaped |") == 4
    assert "law alone" not in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "hexagen", "envelope", "--tilt", "50"], capture_output=True,
                         text=True, timeout=600)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.strip().count("\n") == 0 and "--tilt: must be in [5, 35]" in bad.stderr, bad.stderr


def test_sih_envelope_refuses_an_estimate_too_far_off_to_judge(monkeypatch):
    """judge_envelope: a manoeuvre whose estimate was off the truth by more than ESTIMATE_ERROR_MAX_MPS
    (on either axis) fails as not judged, however its speeds came out; just inside, it passes."""
    import dataclasses
    from types import SimpleNamespace

    from hexagen.verify.px4 import edges

    af = load_airframe("s550-tuned")
    env = edges.px4_envelope(af)
    m = E.MANOEUVRES[0]
    good = _synthetic(m, env, af.h)
    log = SimpleNamespace(local={"timestamp": np.arange(0, 10_000_000, 8_000)})
    cap = edges.ESTIMATE_ERROR_MAX_MPS
    for allow, fails in (({"xy": cap - 0.01, "z": 0.0}, False), ({"xy": cap + 0.01, "z": 0.0}, True),
                         ({"xy": 0.0, "z": cap + 0.01}, True)):
        flight = dataclasses.replace(good, allowance=allow)
        monkeypatch.setattr(edges, "envelope_flights", lambda log, af, f=flight: {m.name: f})
        why = edges.judge_envelope(log, af, env)
        assert bool(why) == fails and (not fails or "cannot be judged" in why[0]), (allow, why)
