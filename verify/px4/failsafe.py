"""hexagen's PX4 module on its failure paths, in PX4's SIH: one boot that provokes each failure in
turn, and a judge per path that reads the boot's ULog (pyulog).

The flight (`fly_failure_paths`), in order, each step found again in the log by the console line
it leaves (`logged_messages`):

1. **arming in the mode**: hexagen's mode selected on the ground, ``commander arm``: refused
   (the mode sets ``mode_req_prevent_arming``).
2. take off with PX4's Takeoff mode, hold 3 m up with the test's reference generator.
3. **hand-overs**: ten switches stock (Offboard, PX4's cascade on the same reference) -> hexagen ->
   stock, 4 s each.
4. **stop while active**: ``hexa_robust_control stop`` in hexagen's mode: refused, the vehicle
   keeps flying in the mode.
4a. **setpoint stream lost** (External Mode 1, ``HEXA_OFFB 0``): the test's reference stops; the
   module holds through ``COM_OF_LOSS_T``, then tells the commander it cannot run, whose loss
   action leaves the mode within 0.5 s more; selected again with no stream, it holds where it
   engaged and says so.
4b. **estimator reset**: holding (the reference stopped), the relay moves the position it passes on
   by (2, -1) m and counts an xy reset, as EKF2 does; 6 s later the opposite: the module must move
   its held point by each, so that the vehicle stays where it is.
4c. **NaN position**: the relay passes on EKF2's position with x and y NaN and its valid flags set:
   the module takes it as invalid (``hexa_px4_guard_estimate``), flies on the attitude (no safe
   output), tells the commander, whose failsafe leaves the mode within 0.5 s; the relay then passes
   the estimate on again and the mode is selected once more.
4d. **a rotor the module cannot fly without**: a spare output (PWM_MAIN_FUNC7) set to drive Motor 1
   too, so the outputs are not the design's and the allocator route may not take the motors; PX4's
   failure injection stops Motor 1 at 10 m: the module asks for Hold at once, where PX4's controllers
   fly the five rotors, and refuses the mode until disarmed; the test lands in Hold's place.
4e. **rotors lost and flown** (ROTOR_LOSSES, verify/px4/rotor_loss.py): with the outputs put back,
   one rotor at a time, in a hover and on the paper's circle, by hexagen's mode (its five-rotor
   mixer, the motors taken from the allocator) and by PX4's stock cascade (Offboard) in the same
   conditions, each landed and the next taken off again.
4f. **a rotor lost unreported** (UNREPORTED_LOSS): a vehicle without ESC telemetry, PX4's failure
   report withheld from the module (HEXA_SIM_NO_ESC 1; the injection still stops the motor): the
   module's own loss detector must find the rotor and fly its five-rotor mixer, judged as 4e with
   the stock's deviation times rotor_loss.UNREPORTED_FACTOR.
5. **stale attitude**: the module reads the estimate through a test relay (``HEXA_SIM_IN 2``,
   ``hexa_sitl_relay``) that stops relaying ``vehicle_attitude``: PX4's own estimate stays healthy,
   the commander does not see the loss, only the module can. Within one period it must stop
   flying on the stale attitude (safe output: hover thrust, no torque) and tell the commander,
   whose failsafe (RTL, then land) must take over within 0.5 s, with no flip.
6. after landing, re-arm and take off, back in hexagen's mode; **stale position**: the relay
   stops relaying ``vehicle_local_position`` (EKF2's own stays valid, so only the module can see
   it): the module keeps flying on the attitude and tells the commander, whose failsafe must take
   over within 0.5 s of the module's position timeout; no flip, lands. Then take off again.
7. **position lost**: ``EKF2_GPS_CTRL 0`` in flight (SIH injects no sensor failure; ``ekf2 stop``
   hangs the shell): EKF2 dead-reckons, then drops ``xy_valid``; the commander's failsafe
   (Descend) must engage within 0.5 s of that, with no flip, and the vehicle land.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hexagen.verify.px4 import rotor_loss
from hexagen.verify.px4.rotor_loss import Loss
from hexagen.verify.px4.sitl import (
    EVENTS_SUFFIX,
    NAV_EXTERNAL1,
    NAV_OFFBOARD,
    PX4Error,
    SIHSession,
    SIHSetup,
    ulog_topic,
)

HANDOVERS = 10
HANDOVER_DWELL_S = 4.0
MARK = {  # console lines (PX4_INFO/ERR of the test's commands) that mark each step in the ULog
    "stop": "refused: the vehicle is armed",
    "reset": "position reset by",
    "freeze": "frozen: attitude",
    "freeze position": "frozen: position",
    "nan position": "nan: position",
    "setpoint stop": "mark: setpoint-stop",
    "setpoint lost": "setpoint stream lost for",
    "hold told": "no setpoint since the engagement: holding",
    "gps": "mark: gps-off",
    "rotor off": "mark: rotor-off",
}
RESET_XY = (2.0, -1.0)
"""m, NED: the estimator reset the relay plays (then its opposite), far beyond the hover's noise."""
RESET_DWELL_S = 6.0
NONFINITE_FLAG = 0x1000
"""HEXA_PX4_EST_NONFINITE (hexa_px4.h): the module's status says a position was not usable."""


STEPS = ("arming", "handovers", "stop", "lost", "reset", "nan", "rotor", "rotor-flown", "rotors", "rotor-unreported",
         "attitude", "position", "gps")
"""The failure boot's steps, in flying order (the module docstring's 1-7; 4a-4f between 4 and 5)."""
ROTOR_LOST = 1
"""The motor (PX4's Motor n, CA_ROTOR n - 1) the rotor step stops by PX4's failure injection."""
ROTOR_EVENT = "hexa_robust_control_rotor_lost"
SPARE_OUTPUT = "PWM_MAIN_FUNC7"
"""An output SIH's hexacopter does not use, set to Motor 1 (101) for the hand-over step: Motor 1 on two
outputs fails the module's output check, so the allocator route may not take the motors after a loss
(check_geometry) and hands over."""
ROTOR_LOSSES = (Loss("hexagen", 1), Loss("stock", 1), Loss("hexagen", 2), Loss("stock", 2), Loss("hexagen", 3),
                Loss("hexagen", 2, "circle"), Loss("stock", 2, "circle"))
"""The allocator route's rotors lost and flown (step 4e), in flying order: Motors 1 and 3 are clockwise
rotors of the generated airframe, Motor 2 counter-clockwise; PX4's stock cascade loses a rotor of each
spin in the hover and Motor 2 on the circle, the same as hexagen, in the same boot. The first, hexagen's
Motor 1, is the step "rotor-flown", the rest "rotors"."""
UNREPORTED_LOSS = Loss("hexagen", 4, "hover", reported=False)
"""Step 4f's loss (the step "rotor-unreported"): Motor 4, a rotor none of ROTOR_LOSSES stops, in a hover
(judged against the stock's hover losses of 4e in the same boot)."""
ROTOR_DEVIATION_MAX = 5.0
"""m: the largest horizontal distance from where the rotor stopped, over the hand-over (until 2 s after
the mode was left), that the rotor step accepts. Over that window it is PX4's Hold that flies (the mode
is left within tens of milliseconds), so the figure is PX4's response, not hexagen's: issue 26 measured
PX4's stock Hold 0.9 and 1.4 m after a lost rotor on SIH's Hexa-X; seven boots of this step on the
generated airframe 1.59, 1.73 and 2.11 m (before the spare output), 2.34, 1.55, 1.61 and 3.50 m (with
it; the last CI's clean clone on 2026-12-25, which failed the 3.0 m this bound was before: 4σ of the
first three, too few to know PX4's spread by); mean of the seven 2.06 m, σ 0.70. 5.0 m is 4.2σ above
that mean and a third of hexagen's 15.7 m without the hand-over, which is what the bound tells apart
(a module that does not hand over is refused by the 0.5-s leave rule first)."""
ROTOR_HANDOVER_S = 2.0
"""s after the mode was left that the hand-over window lasts."""
ROTOR_TILT_MAX_DEG = 60.0
"""deg: the tilt the rest of the way (PX4's Hold and landing on five rotors) may not reach: upright."""
LOST_DWELL_S = 2.0
"""s after the test's setpoint stream stops: the commander's loss action within COM_OF_LOSS_T (PX4's
default 1 s, not set by the failure boot) and its 300-ms check, with the vehicle still in the air."""
NAN_DWELL_S = 1.5
"""s of NaN position before the relay passes the estimate on again: the commander's failsafe acts
within 0.5 s (its checks at 300 ms), and the vehicle is still in the air to be switched back."""


