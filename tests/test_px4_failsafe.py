"""hexagen's PX4 module on its failure paths, in PX4's SIH (hexagen.verify.px4.failsafe): one boot
provokes each failure in turn; each test judges one path from that boot's ULog.

Needs a PX4-Autopilot tree (HEXAGEN_PX4_DIR, conftest.px4_tree), as tests/test_px4_sitl.py. CI
unpacks PX4's snapshot and runs these (.ci/run)."""

import pytest

from conftest import px4_tree, require_module


@pytest.fixture(scope="module")
def px4_built(tmp_path_factory):
    """The PX4 tree with this checkout's module (FLY_AIRFRAME) and the test modules, built."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, build, install

    tree = px4_tree()
    af = load_airframe(FLY_AIRFRAME)
    install(generated_for(af), tree, test_reference=True)
    build(tree, tmp_path_factory.mktemp("px4") / "build.log")
    return tree, af


STEP_OF = {  # the failure boot's steps each test judges (fly_failure_paths flies only those selected)
    "test_arming_in_the_mode_is_refused": ("arming",),
    "test_ten_handovers_one_writer_and_no_thrust_step": ("handovers",),
    "test_stop_while_active_is_refused_and_the_vehicle_flies_on": ("stop",),
    "test_setpoint_stream_lost_in_external_mode_the_commanders_loss_action": ("lost",),
    "test_estimator_reset_moves_the_held_point": ("reset",),
    "test_nan_position_keeps_the_attitude_and_tells_the_commander": ("nan",),
    "test_lost_rotor_hands_over_to_px4_which_lands": ("rotor",),
    "test_a_rotor_lost_in_the_allocator_route_is_flown_on_five": ("rotor-flown",),
    "test_rotors_lost_are_flown_on_five_in_the_allocator_route_as_well_as_the_stock_flies_them": ("rotor-flown",
                                                                                                  "rotors"),
    "test_a_rotor_lost_unreported_is_found_by_the_module_and_flown_on_five": ("rotor-unreported",),
    "test_stale_attitude_gives_the_safe_output_and_the_commanders_failsafe": ("attitude",),
    "test_stale_position_the_module_flies_on_and_tells_the_commander": ("position",),
    "test_position_lost_in_flight_the_commanders_failsafe_lands": ("gps",),
}


@pytest.fixture(scope="module")
def flight(px4_built, request):
    """One boot flying the steps of the selected tests (all of them in a full run; a mutant's one
    killer flies its own step alone, which keeps the mutation gate's PX4 faults short)."""
    from hexagen.verify.px4 import failsafe
    from hexagen.verify.px4.sitl import SIHSetup

    tree, af = px4_built
    selected = {item.originalname for item in request.session.items}
    wanted = {s for t in selected for s in STEP_OF.get(t, ())}
    steps = [s for s in failsafe.STEPS if s in wanted]
    ulog = failsafe.fly_failure_paths(tree, SIHSetup.for_airframe(af, 0.36), steps=steps)
    log = failsafe.Log.read(ulog)
    print("\n" + failsafe.summary(log, af.mass * af.gravity / (6 * af.thrust_max)))
    return log, af


def test_arming_in_the_mode_is_refused(flight):
    from hexagen.verify.px4.failsafe import judge_arming_refused

    assert judge_arming_refused(flight[0]) == []


def test_ten_handovers_one_writer_and_no_thrust_step(flight):
    from hexagen.verify.px4.failsafe import judge_handovers

    log, af = flight
    assert judge_handovers(log, af.mass * af.gravity / (6 * af.thrust_max)) == []  # normalised hover thrust


def test_stop_while_active_is_refused_and_the_vehicle_flies_on(flight):
    from hexagen.verify.px4.failsafe import judge_stop_refused

    assert judge_stop_refused(flight[0]) == []


def test_setpoint_stream_lost_in_external_mode_the_commanders_loss_action(flight):
    from hexagen.verify.px4.failsafe import judge_setpoint_lost

    assert judge_setpoint_lost(flight[0]) == []


def test_estimator_reset_moves_the_held_point(flight):
    from hexagen.verify.px4.failsafe import judge_position_reset

    assert judge_position_reset(flight[0]) == []


def test_nan_position_keeps_the_attitude_and_tells_the_commander(flight):
    from hexagen.verify.px4.failsafe import judge_nan_position

    assert judge_nan_position(flight[0]) == []


def test_lost_rotor_hands_over_to_px4_which_lands(flight):
    from hexagen.verify.px4.failsafe import judge_rotor_lost, rotor_figures

    log, _ = flight
    far, tilt, home_tilt, leave = rotor_figures(log)
    print(f"lost rotor: left the mode after {leave:.2f} s; over the hand-over {far:.2f} m, {tilt:.0f} deg; "
          f"after it {home_tilt:.0f} deg")
    assert judge_rotor_lost(log) == []


def test_a_rotor_lost_in_the_allocator_route_is_flown_on_five(flight):
    """The failure boot's first rotor loss alone (hexagen's Motor 1 in a hover, allocator route): flown
    on five with no hand-back, told, landed in the mode, within issue 26's stock figure (1.4 m) and
    30 deg (rotor_loss.judge_flown; the comparison with the boot's stock is the next test's)."""
    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.failsafe import ROTOR_LOSSES

    loss = ROTOR_LOSSES[0]
    far, tilt, turn = rotor_loss.figures(flight[0], loss)
    print(f"{loss.name}: pushed {far:.2f} m off its reference, tilt {tilt:.1f} deg, heading turned {turn:.0f} deg")
    assert rotor_loss.judge_flown(flight[0], loss) == []


def test_rotors_lost_are_flown_on_five_in_the_allocator_route_as_well_as_the_stock_flies_them(flight):
    """Issue 26 item 6 in the allocator route: three rotors (both spins) lost one at a time in a hover,
    one on the paper's circle, each flown by hexagen's mode on its five-rotor mixer (the motors taken
    from PX4's allocator) with no hand-back, pushed off its reference no farther than PX4's stock
    cascade losing a rotor on the same path in the same boot, below 30 deg, landed in the mode
    (verify/px4/rotor_loss.py judge)."""
    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.failsafe import ROTOR_LOSSES

    why, lines = rotor_loss.judge(flight[0], ROTOR_LOSSES)
    print("rotors lost in the allocator route:\n" + "\n".join(lines))
    assert why == []


def test_a_rotor_lost_unreported_is_found_by_the_module_and_flown_on_five(flight):
    """Issue 26 item 6 with the failure report withheld (a vehicle without ESC telemetry: the module
    reads nothing from failure_detector_status, HEXA_SIM_NO_ESC): PX4's injection stops Motor 4 in a
    hover, the module's own loss detector must name it within 0.5 s, and the mode flies on five with no
    hand-back and lands, pushed off no farther than 1.5 x the stock's hover losses of the same boot
    (issue 26's 1.4 m where the boot flew none), below 30 deg (rotor_loss.judge). And nothing else: over
    the whole boot (every other step, reported losses included) the detector names no rotor outside
    this loss (from its stop to the disarm after its landing), and then only Motor 4."""
    import numpy as np

    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.failsafe import ROTOR_LOSSES, UNREPORTED_LOSS

    log = flight[0]
    hs = log.hexa
    t_off, _, t_down = rotor_loss.windows(log, UNREPORTED_LOSS)
    found = hs["rotors_detected"].astype(int)
    st = log.status
    disarmed = st["timestamp"][(st["timestamp"] > t_down) & (st["arming_state"] != 2)]
    t_end = int(disarmed[0]) if disarmed.size else t_down + 60_000_000
    inside = (hs["timestamp"] >= t_off) & (hs["timestamp"] <= t_end + 1_000_000)
    assert not np.any(found[~inside]), f"the detector named rotors (mask {sorted(set(found[~inside]) - {0})}) elsewhere"
    assert set(found[inside]) <= {0, 1 << (UNREPORTED_LOSS.motor - 1)}, "the detector named another rotor"
    flown = set(rotor_loss.losses_in(log))
    losses = [x for x in ROTOR_LOSSES if x in flown and x.who == "stock" and x.path == "hover"] + [UNREPORTED_LOSS]
    why, lines = rotor_loss.judge(log, losses)
    print("a rotor lost with the report withheld:\n" + "\n".join(lines))
    assert why == []


def test_stale_attitude_gives_the_safe_output_and_the_commanders_failsafe(flight):
    from hexagen.verify.px4.failsafe import judge_stale_attitude

    log, af = flight
    assert judge_stale_attitude(log, af.mass * af.gravity) == []


def test_stale_position_the_module_flies_on_and_tells_the_commander(flight):
    from hexagen.verify.px4.failsafe import judge_stale_position

    assert judge_stale_position(flight[0]) == []


def test_position_lost_in_flight_the_commanders_failsafe_lands(flight):
    from hexagen.verify.px4.failsafe import judge_position_lost

    assert judge_position_lost(flight[0]) == []


PART_OF = {  # the MAVSDK boot's part each test judges (the square is always flown)
    "test_mavsdk_offboard_flies_a_square_on_hexagens_law": "square",
    "test_setpoint_stream_lost_holds_then_the_commanders_failsafe_lands": "stream",
    "test_engaged_on_the_ground_the_mode_refuses_and_the_client_is_told": "ground",
    "test_large_setpoints_stay_in_px4s_envelope": "envelope",
    "test_landing_in_the_mode_ends_disarmed_upright_integrators_held": "landing",
}


@pytest.fixture(scope="module")
def mavsdk_boot(px4_built, request):
    """A boot of its own: MAVSDK's Offboard on hexagen's law (HEXA_OFFB 1), with the edges of flight
    (verify/px4/edges.py: on the ground, the envelope's manoeuvres, a landing in the mode)."""
    require_module("mavsdk", "pip install mavsdk (MAVSDK: the test's MAVLink client)")
    from hexagen.verify.px4 import edges, failsafe
    from hexagen.verify.px4.sitl import SIHSetup

    tree, af = px4_built
    selected = {item.originalname for item in request.session.items}
    parts = [p for p in failsafe.MAVSDK_PARTS if any(PART_OF.get(t) == p for t in selected)]
    boot = failsafe.fly_mavsdk_square(tree, SIHSetup.for_airframe(af, 0.36), parts=parts)
    log, stream = failsafe.Log.read(boot.ulog), failsafe.offboard_stream(boot.ulog)
    for part, show in (("stream", lambda: failsafe.stream_loss(log, stream).line()),
                       ("envelope", lambda: edges.envelope_table(log, af))):
        if part in parts:
            try:
                print("\n" + show())
            except failsafe.PX4Error as exc:  # judged (and failed) by the test
                print(f"\n{exc}")
    return log, stream, boot, af


@pytest.fixture(scope="module")
def mavsdk_flight(mavsdk_boot):
    return mavsdk_boot[:2]


def test_mavsdk_offboard_flies_a_square_on_hexagens_law(mavsdk_flight):
    from hexagen.verify.px4.failsafe import judge_mavsdk_square

    assert judge_mavsdk_square(*mavsdk_flight) == []


def test_setpoint_stream_lost_holds_then_the_commanders_failsafe_lands(mavsdk_flight):
    from hexagen.verify.px4.failsafe import judge_stream_loss

    assert judge_stream_loss(*mavsdk_flight) == []


def test_engaged_on_the_ground_the_mode_refuses_and_the_client_is_told(mavsdk_boot):
    """Armed in Hold on the ground, Offboard (hexagen's mode) requested by the MAVLink client: refused,
    the vehicle stays on the ground upright, and the client's STATUSTEXT says why."""
    from hexagen.verify.px4.edges import judge_ground_refused

    log, _, boot, _ = mavsdk_boot
    assert judge_ground_refused(log, boot.texts) == []


def test_large_setpoints_stay_in_px4s_envelope(mavsdk_boot):
    """MPC_TILTMAX_AIR 25, MPC_XY_VEL_MAX 3: the 10 m step, 5 m climb, 3 m descent and 15 m/s velocity
    setpoint, each within the tilt limit + 2 deg and the speeds + 10 %, at >= 80 % of the binding
    speed, <= 20 % overshoot, the mode never left."""
    from hexagen.verify.px4.edges import judge_envelope, px4_envelope

    log, _, _, af = mavsdk_boot
    assert judge_envelope(log, af, px4_envelope(af)) == []


def test_landing_in_the_mode_ends_disarmed_upright_integrators_held(mavsdk_boot):
    from hexagen.verify.px4.edges import judge_landing

    assert judge_landing(mavsdk_boot[0]) == []


def _rotor_log(leave_s=0.05, drift_m=1.0, tilt_deg=15.0, event_s=0.01, motor=1, lands=True, again=False,
               home_tilt_deg=20.0, home_m=6.0):
    """A failure-boot log around the rotor step, written from the judge's rules: the rotor stops at
    10 s in hexagen's mode (External 1 = nav_state 23 here), the commander leaves after `leave_s`
    (RTL, 5), the vehicle drifts `drift_m` north at most and tilts `tilt_deg` at most, lands at 25 s
    (if `lands`); the ground station is told the event after `event_s` with `motor`; `again`: the
    mode is selected once more before touchdown. The hand-over's drift and tilt peak 1 s after the
    stop; from 14 to 18 s the commander's RTL flies `home_m` home at up to `home_tilt_deg`."""
    import numpy as np

    from hexagen.verify.px4.failsafe import NAV_EXTERNAL1, Log

    us = 1_000_000
    t = np.arange(0, 30 * us, 20_000)
    nav = np.where(t < 10 * us + leave_s * us, NAV_EXTERNAL1, 5)
    if again:
        nav = np.where((t > 15 * us) & (t < 16 * us), NAV_EXTERNAL1, nav)
    status = {"timestamp": t, "nav_state": nav, "arming_state": np.where(t < 25 * us, 2, 1)}
    bump = np.sin(np.pi * np.clip((t - 10 * us) / (2 * us), 0, 1))
    home = np.clip((t - 14 * us) / (4 * us), 0, 1)
    gt = {"timestamp": t, "x": drift_m * bump + home_m * home, "y": np.zeros(t.size), "z": np.full(t.size, -3.0)}
    half = np.radians(tilt_deg * bump + home_tilt_deg * np.sin(np.pi * home)) / 2
    zero = np.zeros(t.size)
    att = {"timestamp": t, "q[0]": np.cos(half), "q[1]": np.sin(half), "q[2]": zero, "q[3]": zero}
    land = {"timestamp": t, "landed": ((t >= 25 * us) & lands).astype(int)}
    events = [{"name": "hexa_robust_control_rotor_lost", "id": 1, "time_boot_ms": int(10_000 + 1000 * event_s),
               "arguments": f"{motor:02x}"}]
    return Log(status, None, None, None, None, att, land, [(10 * us, "INFO [hexa_sitl_relay] mark: rotor-off")],
               local_gt=gt, events=events)


def test_the_rotor_judge_refuses_each_rule_just_past_its_limit():
    """judge_rotor_lost passes a log just inside each rule and refuses one just past it: the hand-over
    later than 0.5 s, the event late or naming another motor, a drift past 5 m or a tilt past 35 deg
    over the hand-over, a tilt past 60 deg on the way home, no landing, the mode taken again in the
    same flight; the way home itself (6 m here) is RTL's route, not a drift."""
    from hexagen.verify.px4.failsafe import judge_rotor_lost

    assert judge_rotor_lost(_rotor_log(leave_s=0.45, drift_m=4.95, tilt_deg=34.0, event_s=0.45,
                                       home_tilt_deg=59.0)) == []
    for bad, words in ((dict(leave_s=0.6), "did not leave"), (dict(event_s=0.6), "no event"),
                       (dict(motor=2), "did not name Motor 1"), (dict(drift_m=5.1), "drifted 5.10 m"),
                       (dict(tilt_deg=36.0), "tilt 36 deg over the hand-over"),
                       (dict(home_tilt_deg=61.0), "tilt 61 deg after the hand-over"),
                       (dict(lands=False), "did not land"),
                       (dict(again=True), "active again")):
        why = judge_rotor_lost(_rotor_log(**bad))
        assert len(why) == 1 and words in why[0], (bad, why)