def fly_failure_paths(tree: Path, setup: SIHSetup, altitude: float = 3.0, console: Path | None = None,
                      steps=STEPS, speed: float | None = None) -> Path:
    """The boot described in the module docstring, or only `steps` of it (each judge needs its own
    step alone: the mutation gate flies a fault's step, not the whole boot); returns its ULog."""
    steps = set(steps)
    if steps - set(STEPS):
        raise ValueError(f"unknown failure-boot steps {sorted(steps - set(STEPS))}; known: {STEPS}")
    with SIHSession(tree, setup, console, speed) as px4:
        px4.cmd("param", "set", "SYS_FAILURE_EN", 0)
        px4.cmd("hexa_sitl_relay", "start")
        _start_module(px4, altitude, HEXA_SIM_IN=2)
        if "arming" in steps:  # 1. arming in hexagen's mode
            px4.cmd("commander", "mode", "ext1")
            px4.sleep(1)
            px4.cmd("commander", "arm")
            px4.sleep(2)
            px4.cmd("commander", "mode", "auto:loiter")
            px4.sleep(1)
        # 2. take off with PX4, hold on the reference
        _take_off(px4, altitude)
        if "handovers" in steps:
            # 3. hand-overs (both controllers on EKF2's estimate: on ground truth hexagen would hold
            # another point, EKF2's bias away)
            for _ in range(HANDOVERS):
                px4.cmd("commander", "mode", "ext1")
                px4.sleep(HANDOVER_DWELL_S)
                px4.cmd("commander", "mode", "offboard")
                px4.sleep(HANDOVER_DWELL_S)
        px4.cmd("commander", "mode", "ext1")
        px4.sleep(2)
        if "stop" in steps:  # 4. stop while active
            px4.cmd("hexa_robust_control", "stop")
            px4.sleep(3)
        if "lost" in steps:
            # 4a. the setpoint stream that drove the mode stops: lost after COM_OF_LOSS_T, the commander's
            # loss action; selected again, with no stream, the mode holds where it engaged
            px4.cmd("hexa_sitl_relay", "mark", "setpoint-stop")
            px4.cmd("hexa_sitl_reference", "stop")
            px4.sleep(LOST_DWELL_S)
            px4.cmd("commander", "mode", "ext1")
            px4.sleep(3)
        if "reset" in steps:
            # 4b. an estimator reset while holding (no setpoint since the engagement): the module's estimate
            # (the relay's) jumps, then back
            if "lost" not in steps:
                px4.cmd("hexa_sitl_reference", "stop")
                px4.cmd("commander", "mode", "auto:loiter")
                px4.sleep(1)
                px4.cmd("commander", "mode", "ext1")
            px4.sleep(3)
            px4.cmd("hexa_sitl_relay", "reset", RESET_XY[0], RESET_XY[1])
            px4.sleep(RESET_DWELL_S)
            px4.cmd("hexa_sitl_relay", "reset", -RESET_XY[0], -RESET_XY[1])
            px4.sleep(RESET_DWELL_S)
        if "nan" in steps:
            # 4c. EKF2's position NaN with its valid flags set (as the relay passes it on): the module flies
            # on the attitude, tells the commander, whose failsafe takes over; back in the mode after
            px4.cmd("hexa_sitl_relay", "nan", "position")
            px4.sleep(NAN_DWELL_S)
            px4.cmd("hexa_sitl_relay", "resume")
            px4.sleep(1)
            px4.cmd("commander", "mode", "ext1")
            px4.sleep(2)
        landed = False
        if "rotor" in steps:
            # 4d. a rotor lost in the mode (PX4's failure injection; the allocator stops the motor), at
            # rotor_loss.ROTOR_ALTITUDE_M (3 m leaves no room to catch the first half second, for any controller),
            # with Motor 1 on a spare output too: the module may not take the motors, so it refuses
            # the mode and asks for Hold, where PX4's controllers fly the five rotors; then the test
            # lands in Hold's place
            px4.cmd("param", "set", SPARE_OUTPUT, 101)
            px4.cmd("param", "set", "SYS_FAILURE_EN", 1)
            px4.cmd("param", "set", "CA_FAILURE_MODE", 1)
            px4.cmd("hexa_sitl_reference", "stop")
            px4.cmd("hexa_sitl_reference", "start", 10000, *rotor_loss.CIRCLE, rotor_loss.ROTOR_ALTITUDE_M)
            px4.sleep(rotor_loss.ROTOR_CLIMB_S)
            px4.cmd("hexa_sitl_relay", "mark", "rotor-off")
            px4.cmd("failure", "motor", "off", "-i", ROTOR_LOST)
            px4.sleep(rotor_loss.ROTOR_HOLD_S / 2)
            px4.cmd("commander", "mode", "ext1")  # asked for again: refused while the rotor is lost
            px4.sleep(rotor_loss.ROTOR_HOLD_S / 2)
            px4.cmd("commander", "land")
            _wait_landed(px4, 60)
            px4.cmd("failure", "motor", "ok", "-i", ROTOR_LOST)
            px4.cmd("param", "set", "SYS_FAILURE_EN", 0)
            px4.cmd("param", "set", SPARE_OUTPUT, 0)
            px4.sleep(2)
            landed = True
        # 4e. rotors lost and flown, by hexagen and by the stock cascade: the first loss a step of its own
        # (the mutation gate's module faults fly it alone), the others the next
        for step, losses in (("rotor-flown", ROTOR_LOSSES[:1]), ("rotors", ROTOR_LOSSES[1:]),
                             ("rotor-unreported", (UNREPORTED_LOSS,))):
            if step in steps:
                rotor_loss.fly(px4, losses, airborne=not landed)
                landed = True
        if "attitude" in steps:  # 5. stale attitude
            if landed:
                _again_in_the_mode(px4, altitude)
            px4.cmd("hexa_sitl_relay", "freeze", "attitude")
            _wait_landed(px4, 60)
            px4.cmd("hexa_sitl_relay", "resume")
            px4.sleep(2)
            landed = True
        if "position" in steps:  # 6. (again, after a landing) the position lost to the module alone
            if landed:
                _again_in_the_mode(px4, altitude)
            px4.cmd("hexa_sitl_relay", "freeze", "position")
            _wait_landed(px4, 60)
            px4.cmd("hexa_sitl_relay", "resume")
            px4.sleep(2)
            landed = True
        if "gps" in steps:  # 7. position lost: from the same start as in the whole boot (just taken off,
            # the reference running, 4 s in hexagen's mode), whichever steps came before
            if landed:
                _again_in_the_mode(px4, altitude)
            else:
                px4.cmd("hexa_sitl_reference", "stop")
                _hold_in_offboard(px4, altitude)
                px4.cmd("commander", "mode", "ext1")
                px4.sleep(4)
            px4.cmd("hexa_sitl_relay", "mark", "gps-off")
            px4.cmd("param", "set", "EKF2_GPS_CTRL", 0)
            px4.sleep(8)
            _wait_landed(px4, 60)
    return px4.ulog


def _again_in_the_mode(px4: SIHSession, altitude: float) -> None:
    """After a failsafe landing: take off again with PX4 and switch to hexagen's mode."""
    px4.cmd("hexa_sitl_reference", "stop")
    _take_off(px4, altitude)
    px4.cmd("commander", "mode", "ext1")
    px4.sleep(4)


def _take_off(px4: SIHSession, altitude: float) -> None:
    px4.cmd("commander", "mode", "auto:loiter")  # after a failsafe landing the user's mode may be hexagen's again
    px4.sleep(1)
    px4.cmd("commander", "arm")
    px4.sleep(1)
    px4.cmd("commander", "takeoff")
    px4.sleep(12)
    _hold_in_offboard(px4, altitude)


def _hold_in_offboard(px4: SIHSession, altitude: float) -> None:
    """The test's reference holding where the vehicle is, at `altitude`, flown 4 s by PX4 in Offboard."""
    px4.cmd("hexa_sitl_reference", "start", 10000, 4.0, 0.09, altitude)
    px4.sleep(1)
    px4.cmd("commander", "mode", "offboard")
    px4.sleep(4)


def _start_module(px4: SIHSession, altitude: float, **params) -> None:
    """hexagen's module, started by the airframe at boot (those it reads once at start, HEXA_OFFB,
    are the setup's boot_params), given `params` (RTL at the flight's altitude, so that a failsafe
    lands nearby), once the commander's preflight checks pass: a refusal to arm is then the mode's."""
    for k, v in {"RTL_RETURN_ALT": altitude, "RTL_DESCEND_ALT": altitude, **params}.items():
        px4.cmd("param", "set", k, v)
    px4.require_module()
    if not _wait_status(px4, r"pre_flight_checks_pass: True", 90):
        raise PX4Error("the preflight checks did not pass: cannot test the arming refusal")
    px4.sleep(1)


def _wait_landed(px4: SIHSession, timeout: float) -> None:
    """Until the commander has disarmed after landing (or `timeout` s)."""
    px4.sleep(2)
    _wait_status(px4, r"arming_state: 1\b", timeout - 2)


def _wait_status(px4: SIHSession, pattern: str, timeout: float) -> bool:
    """Poll vehicle_status (PX4's `listener`) each simulated second until it matches `pattern`; False
    after `timeout` s of simulated time."""
    t = px4.clock()
    while px4.clock() - t < timeout:
        if re.search(pattern, px4.cmd("listener", "vehicle_status", "-n", 1)):
            return True
        px4.sleep(1)
    return False


def _events_beside(ulog: Path) -> list[dict] | None:
    p = Path(ulog).with_suffix(EVENTS_SUFFIX)
    return json.loads(p.read_text()) if p.is_file() else None


@dataclass
class Log:
    """The topics the judges read, as numpy arrays (pyulog)."""

    status: dict
    hexa: dict
    thrust: dict
    torque: dict
    local: dict
    attitude_gt: dict
    land: dict
    messages: list[tuple[int, str]]
    local_gt: dict | None = None  # vehicle_local_position_groundtruth
    setpoints: dict | None = None  # trajectory_setpoint
    failsafe: dict | None = None  # failsafe_flags (the commander's per-mode requirement bits)
    events: list[dict] | None = None  # the PX4 events a ground station was sent (sitl.EVENTS_SUFFIX)

    @classmethod
    def read(cls, path: Path) -> Log:
        from pyulog import ULog

        u = ULog(str(path))
        names = ("vehicle_status", "hexa_control_status", "vehicle_thrust_setpoint", "vehicle_torque_setpoint",
                 "vehicle_local_position", "vehicle_attitude_groundtruth", "vehicle_land_detected")
        return cls(*(ulog_topic(u, n, path) for n in names), [(m.timestamp, m.message) for m in u.logged_messages],
                   ulog_topic(u, "vehicle_local_position_groundtruth", path),
                   ulog_topic(u, "trajectory_setpoint", path), ulog_topic(u, "failsafe_flags", path),
                   _events_beside(path))

    def told(self, name: str, t0: int, t1: int | None = None) -> list[int]:
        """Times (us, PX4's clock) at which the ground station was sent the event `name`, in [t0, t1]."""
        if self.events is None:
            raise PX4Error(f"no events recorded beside this ULog ({EVENTS_SUFFIX}): fly it with SIHSession")
        times = [1000 * e["time_boot_ms"] for e in self.events if e["name"] == name]
        return [t for t in times if t >= t0 - 1000 and (t1 is None or t <= t1)]  # (the event's ms resolution)

    def marks(self, text: str) -> list[int]:
        """Times (us) of the console lines containing `text`."""
        return [t for t, m in self.messages if text in m]

    def mark(self, text: str) -> int:
        """Time (us) of the first console line containing `text`."""
        times = self.marks(text)
        if not times:
            raise PX4Error(f"the log has no console line {text!r}: that step of the flight did not happen")
        return times[0]

    def nav_at(self, t: int) -> int:
        k = np.searchsorted(self.status["timestamp"], t, side="right") - 1
        return int(self.status["nav_state"][max(k, 0)])

    def tilt(self, t0: int, t1: int) -> np.ndarray:
        """Ground-truth tilt (deg) of each sample in [t0, t1]."""
        a = self.attitude_gt
        w = (a["timestamp"] >= t0) & (a["timestamp"] <= t1)
        q1, q2 = a["q[1]"][w], a["q[2]"][w]
        cos_tilt = 1 - 2 * (q1 ** 2 + q2 ** 2)  # body z against NED z
        return np.degrees(np.arccos(np.clip(cos_tilt, -1, 1)))

    def tilt_max(self, t0: int, t1: int) -> float:
        """Largest ground-truth tilt (deg) in [t0, t1]."""
        tilt = self.tilt(t0, t1)
        return float(tilt.max()) if tilt.size else float("nan")

    def left_mode(self, t: int) -> np.ndarray:
        """Times (us) from `t` on at which hexagen's mode was not the active one (the first: when it was left)."""
        st = self.status
        return st["timestamp"][(st["timestamp"] >= t) & (st["nav_state"] != NAV_EXTERNAL1)]

    def safe_outputs(self, t: int) -> np.ndarray:
        """Times (us) after `t` of the steps in which the module published its safe output."""
        h = self.hexa
        return h["timestamp"][(h["timestamp"] > t) & (h["safe_output"] > 0)]

    def landed_after(self, t: int) -> bool:
        """Landed after `t` and before the vehicle was next armed (a later flight's landing does not count)."""
        st = self.status
        armed = st["arming_state"] == 2
        rearm = st["timestamp"][(st["timestamp"] > t) & armed & ~np.roll(armed, 1)]
        end = rearm[0] if rearm.size else np.iinfo(np.int64).max
        ld = self.land
        return bool(np.any(ld["landed"][(ld["timestamp"] > t) & (ld["timestamp"] < end)] > 0))


def switches(log: Log, into: int) -> np.ndarray:
    """Times (us) at which vehicle_status.nav_state became `into`."""
    t, nav = log.status["timestamp"], log.status["nav_state"].astype(int)
    k = np.flatnonzero((nav[1:] == into) & (nav[:-1] != into)) + 1
    return t[k]


def _no_flip_and_lands(log: Log, t: int, what: str) -> list[str]:
    """After a failure at `t`: the ground-truth tilt stays below TILT_MAX_DEG for 10 s, and the
    vehicle lands."""
    out = []
    tilt = log.tilt_max(t, t + 10e6)
    if not tilt < TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg after {what}")
    if not log.landed_after(t):
        out.append(f"did not land after {what}")
    return out


def judge_arming_refused(log: Log) -> list[str]:
    """Selected on the ground, hexagen's mode fails the commander's arming checks (which pass in
    the mode before and after it), and the vehicle stays disarmed in it."""
    st = log.status
    armed_in_mode = (st["nav_state"] == NAV_EXTERNAL1) & (st["arming_state"] == 2)
    first_arm = st["timestamp"][np.argmax(st["arming_state"] == 2)] if np.any(st["arming_state"] == 2) else None
    if first_arm is None:
        return ["the vehicle never armed"]
    before = st["timestamp"] < first_arm
    if not np.any((st["nav_state"] == NAV_EXTERNAL1) & before):
        return ["hexagen's mode was never selected on the ground"]
    if np.any(armed_in_mode & (st["timestamp"] <= first_arm + 1e6)):
        return ["armed in hexagen's mode: the arming request was not refused"]
    in_mode = (st["nav_state"] == NAV_EXTERNAL1) & before
    other = (st["nav_state"] != NAV_EXTERNAL1) & before & (st["timestamp"] > st["timestamp"][in_mode][0])
    out = []
    if np.any(st["pre_flight_checks_pass"][in_mode] > 0):
        out.append("the arming checks passed in hexagen's mode: the refusal was not the mode's")
    h = log.hexa
    t_in = st["timestamp"][in_mode]
    idle = (h["timestamp"] >= t_in[0]) & (h["timestamp"] <= t_in[-1])
    if not np.any(idle) or np.any((h["inhibit"][idle].astype(int) & ~INHIBIT_LANDED) != 0):
        out.append("the module reported an input problem while the mode was selected on the ground: the refusal "
                   "may be that, not the mode's mode_req_prevent_arming")
    if not np.any(st["pre_flight_checks_pass"][other] > 0):
        out.append("the arming checks did not pass in the mode after hexagen's: the refusal may not be the mode's")
    # on the ground the mode also reports that it cannot run (INHIBIT_LANDED), which alone would refuse
    # arming too: the mode's own mode_req_prevent_arming must be what the commander holds for it
    fs = log.failsafe
    w = (fs["timestamp"] >= t_in[0]) & (fs["timestamp"] <= t_in[-1])
    if not np.any(w) or not np.all(fs["mode_req_prevent_arming"][w].astype(np.int64) & (1 << NAV_EXTERNAL1)):
        out.append("the commander does not hold mode_req_prevent_arming for hexagen's mode: the refusal was the "
                   "ground inhibit's alone")
    return out


INHIBIT_LANDED = 1 << 7
"""HexaRobustControl::INHIBIT_LANDED: on the ground, the mode reports it cannot run (the arming refusal's
premise is an input problem's absence; being on the ground is not one)."""
THRUST_STEP_MAX = 0.10  # of the hover thrust
STEP_WINDOW_S = 1.5
"""A hand-over's step is the change of the mean thrust across the switch, over 1.5 s either side.
On EKF2 hexagen's thrust varies by 10-28 % of hover from one sample to the next, with a slow wander
(its noise: issue of its own), so short means cannot judge a 10 % step. Measured here (2026-12-17),
the largest of the 20 switches of a boot was 5.2-9.9 % of hover with 0.5-s means and 4.7-7.8 %
with 1-s ones (ten boots), and 3.5-5.5 % with 1.5-s ones (eleven): 1.5 s is the shortest window
whose noise stays well inside 10 % (a margin of 1.8). On s550-tuned, the airframe PX4 flies now
(3.7 times quieter in thrust), one boot gave 6.2 % with 0.5-s means, 4.2 % with 1-s and 3.4 %
with 1.5-s ones: too few boots yet to shorten the window. What it catches is a level that moves for seconds (a wrong
hover-thrust model, a stale integral action); it does not catch a short bump: a boot where hexagen,
on ground truth, engaged 0.5 m from the stock controller's reference gave 21.5 % over 0.5 s but
9.3 % over 1 s. Judging those needs a quieter law first."""


def handover_steps(log: Log, hover_thrust: float) -> list[float]:
    """Per switch into or out of hexagen's mode during the hand-over phase: |mean thrust over
    STEP_WINDOW_S after - mean over STEP_WINDOW_S before| as a fraction of the hover thrust
    (normalised, FRD z)."""
    th_t, th = log.thrust["timestamp"], -log.thrust["xyz[2]"]
    times = np.sort(np.concatenate([switches(log, NAV_EXTERNAL1), switches(log, NAV_OFFBOARD)]))
    first_offboard = switches(log, NAV_OFFBOARD)
    # after the first switch to Offboard (the take-off's), the hand-overs are the next 2 x HANDOVERS
    times = times[times > first_offboard[0]][:2 * HANDOVERS] if first_offboard.size else times[:0]
    w = STEP_WINDOW_S * 1e6
    out = []
    for t in times:
        before = th[(th_t >= t - w) & (th_t < t)]
        after = th[(th_t >= t) & (th_t < t + w)]
        if before.size and after.size:
            out.append(float(abs(after.mean() - before.mean()) / hover_thrust))
    return out


HANDOFF_S = 0.03
"""s: the module gives up or takes the setpoints within this of the commander's switch (its step
follows the vehicle_status that carries the switch; one 10-ms period plus the 4-ms SIH tick and
the work queue's scheduling)."""


def writer_overlaps(log: Log) -> list[float]:
    """Per hand-over window (from the first switch to Offboard on): the seconds in which the module
    published engaged steps (its setpoints) while another mode was active, beyond HANDOFF_S after
    the switch away from its mode. A hand-over has one writer at a time: PX4's rate controller runs
    only in its own modes, hexagen's only in its own."""
    st, h = log.status, log.hexa
    first = switches(log, NAV_OFFBOARD)
    if not first.size:
        return []
    nav = st["nav_state"].astype(int)
    out = []
    for k in np.flatnonzero((nav[1:] != NAV_EXTERNAL1) & (nav[:-1] == NAV_EXTERNAL1)) + 1:
        t_out = st["timestamp"][k]
        if t_out < first[0]:
            continue
        later = st["timestamp"][(st["timestamp"] > t_out) & (nav == NAV_EXTERNAL1)]
        t_back = later[0] if later.size else st["timestamp"][-1]
        w = (h["timestamp"] > t_out + HANDOFF_S * 1e6) & (h["timestamp"] < t_back) & (h["engaged"] > 0)
        out.append(float((h["timestamp"][w][-1] - t_out) * 1e-6) if np.any(w) else 0.0)
    return out


def judge_handovers(log: Log, hover_thrust: float) -> list[str]:
    steps = handover_steps(log, hover_thrust)
    if len(steps) < 2 * HANDOVERS - 1:
        return [f"{len(steps)} hand-overs found, {2 * HANDOVERS - 1} expected"]
    worst = max(steps)
    out = [] if worst < THRUST_STEP_MAX else [f"thrust step {100 * worst:.1f} % of hover at a hand-over (max "
                                                f"{100 * THRUST_STEP_MAX:.0f} %)"]
    late = max(writer_overlaps(log), default=0.0)
    if late > 0:
        out.append(f"hexagen still published its setpoints {late:.2f} s after a hand-over to another mode "
                   f"(two writers; allowed {HANDOFF_S:g} s)")
    return out


def judge_stop_refused(log: Log) -> list[str]:
    t = log.mark(MARK["stop"])
    h = log.hexa
    after = (h["timestamp"] > t + 1e6) & (h["timestamp"] < t + 2.5e6)
    out = []
    if log.nav_at(t + 2.5e6) != NAV_EXTERNAL1:
        out.append("the mode was left after `stop`")
    if not np.any(after) or not np.all(h["engaged"][after] > 0):
        out.append("the module did not keep flying after `stop`")
    return out


FAILSAFE_WITHIN_S = 0.5
TILT_MAX_DEG = 35.0
PERIOD_S = 0.01


RESET_MOVE_MAX = 0.5
"""m: how far EKF2's own (unreset) position, averaged over the last 4 s of the RESET_DWELL_S after a
reset, may lie from its average over the 2 s before, while the module holds. On EKF2 hexagen's hover
wanders with about 0.13 m standard deviation (codegen/noise.py predicts 0.13 m for x; its largest
excursion in 6 s reached 0.25 m in a boot here), so two such means differ by about 0.15 m (1 σ); a
reset the module ignored moves the vehicle by the reset itself, 2.24 m, most of it in those 4 s."""


def judge_position_reset(log: Log) -> list[str]:
    """Holding in hexagen's mode, the estimate the module reads jumps by RESET_XY (the relay's
    reset: xy_reset_counter + 1, delta_xy), then back: the module moves its held point by each
    reset (its status flags HEXA_PX4_EST_RESET, its position error does not jump), so the vehicle
    stays where it was (EKF2's own position, which the relay does not touch, moves on average less
    than RESET_MOVE_MAX)."""
    times = log.marks(MARK["reset"])
    if len(times) != 2:
        return [f"{len(times)} estimator resets in the log, 2 expected"]
    out = []
    h, lp = log.hexa, log.local
    est_reset = 0x400  # HEXA_PX4_EST_RESET (hexa_px4.h)
    size = math.hypot(*RESET_XY)
    for k, t in enumerate(times):
        if log.nav_at(t) != NAV_EXTERNAL1:
            out.append(f"reset {k + 1}: hexagen's mode was not active")
            continue
        w = (h["timestamp"] > t) & (h["timestamp"] < t + 0.5e6)
        if not np.any(h["reference_flags"][w].astype(np.int64) & est_reset):
            out.append(f"reset {k + 1}: the module did not report the estimator reset")
        ex, ey, ht = h["position_error[0]"], h["position_error[1]"], h["timestamp"]
        b, a = (ht > t - 0.3e6) & (ht <= t), (ht > t) & (ht < t + 0.3e6)
        if np.any(a) and np.any(b):
            jump = math.hypot(ex[a].mean() - ex[b].mean(), ey[a].mean() - ey[b].mean())
            if jump > 0.5 * size:
                out.append(f"reset {k + 1}: the position error jumped by {jump:.2f} m: the held point did not "
                           "move with the reset")
        move = _move_after(lp, t)
        if move is None:
            out.append(f"reset {k + 1}: no local position around it")
        elif not move < RESET_MOVE_MAX:
            out.append(f"reset {k + 1}: the vehicle moved {move:.2f} m (max {RESET_MOVE_MAX} m) after an estimator "
                       f"reset of {size:.2f} m")
    return out


def _move_after(lp: dict, t: int) -> float | None:
    """How far the vehicle (m, EKF2's position) was, on average over the last 4 s of the RESET_DWELL_S
    after `t`, from where it was on average in the 2 s before (None: no samples)."""
    ts = lp["timestamp"]
    at = (ts > t - 2e6) & (ts <= t)
    later = (ts > t + (RESET_DWELL_S - 4.0) * 1e6) & (ts < t + RESET_DWELL_S * 1e6)
    if not np.any(at) or not np.any(later):
        return None
    return math.hypot(lp["x"][later].mean() - lp["x"][at].mean(), lp["y"][later].mean() - lp["y"][at].mean())


def reset_moves(log: Log) -> list[float]:
    """The move after each reset, for the summary."""
    moves = [_move_after(log.local, t) for t in log.marks(MARK["reset"])]
    return [m for m in moves if m is not None]


def told(log: Log, name: str, t0: int, within_s: float, what: str) -> list[str]:
    """The ground station was sent the PX4 event `name` within `within_s` of `t0` (what a MAVLink
    client read off PX4's ground-station link: mavlink_events.py), else why not."""
    if log.told(name, t0, t0 + int(within_s * 1e6)):
        return []
    seen = sorted({e["name"] or str(e["id"]) for e in log.events if 1000 * e["time_boot_ms"] >= t0 - 1000})
    return [f"{what}: the ground station got no event {name} within {within_s:g} s (got: {seen[:6]})"]


INPUTS_LOST_EVENT = "hexa_robust_control_inputs_lost"
SETPOINT_LOST_EVENT = "hexa_robust_control_setpoint_lost"


def judge_stale_attitude(log: Log, hover_thrust_n: float) -> list[str]:
    """From the relay's freeze: the safe output (hover thrust `hover_thrust_n`, no torque, as the
    module's status records what it published) within the module's timeout plus two periods, the
    mode left within 0.5 s, fresh setpoints until then, the ground station told (an event), no flip,
    landed."""
    t = log.mark(MARK["freeze"])
    h = log.hexa
    is_safe = (h["timestamp"] > t) & (h["safe_output"] > 0)
    safe = log.safe_outputs(t)
    out = []
    wrench = np.stack([h["thrust"][is_safe] - hover_thrust_n, *(h[f"torque[{i}]"][is_safe] for i in range(3))])
    if wrench.size and float(np.abs(wrench).max()) > 1e-3 * hover_thrust_n:
        out.append("the safe output published was not hover thrust and zero torque")
    timeout = 5 * PERIOD_S  # ATTITUDE_TIMEOUT_US of the module
    if not safe.size or (safe[0] - t) * 1e-6 > timeout + 2 * PERIOD_S:
        out.append("no safe output within the attitude timeout plus two periods of the freeze"
                   + (f" (first after {(safe[0] - t) * 1e-6:.3f} s)" if safe.size else ""))
    left = log.left_mode(t)
    if not left.size or (left[0] - t) * 1e-6 > FAILSAFE_WITHIN_S + timeout:
        out.append("the commander did not leave hexagen's mode within 0.5 s"
                   + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    if left.size:
        # what the allocator got until then: a fresh setpoint every period (never its last one
        # repeated), and from the timeout on no torque
        tq = log.torque
        w = (tq["timestamp"] > t) & (tq["timestamp"] < left[0])
        times = np.concatenate([[t], tq["timestamp"][w], [left[0]]])
        gap = float(np.max(np.diff(times))) * 1e-6
        if gap > 5 * PERIOD_S:  # logged at most every 20 ms (logged_topics.cpp)
            out.append(f"no torque setpoint for {gap:.3f} s between the loss and the mode's exit: the allocator "
                       "repeated its last command")
        late = w & (tq["timestamp"] > t + (timeout + 2 * PERIOD_S) * 1e6)
        torque = np.abs(np.stack([tq[f"xyz[{i}]"][late] for i in range(3)]))
        if torque.size and float(torque.max()) > 0.0:
            out.append(f"torque {float(torque.max()):.3f} (normalised) commanded on a stale attitude")
    out += told(log, INPUTS_LOST_EVENT, t, timeout + FAILSAFE_WITHIN_S, "the attitude was lost")
    return out + _no_flip_and_lands(log, t, "the attitude was lost")


def judge_stale_position(log: Log) -> list[str]:
    """From the relay's position freeze: the module keeps flying on what is still valid (no safe
    output), its arming-check reply makes the commander leave the mode within 0.5 s of the module's
    position timeout (10 periods), the ground station told (an event), no flip, landed."""
    t = log.mark(MARK["freeze position"])
    out = []
    if log.nav_at(t) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when its position froze"]
    timeout = 10 * PERIOD_S  # POSITION_TIMEOUT_US of the module
    left = log.left_mode(t)
    if not left.size or (left[0] - t) * 1e-6 > FAILSAFE_WITHIN_S + timeout:
        out.append("the commander did not leave hexagen's mode within 0.5 s of the position timeout"
                   + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    safe = log.safe_outputs(t)
    if left.size and safe.size and safe[0] < left[0]:
        out.append("the module gave up the attitude (safe output) on a lost position: it should fly on the attitude")
    out += told(log, INPUTS_LOST_EVENT, t, timeout + FAILSAFE_WITHIN_S, "the position froze")
    return out + _no_flip_and_lands(log, t, "the position froze")


def judge_setpoint_lost(log: Log) -> list[str]:
    """From the stop of the setpoint stream in External Mode 1 (HEXA_OFFB 0): the mode holds through
    COM_OF_LOSS_T (read from the module's console line), then tells the commander it cannot run, which
    leaves the mode within 0.5 s more, and the ground station is told (an event); selected again with
    no stream, it holds where it engaged (its console says so) and is not left for the 3 s flown."""
    t = log.mark(MARK["setpoint stop"])
    out = []
    if log.nav_at(t) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when its setpoint stream stopped"]
    lost = [(tt, m) for tt, m in log.messages if MARK["setpoint lost"] in m and tt >= t]
    if not lost:
        return ["the module never said its setpoint stream was lost"]
    loss_s = float(re.search(r"lost for ([\d.]+) s", lost[0][1]).group(1))
    left = log.left_mode(t)
    if not left.size or (left[0] - t) * 1e-6 > loss_s + FAILSAFE_WITHIN_S:
        out.append(f"the commander did not leave hexagen's mode within {loss_s + FAILSAFE_WITHIN_S:.1f} s of the "
                   "stream's stop" + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    elif (left[0] - t) * 1e-6 < loss_s - 0.1:
        out.append(f"hexagen's mode was left {(left[0] - t) * 1e-6:.2f} s after the stop, before COM_OF_LOSS_T "
                   f"({loss_s:g} s): the hold was not kept")
    safe = log.safe_outputs(t)
    if left.size and safe.size and safe[0] < left[0]:
        out.append("a safe output while the stream was lost: the module should hold on the attitude")
    out += told(log, SETPOINT_LOST_EVENT, t, loss_s + FAILSAFE_WITHIN_S, "the setpoint stream was lost")
    st = log.status
    back = st["timestamp"][(st["timestamp"] > (left[0] if left.size else t)) & (st["nav_state"] == NAV_EXTERNAL1)]
    if not back.size:
        return [*out, "hexagen's mode was never selected again after the loss"]
    hold_told = [tt for tt in log.marks(MARK["hold told"]) if tt > back[0]]
    if not hold_told:
        out.append("selected again with no stream, the module never said it holds")
    left_again = log.left_mode(back[0])
    if left_again.size and (left_again[0] - back[0]) * 1e-6 < 3.0:
        out.append("selected again with no stream, the mode was left within 3 s: it should hold")
    tilt = log.tilt_max(t, back[0] + 3e6)
    if not tilt < TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg after the stream's loss")
    return out


def judge_nan_position(log: Log) -> list[str]:
    """From the relay's NaN position (valid flags set): the module flags it (HEXA_PX4_EST_NONFINITE) and
    keeps flying on the attitude (no safe output), its arming-check reply makes the commander leave
    the mode within 0.5 s, the ground station is told (an event), and the vehicle stays upright (tilt
    below TILT_MAX_DEG over the 3 s after)."""
    t = log.mark(MARK["nan position"])
    out = []
    if log.nav_at(t) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when its position turned NaN"]
    left = log.left_mode(t)
    if not left.size or (left[0] - t) * 1e-6 > FAILSAFE_WITHIN_S:
        out.append("the commander did not leave hexagen's mode within 0.5 s of the NaN position"
                   + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    h = log.hexa
    w = (h["timestamp"] > t) & (h["timestamp"] <= (left[0] if left.size else t + 1e6))
    if not np.any(h["reference_flags"][w].astype(np.int64) & NONFINITE_FLAG):
        out.append("the module never flagged the NaN position (HEXA_PX4_EST_NONFINITE)")
    safe = log.safe_outputs(t)
    if safe.size and (not left.size or safe[0] < left[0]):
        out.append("the module gave up the attitude (safe output) on a NaN position: it should fly on the attitude")
    tilt = log.tilt_max(t, t + 3e6)
    if not tilt < TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg after the NaN position")
    out += told(log, INPUTS_LOST_EVENT, t, FAILSAFE_WITHIN_S, "the position turned NaN")
    return out


def judge_position_lost(log: Log) -> list[str]:
    lp = log.local
    off = log.mark(MARK["gps"])
    invalid = lp["timestamp"][(lp["timestamp"] > off) & (lp["xy_valid"] == 0)]
    if not invalid.size:
        return ["the horizontal position estimate never became invalid (EKF2_GPS_CTRL 0)"]
    t = invalid[0]
    out = []
    if log.nav_at(t - 0.5e6) != NAV_EXTERNAL1:
        out.append("hexagen's mode was not active when the position was lost")
    left = log.left_mode(t)
    if not left.size or (left[0] - t) * 1e-6 > FAILSAFE_WITHIN_S:
        out.append("the commander's failsafe did not engage within 0.5 s of the position loss"
                   + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    return out + _no_flip_and_lands(log, t, "the position was lost")


def _rotor_windows(log: Log) -> tuple[int, np.ndarray, int, int]:
    """(the rotor's stop, the times the mode was not active after it, the hand-over window's end,
    touchdown) in us."""
    t = log.mark(MARK["rotor off"])
    left = log.left_mode(t)
    ld = log.land
    down = ld["timestamp"][(ld["timestamp"] > t) & (ld["landed"] > 0)]
    t_down = int(down[0]) if down.size else int(t + 60e6)
    t_hand = int(min((left[0] if left.size else t) + ROTOR_HANDOVER_S * 1e6, t_down))
    return t, left, t_hand, t_down


def _drift(log: Log, t0: int, t1: int) -> float:
    gt = log.local_gt
    w = (gt["timestamp"] >= t0) & (gt["timestamp"] <= t1)
    if not w.any():
        return math.nan
    x, y = gt["x"][w], gt["y"][w]
    return float(np.max(np.hypot(x - x[0], y - y[0])))


def judge_rotor_lost(log: Log) -> list[str]:
    """From the rotor's stop (PX4's failure injection, ROTOR_LOST): the ground station is told
    (ROTOR_EVENT, with the motor) and the commander leaves hexagen's mode, each within 0.5 s; over the
    hand-over (until ROTOR_HANDOVER_S after the mode was left) the vehicle stays within
    ROTOR_DEVIATION_MAX of where it was, horizontally, and below TILT_MAX_DEG; the rest of the way
    (Hold, then the landing, on PX4's controllers) below ROTOR_TILT_MAX_DEG; it lands, and hexagen's
    mode is not taken again in that flight (the step asks for it again in Hold)."""
    t, left, t_hand, t_down = _rotor_windows(log)
    out = []
    if log.nav_at(t) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when the rotor stopped"]
    if not left.size or (left[0] - t) * 1e-6 > FAILSAFE_WITHIN_S:
        out.append("the commander did not leave hexagen's mode within 0.5 s of the lost rotor"
                   + (f" (after {(left[0] - t) * 1e-6:.2f} s)" if left.size else ""))
    out += told(log, ROTOR_EVENT, t, FAILSAFE_WITHIN_S, "a rotor was lost")
    if log.events is not None and not any(e["name"] == ROTOR_EVENT and e["arguments"][:2] == f"{ROTOR_LOST:02x}"
                                          for e in log.events if 1000 * e["time_boot_ms"] >= t - 1000):
        out.append(f"the rotor-lost event did not name Motor {ROTOR_LOST}")
    far = _drift(log, t, t_hand)
    if not far <= ROTOR_DEVIATION_MAX:
        out.append(f"drifted {far:.2f} m over the hand-over (max {ROTOR_DEVIATION_MAX:g})")
    tilt = log.tilt_max(t, t_hand)
    if not tilt < TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg over the hand-over")
    rest = log.tilt_max(t_hand, t_down)
    if rest >= ROTOR_TILT_MAX_DEG:
        out.append(f"tilt {rest:.0f} deg after the hand-over")
    if t_down >= t + 60e6:
        out.append("did not land after the lost rotor")
    st = log.status
    ts = st["timestamp"]
    if left.size and np.any((ts > left[0]) & (ts < t_down) & (st["nav_state"] == NAV_EXTERNAL1)):
        out.append("hexagen's mode was active again after the lost rotor, in the same flight")
    return out


def rotor_figures(log: Log) -> tuple[float, float, float, float]:
    """(largest horizontal deviation m and tilt deg over the hand-over, largest tilt deg on the way
    home, time to leave the mode s) after the rotor step."""
    t, left, t_hand, t_down = _rotor_windows(log)
    return (_drift(log, t, t_hand), log.tilt_max(t, t_hand), log.tilt_max(t_hand, t_down),
            (left[0] - t) * 1e-6 if left.size else math.nan)


def summary(log: Log, hover_thrust: float) -> str:
    """What was measured, one line per path (printed by the test and by `hexagen px4 failsafe`)."""
    steps = handover_steps(log, hover_thrust)
    first = (f"hand-overs: {len(steps)}, largest thrust step {100 * max(steps, default=math.nan):.1f} % of hover, "
             f"hexagen writing after a switch away: {max(writer_overlaps(log), default=0.0):.2f} s")
    try:
        freeze = log.mark(MARK["freeze"])
    except PX4Error as exc:
        return f"{first}\n{exc}"
    safe, left = log.safe_outputs(freeze), log.left_mode(freeze)
    moves = reset_moves(log)
    lines = [
        first,
        f"estimator resets of {math.hypot(*RESET_XY):.2f} m: the vehicle moved "
        + ", ".join(f"{m:.3f}" for m in moves) + " m" if moves else "estimator resets: none found",
        f"stale attitude: safe output after {(safe[0] - freeze) * 1e-6:.3f} s, mode left after "
        f"{(left[0] - freeze) * 1e-6:.2f} s, max tilt {log.tilt_max(freeze, freeze + 10e6):.1f} deg"
        if safe.size and left.size else "stale attitude: no reaction found",
    ]
    try:
        t = log.mark(MARK["freeze position"])
        left = log.left_mode(t)
        lines.append(f"stale position: mode left after {(left[0] - t) * 1e-6:.2f} s, max tilt "
                     f"{log.tilt_max(t, t + 10e6):.1f} deg" if left.size else "stale position: no reaction found")
    except PX4Error as exc:
        lines.append(str(exc))
    return "\n".join(lines)


# == A MAVLink client: MAVSDK flies a square through Offboard, on hexagen's law (HEXA_OFFB 1)

SQUARE = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (0.0, 0.0))  # m, NED north, east
CORNER_S = 8.0
CORNER_TOL_M = 0.3  # on the estimate the law sees: EKF2's bias is not the law's error
MAVLINK_URL = "udpin://0.0.0.0:14540"  # PX4 SITL's onboard MAVLink instance sends to 14540
RUN_OUT_MPS = 1.0
"""m/s north: after the square the client streams velocity setpoints only (no position), then stops
while the vehicle moves. Taken as fresh, the last one would carry it on at this speed until the
commander acts; held, the vehicle stops where the setpoint went stale."""
RUN_OUT_S = 3.0
STREAM_LOSS_T_S = 3.0
"""COM_OF_LOSS_T for the MAVSDK boot. PX4's default (1 s) leaves half a second between hexagen's
setpoint timeout (0.5 s) and the commander's failsafe: too short to tell a hold from a run-on. 3 s
leaves 2.5 s, in which running on at RUN_OUT_MPS would cover 2.5 m."""
HOLD_TOL_M = 0.75
"""m: how far from where the setpoint went stale a hold may carry the vehicle: braking from
RUN_OUT_MPS (the law's position loop, ~6 m/s^2 per metre, overshoots a few decimetres) plus
EKF2's wander; running on covers 2.5 m."""


@dataclass
class MavsdkBoot:
    """The MAVSDK boot: its ULog and the STATUSTEXT lines the client received (verify/px4/edges.py)."""

    ulog: Path
    texts: list[str]


MAVSDK_PARTS = ("ground", "square", "envelope", "landing", "stream")
"""The MAVSDK boot's parts, in flying order; the square (the client's Offboard on hexagen's law) is
always flown: the others start from it."""


def fly_mavsdk_square(tree: Path, setup: SIHSetup, altitude: float = 3.0, console: Path | None = None,
                      speed: float | None = None, parts=MAVSDK_PARTS) -> MavsdkBoot:
    """One boot with hexagen's mode standing in for Offboard (``HEXA_OFFB 1``), PX4's envelope set to
    edges.ENVELOPE_PARAMS: a MAVSDK client (PyPI ``mavsdk``, its own C library) arms on the ground and
    asks for Offboard (refused: edges part 1), takes off (PX4's Takeoff mode), starts Offboard,
    flies SQUARE at `altitude` streaming position setpoints, the envelope's manoeuvres (part 2),
    lands in the mode on a descending velocity setpoint (part 3); then, taken off again, stops
    streaming altogether (the client closes) while flying north on velocity setpoints alone
    (RUN_OUT_MPS): hexagen holds once the last one is stale, then the commander's failsafe
    (COM_OF_LOSS_T = STREAM_LOSS_T_S) lands the vehicle. Only `parts` of it (MAVSDK_PARTS; the square
    always) when given: a judge needs its own part alone, and the mutation gate flies a fault's
    part, not the whole boot."""
    parts = set(parts) | {"square"}
    if parts - set(MAVSDK_PARTS):
        raise ValueError(f"unknown MAVSDK-boot parts {sorted(parts - set(MAVSDK_PARTS))}; known: {MAVSDK_PARTS}")
    from mavsdk.component_type import ComponentType
    from mavsdk.mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    from hexagen.verify.px4 import edges

    texts: list[str] = []
    setup = replace(setup, boot_params={**setup.boot_params, "HEXA_OFFB": 1})  # read once, at the module's start
    with SIHSession(tree, setup, console, speed) as px4:
        _start_module(px4, altitude, COM_OF_LOSS_T=STREAM_LOSS_T_S, **edges.ENVELOPE_PARAMS)
        mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            mavsdk.add_any_connection(MAVLINK_URL)
            system = mavsdk.first_autopilot(timeout_s=30.0)
            if system is None:
                raise PX4Error(f"MAVSDK found no autopilot on {MAVLINK_URL}")
            action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
            telemetry.subscribe_status_text(lambda st, _ud: texts.append(st.text))
            px4.cmd("param", "set", "MIS_TAKEOFF_ALT", altitude)
            if "ground" in parts:
                edges.ground_refusal(px4, action, offboard, altitude)
            else:
                action.arm()
            action.takeoff()
            px4.sleep(12)
            north, east = SQUARE[0]
            offboard.set_position_ned(PositionNedYaw(north, east, -altitude, 0.0))
            px4.sleep(1)
            offboard.start()
            for north, east in SQUARE:
                # streamed by the client itself at 20 Hz, as a companion computer does: MAVSDK's own
                # resending stops once the heartbeat shows a mode other than Offboard, and PX4
                # 02e73e3b reports the mode that replaces Offboard as External 1
                # (simulated time, as the judges read the log; the client's stream in wall time)
                edges.stream(px4, lambda n=north, e=east: offboard.set_position_ned(
                    PositionNedYaw(n, e, -altitude, 0.0)), CORNER_S)
            if "envelope" in parts:
                edges.fly_envelope(px4, offboard, altitude, *SQUARE[-1])
            if "landing" in parts:
                edges.land_in_mode(px4, offboard)
            if "landing" in parts and "stream" in parts:  # again in the air, holding, for the stream's loss
                action.arm()
                action.takeoff()
                px4.sleep(12)
                lp = px4.cmd("listener", "vehicle_local_position", "-n", 1)
                here = [float(re.search(rf"\b{k}: (-?[\d.]+)", lp).group(1)) for k in ("x", "y")]
                offboard.set_position_ned(PositionNedYaw(here[0], here[1], -altitude, 0.0))
                px4.sleep(1)
                offboard.start()
                edges.stream(px4, lambda: offboard.set_position_ned(
                    PositionNedYaw(here[0], here[1], -altitude, 0.0)), 4.0)
            if "stream" in parts:  # velocity only: the reference moves with the vehicle's estimate
                edges.stream(px4, lambda: offboard.set_velocity_ned(VelocityNedYaw(RUN_OUT_MPS, 0.0, 0.0, 0.0)),
                             RUN_OUT_S)
        finally:
            mavsdk.destroy()  # the stream stops: no more setpoints, no offboard_control_mode
        if "stream" in parts:
            px4.sleep(STREAM_LOSS_T_S + 2)
            _wait_landed(px4, 60)
    return MavsdkBoot(px4.ulog, texts)


def judge_mavsdk_square(log: Log, stream: dict) -> list[str]:
    """In hexagen's mode (Offboard replaced), the estimate reached each corner the client sent."""
    out = []
    st = log.status
    t_on = switches(log, NAV_EXTERNAL1)
    if not t_on.size:
        return ["Offboard never selected hexagen's mode"]
    lp, sp = log.local, stream["trajectory_setpoint"]
    in_mode = sp["timestamp"] > t_on[0]
    if not np.any(in_mode):
        return ["no trajectory_setpoint reached PX4 in hexagen's mode: MAVLink's receiver did not forward them"]
    for north, east in SQUARE[1:]:
        at = in_mode & (np.hypot(sp["position[0]"] - north, sp["position[1]"] - east) < 1e-3)
        if not np.any(at):
            out.append(f"the corner ({north:g}, {east:g}) was never commanded in hexagen's mode")
            continue
        t0, t1 = sp["timestamp"][at][0], sp["timestamp"][at][-1]
        w = (lp["timestamp"] > t0) & (lp["timestamp"] <= t1)
        err = np.hypot(lp["x"][w] - north, lp["y"][w] - east)
        closest = float(err.min()) if err.size else math.nan
        if not closest <= CORNER_TOL_M:
            out.append(f"corner ({north:g}, {east:g}) not reached: closest {closest:.2f} m")
        nav = st["nav_state"][(st["timestamp"] > t0) & (st["timestamp"] < t1)]
        if np.any(nav != NAV_EXTERNAL1):
            out.append(f"left hexagen's mode while flying to ({north:g}, {east:g})")
    return out


@dataclass
class StreamLoss:
    """What followed the client's stop (times from its last offboard_control_mode)."""

    left_after_s: float  # the commander's failsafe took over (nan: never)
    moved_m: float       # furthest from where the last setpoint went stale, until then
    landed: bool

    def line(self) -> str:
        return (f"setpoint stream lost: mode left after {self.left_after_s:.2f} s, carried {self.moved_m:.2f} m on "
                "after the setpoint went stale"
                + ("" if self.landed else ", did not land"))

    def failures(self, loss_timeout_s: float = STREAM_LOSS_T_S) -> list[str]:
        """`judge_stream_loss`'s verdict on these figures."""
        out = []
        limit = loss_timeout_s + FAILSAFE_WITHIN_S
        if not self.left_after_s <= limit:
            out.append(f"the commander's failsafe did not follow within {limit:g} s of the stream's end"
                       f" (after {self.left_after_s:.2f} s)")
        if not self.moved_m <= HOLD_TOL_M:
            out.append(f"did not hold once the setpoint was stale: carried {self.moved_m:.2f} m on "
                       f"(max {HOLD_TOL_M:g})")
        if not self.landed:
            out.append("did not land after the stream stopped")
        return out


def stream_loss(log: Log, stream: dict, setpoint_timeout_s: float = 0.5) -> StreamLoss:
    """The client stopped while its velocity setpoints carried the vehicle north; hexagen's timeout
    makes the last trajectory_setpoint stale `setpoint_timeout_s` after it arrived (PX4Error when
    the log does not show that flight)."""
    lp = log.local
    t = stream["offboard_control_mode"]["timestamp"][-1]
    if log.nav_at(t) != NAV_EXTERNAL1:
        raise PX4Error("the stream did not stop in hexagen's mode")
    sp = stream["trajectory_setpoint"]
    running = (sp["timestamp"] <= t) & np.isnan(sp["position[0]"]) & (sp["velocity[0]"] > 0.5 * RUN_OUT_MPS)
    if not np.any(running):
        raise PX4Error("the client's last setpoints were not the velocity run-out")
    t_stale = sp["timestamp"][running][-1] + setpoint_timeout_s * 1e6
    left = log.left_mode(t)
    t_end = left[0] if left.size else lp["timestamp"][-1]
    at = np.searchsorted(lp["timestamp"], t_stale)
    w = (lp["timestamp"] >= t_stale) & (lp["timestamp"] < t_end)
    if at >= lp["timestamp"].size or not np.any(w):
        raise PX4Error("no position estimate between the setpoint going stale and the commander's failsafe")
    return StreamLoss(
        left_after_s=(left[0] - t) * 1e-6 if left.size else math.nan,
        moved_m=float(np.hypot(lp["x"][w] - lp["x"][at], lp["y"][w] - lp["y"][at]).max()),
        landed=log.landed_after(t))


def judge_stream_loss(log: Log, stream: dict, loss_timeout_s: float = STREAM_LOSS_T_S,
                      setpoint_timeout_s: float = 0.5) -> list[str]:
    """Once the last setpoint is stale hexagen holds: until the commander takes over, the estimate
    stays within HOLD_TOL_M of where it was then (EKF2's velocity estimate wanders by 0.3-0.5 m/s
    about a held point here, so the position is the measure). The commander's failsafe follows
    within `loss_timeout_s` (COM_OF_LOSS_T) + 0.5 s of the last offboard_control_mode; the vehicle
    lands. Measured here (s550-tuned): carried 0.29 m on, mode left 3.03 s after the stream's end;
    with the last setpoint aged on its own clock (never stale) 2.75 m."""
    try:
        return stream_loss(log, stream, setpoint_timeout_s).failures(loss_timeout_s)
    except PX4Error as exc:
        return [str(exc)]


def offboard_stream(path: Path) -> dict:
    """trajectory_setpoint and offboard_control_mode of a ULog (pyulog)."""
    from pyulog import ULog

    u = ULog(str(path))
    return {name: ulog_topic(u, name, path) for name in ("trajectory_setpoint", "offboard_control_mode")}


def failure_paths(tree: Path, generated: Path, airframe, build_log: Path | None = None,
                  speed: float | None = None) -> tuple[str, list[str]]:
    """`hexagen px4 failsafe`: install, build, fly both boots; (summary, failures)."""
    from hexagen.verify.px4.sitl import build, install

    install(generated, tree, test_reference=True)
    build(tree, build_log)
    setup = SIHSetup.for_airframe(airframe, 0.36)
    log = Log.read(fly_failure_paths(tree, setup, speed=speed))
    hover_n = airframe.mass * airframe.gravity
    hover = hover_n / (6 * airframe.thrust_max)
    failures = (judge_arming_refused(log) + judge_handovers(log, hover) + judge_stop_refused(log)
                + judge_position_reset(log) + judge_stale_attitude(log, hover_n) + judge_stale_position(log)
                + judge_position_lost(log))
    from hexagen.verify.px4 import edges

    boot = fly_mavsdk_square(tree, setup, speed=speed)
    mav, stream = Log.read(boot.ulog), offboard_stream(boot.ulog)
    failures += judge_mavsdk_square(mav, stream)
    report = edges.EdgesReport(edges.judge_ground_refused(mav, boot.texts),
                               edges.judge_envelope(mav, airframe, edges.px4_envelope(airframe)),
                               edges.judge_landing(mav))
    failures += report.ground + report.envelope + report.landing
    try:
        lost = stream_loss(mav, stream)
        failures += lost.failures()
        line = lost.line()
    except PX4Error as exc:
        failures.append(str(exc))
        line = f"setpoint stream lost: {exc}"
    return summary(log, hover) + "\n" + line + "\n" + report.lines(), failures
