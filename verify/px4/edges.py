"""The edges of flight in PX4's SIH, flown by a MAVLink client (MAVSDK) in the MAVSDK boot of
`failsafe.fly_mavsdk_square`: what the module does on the ground, with large setpoints, and when it
lands. Each part leaves a console mark ("mark: edge-<name>", `hexa_sitl_relay mark`) that its judge
finds in the ULog, and the client keeps the ground station's text lines (STATUSTEXT) it received.

1. **ground**: armed in Hold on the ground, the client asks for Offboard (hexagen's mode stands in
   for it, HEXA_OFFB 1): the commander must refuse it (the mode reports it cannot run on the ground),
   the vehicle must stay on the ground, upright (tilt <= 5 deg), and the client must be told why.
2. **envelope**: with PX4's MPC_TILTMAX_AIR 25 and MPC_XY_VEL_MAX 3, in hexagen's mode: the issue's
   10 m horizontal step, 5 m climb, 3 m descent and 15 m/s velocity setpoint, each judged as in the
   project's plant (verify/flight/envelope.py) on the estimate the law flies (EKF2's, NED to ENU)
   and the ground-truth tilt, and the mode never left.
3. **landing**: a descending velocity setpoint in the mode until the land detector has landed the
   vehicle and the commander has disarmed it: it must end disarmed, upright, and the integrators
   must hold from the first ground contact (maybe_landed) on.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import numpy as np

from hexagen.verify.flight import envelope as E
from hexagen.verify.px4.sitl import NAV_EXTERNAL1

ENVELOPE_PARAMS = {"MPC_TILTMAX_AIR": 25.0, "MPC_XY_VEL_MAX": 3.0}
"""The issue's case: a user who sets MPC_XY_VEL_MAX 3 expects 3 m/s."""
GROUND_S = 4.0
"""s armed on the ground after the refused request (PX4 disarms an armed vehicle that does not take
off after COM_DISARM_PRFLT, 10 s)."""
GROUND_TILT_MAX_DEG = 5.0
GROUND_LIFT_MAX_M = 0.2
"""m: how far the ground-truth position may rise above where it sat (no lift-off)."""
LAND_SPEED_MPS = 0.7
"""m/s down: PX4's MPC_LAND_SPEED default."""
LAND_TIMEOUT_S = 40.0
UPRIGHT_MAX_DEG = 5.0
INTEGRAL_HOLD_TOL = 1e-6
REFUSAL_TEXT = "on the ground"
"""What the module's STATUSTEXT says when asked to engage on the ground."""
STREAM_S = 0.05
"""s of wall time between the client's setpoints (20 Hz, as a companion computer streams)."""
SEGMENT_S = {"10 m step": 10.0, "5 m climb": 8.0, "3 m descent": 8.0, "15 m/s velocity": 10.0}
"""s of simulated time each manoeuvre is given (its setpoint held from its mark on)."""
SETTLE_S = 5.0
"""s of simulated time the hold is flown before the first manoeuvre: the square's last leg ends about
3 s before the step would start, and two SIH boots then began the step with EKF2's estimate still
moving 0.3 m/s along it (ground truth 0.1 m/s), which the law carried into the step's peak speed
(3.22 and 3.24 m/s on ground truth against the 3.3 allowed)."""


def mark(px4, name: str) -> None:
    """A console line "mark: edge-NAME" in the ULog (spaces as underscores: the shell splits words)."""
    px4.cmd("hexa_sitl_relay", "mark", f"edge-{_word(name)}")


def _word(name: str) -> str:
    return name.replace(" ", "_").replace("/", "")


def _mark(log, name: str) -> int:
    return log.mark(f"mark: edge-{_word(name)}")


def stream(px4, send, seconds: float) -> None:
    """Send `send()` every STREAM_S of wall time for `seconds` of simulated time."""
    end = px4.clock() + seconds
    while px4.clock() < end:
        send()
        time.sleep(STREAM_S)


def ground_refusal(px4, action, offboard, altitude: float) -> None:
    """Part 1: armed in Hold on the ground, Offboard requested (the judge reads the outcome from the log
    and the client's text lines: MAVSDK 4.1's start() does not raise for a mode PX4 then refuses)."""
    from mavsdk.plugins.offboard import OffboardError, PositionNedYaw

    mark(px4, "ground")
    action.arm()
    px4.sleep(1)
    offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -altitude, 0.0))
    with contextlib.suppress(OffboardError):  # a refusal MAVSDK does report: the log is the measure
        offboard.start()
    stream(px4, lambda: offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -altitude, 0.0)), GROUND_S)
    mark(px4, "ground-end")


def fly_envelope(px4, offboard, altitude: float, north: float = 0.0, east: float = 0.0) -> None:
    """Part 2, from a hold at (north, east, altitude) in hexagen's mode: each manoeuvre from where the
    last one ended, position setpoints (NED) or, for the velocity setpoint, velocity alone."""
    from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw

    def hold(n, e, alt):
        return lambda: offboard.set_position_ned(PositionNedYaw(n, e, -alt, 0.0))

    stream(px4, hold(north, east, altitude), SETTLE_S)  # from a hover, as in the plant
    mark(px4, "envelope-10 m step")  # east: ENU x, as the plant's manoeuvre
    stream(px4, hold(north, east + 10.0, altitude), SEGMENT_S["10 m step"])
    east += 10.0
    mark(px4, "envelope-5 m climb")
    stream(px4, hold(north, east, altitude + 5.0), SEGMENT_S["5 m climb"])
    altitude += 5.0
    mark(px4, "envelope-3 m descent")
    stream(px4, hold(north, east, altitude - 3.0), SEGMENT_S["3 m descent"])
    altitude -= 3.0
    mark(px4, "envelope-15 m/s velocity")
    stream(px4, lambda: offboard.set_velocity_ned(VelocityNedYaw(0.0, 15.0, 0.0, 0.0)), 4.0)
    stream(px4, lambda: offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)),
           SEGMENT_S["15 m/s velocity"] - 4.0)
    mark(px4, "envelope-end")


def land_in_mode(px4, offboard) -> None:
    """Part 3: a descending velocity setpoint in hexagen's mode until the commander disarms."""
    import re

    from mavsdk.plugins.offboard import VelocityNedYaw

    mark(px4, "land")
    end = px4.clock() + LAND_TIMEOUT_S
    while px4.clock() < end:
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, LAND_SPEED_MPS, 0.0))
        time.sleep(STREAM_S)
        if re.search(r"arming_state: 1\b", px4.cmd("listener", "vehicle_status", "-n", 1)):
            break
    mark(px4, "land-end")


# ----------------------------------------------------------------- judges


def _in(d: dict, t0: int, t1: int) -> np.ndarray:
    return (d["timestamp"] >= t0) & (d["timestamp"] <= t1)


LANDED_EVENT = "hexa_robust_control_landed"


def judge_ground_refused(log, texts: list[str]) -> list[str]:
    """Part 1's verdict: never engaged on the ground (the commander kept its mode), on the ground and
    upright, the client told why (STATUSTEXT to MAVSDK, the PX4 event to the ground-station link).
    Whether MAVSDK's start() raised is not the measure: MAVSDK 4.1 reports success once the command
    is acknowledged, and PX4 acknowledges the mode command it then does not carry out ("Switching to
    Offboard is currently not available")."""
    t0, t1 = _mark(log, "ground"), _mark(log, "ground-end")
    out = []
    st = log.status
    w = _in(st, t0, t1)
    if np.any(st["nav_state"][w] == NAV_EXTERNAL1):
        out.append("hexagen's mode engaged on the ground")
    if not np.any(st["arming_state"][w] == 2):
        out.append("the vehicle was never armed on the ground: the refusal was not tested")
    tilt = log.tilt_max(t0, t1)
    if not tilt <= GROUND_TILT_MAX_DEG:
        out.append(f"tilt {tilt:.1f} deg on the ground (max {GROUND_TILT_MAX_DEG:g})")
    gt = log.local_gt
    wg = _in(gt, t0, t1)
    if np.any(wg):
        rise = float(np.max(gt["z"][wg][0] - gt["z"][wg]))  # NED: up is -z
        if not rise <= GROUND_LIFT_MAX_M:
            out.append(f"lifted {rise:.2f} m off the ground (max {GROUND_LIFT_MAX_M:g})")
    else:
        out.append("no ground-truth position on the ground")
    if not any(REFUSAL_TEXT in t for t in texts):
        out.append(f"the client was not told why (no STATUSTEXT with {REFUSAL_TEXT!r}; got {texts[-5:]})")
    if not log.marks("refused: on the ground"):
        out.append("the module did not say why on its console")
    from hexagen.verify.px4.failsafe import told

    out += told(log, LANDED_EVENT, t0, (t1 - t0) * 1e-6, "refused on the ground")
    return out


def envelope_flights(log, af) -> dict[str, E.EnvelopeFlight]:
    """Each manoeuvre of part 2 as the plant's judge sees a flight, over its window from its mark to the
    next: the position and the velocity on the estimate (EKF2's NED as ENU: what the law flies and
    what PX4's own MPC_* limits act on), the tilt on the ground truth. EKF2's velocity differs from
    the truth by up to 0.2 m/s in these manoeuvres, either way (three SIH boots: the 5 m climb's
    cruise 2.49-2.51 m/s on the estimate, 2.37-2.57 on the truth), an error of PX4's estimator that
    its own cascade flies with too; judged on the truth, it, not the law, decided the speed criteria
    (docs/px4.md, "The flight envelope in SIH"). A step's target is the
    client's setpoint (the last trajectory_setpoint of the window, as ENU), not where it started plus
    the step (the vehicle starts a few centimetres off the last setpoint)."""
    names = [m.name for m in E.MANOEUVRES]
    starts = [_mark(log, f"envelope-{n}") for n in names] + [_mark(log, "envelope-end")]
    lp = log.local
    out = {}
    for m, t0, t1 in zip(E.MANOEUVRES, starts[:-1], starts[1:], strict=True):
        w = _in(lp, t0, t1)
        pos = np.column_stack([lp["y"][w], lp["x"][w], -lp["z"][w]])
        vel = np.column_stack([lp["vy"][w], lp["vx"][w], -lp["vz"][w]])
        tilt = log.tilt(t0, t1)
        st = log.status
        left = np.sum(st["nav_state"][_in(st, t0, t1)] != NAV_EXTERNAL1)
        target = None
        sp = log.setpoints
        ws = _in(sp, t0, t1)
        if m.kind == "position" and np.any(ws):
            k = np.flatnonzero(ws)[-1]
            target = np.array([sp["position[1]"][k], sp["position[0]"][k], -sp["position[2]"][k]])
        out[m.name] = E.EnvelopeFlight(m, None, (lp["timestamp"][w] - t0) * 1e-6, pos, vel, tilt,
                                       np.full(max(int(left), 1), -1 if left else 0), True, target,
                                       estimate_error(log, t0, t1))
    return out


def estimate_error(log, t0: int, t1: int) -> dict[str, float]:
    """m/s: the largest difference between EKF2's speed and the ground truth's over [t0, t1], horizontally
    (of the speed, |v_xy|) and vertically: the allowance of the speed criteria on the estimate
    (`E.criteria`). In these manoeuvres it is 0.2-0.3 m/s on either axis (three SIH boots of a00fd31's
    module, docs/envelope.md), as large as the criteria's 10 % margins on PX4's 1.5 m/s descent limit: judged
    without it, the estimator's error of that boot and not the law decided the speed criteria (CI
    failed at a00fd31 on a 3 m descent's cruise of 1.14 m/s on the estimate against 1.20 needed; the
    truth descended at 1.41-1.45 m/s in the boots measured)."""
    lp, gt = log.local, log.local_gt
    w = _in(lp, t0, t1)
    if gt is None or not np.any(w) or not np.any(_in(gt, t0, t1)):
        return {"xy": 0.0, "z": 0.0}
    t = lp["timestamp"][w]
    g = {k: np.interp(t, gt["timestamp"], gt[k]) for k in ("vx", "vy", "vz")}
    xy = np.hypot(lp["vx"][w], lp["vy"][w]) - np.hypot(g["vx"], g["vy"])
    return {"xy": float(np.abs(xy).max()), "z": float(np.abs(lp["vz"][w] - g["vz"]).max())}


def _velocity_period(log) -> float:
    """s between the estimate's velocity samples the speed criteria average over."""
    return float(np.median(np.diff(log.local["timestamp"]))) * 1e-6


ESTIMATE_ERROR_MAX_MPS = 0.45
"""m/s: the largest allowance the speed criteria take from EKF2's error (`estimate_error`) before the
manoeuvre counts as not judged: 0.17-0.32 m/s in the boots measured (docs/envelope.md), and past
0.45 m/s (30 % of the 1.5 m/s descent limit) the allowance would let a shaper that ignores the limit
pass."""


def judge_envelope(log, af, env: dict, flights: dict | None = None) -> list[str]:
    """Part 2's verdict: each manoeuvre within the envelope as in the plant (the mode never left:
    the plant's error path is the commander's failsafe here), its speeds allowed the estimate's
    error, which must itself stay below ESTIMATE_ERROR_MAX_MPS. `flights`: `envelope_flights(log, af)`,
    where the caller has them."""
    out = []
    h = _velocity_period(log)
    for name, f in (envelope_flights(log, af) if flights is None else flights).items():
        worst = max(f.allowance.values())
        if not worst <= ESTIMATE_ERROR_MAX_MPS:
            out.append(f"{name}: EKF2's speed {worst:.2f} m/s off the truth (max {ESTIMATE_ERROR_MAX_MPS:g}): "
                       "the speeds cannot be judged on it")
        for c in E.criteria(f, env, h, af):
            if not c.passed:
                out.append(f"{name}: {c.line()}")
    return out


def px4_envelope(af) -> dict:
    """The envelope of ENVELOPE_PARAMS over the airframe's (as the module reads PX4's parameters)."""
    return E.px4_envelope(af, tilt_deg=ENVELOPE_PARAMS["MPC_TILTMAX_AIR"], speed_xy=ENVELOPE_PARAMS["MPC_XY_VEL_MAX"])


def judge_landing(log) -> list[str]:
    """Part 3's verdict: disarmed in the end (by the land detector, in the mode), upright, the
    z and psi integrators held and the tilt loops' action zero from the first ground contact on."""
    t0, t1 = _mark(log, "land"), _mark(log, "land-end")
    out = []
    st = log.status
    w = _in(st, t0, t1 + 1e6)
    if not np.any(st["arming_state"][w] == 1):
        out.append(f"not disarmed within {LAND_TIMEOUT_S:g} s of the descent's start")
        return out
    t_dis = st["timestamp"][w][np.argmax(st["arming_state"][w] == 1)]
    before = _in(st, t0, t_dis - 1)
    if np.any(st["nav_state"][before] != NAV_EXTERNAL1):
        out.append("left hexagen's mode before touching down: the landing was not the mode's")
    tilt = log.tilt_max(t_dis - 1e6, t_dis + 1e6)
    if not tilt <= UPRIGHT_MAX_DEG:
        out.append(f"tilt {tilt:.1f} deg at touchdown (max {UPRIGHT_MAX_DEG:g})")
    ld = log.land
    wl = _in(ld, t0, t_dis)
    contact = ld["timestamp"][wl][(ld["maybe_landed"][wl] > 0) | (ld["landed"][wl] > 0)]
    if not contact.size:
        out.append("the land detector never saw ground contact before the disarm")
        return out
    h = log.hexa
    wh = _in(h, contact[0] + 20_000, t_dis) & (h["engaged"] > 0)  # from the step after contact
    acts = np.column_stack([h[f"integral_action[{i}]"][wh] for i in range(4)]) if np.any(wh) else np.zeros((0, 4))
    held, released = acts[:, :2], acts[:, 2:]  # z, psi held; x-theta, y-phi released (their action would lean it)
    if acts.shape[0] > 1 and not np.all(np.abs(held - held[0]) <= INTEGRAL_HOLD_TOL):
        out.append(f"the z or psi integrator moved after ground contact (by up to {np.abs(held - held[0]).max():.3g})")
    if acts.shape[0] and not np.all(np.abs(released) <= INTEGRAL_HOLD_TOL):
        out.append(f"the tilt loops' integral action not released on the ground (up to {np.abs(released).max():.3g})")
    return out


@dataclass
class EdgesReport:
    ground: list[str]
    envelope: list[str]
    landing: list[str]

    def lines(self) -> str:
        def verdict(fails):
            return "pass" if not fails else "FAIL: " + "; ".join(fails)
        return (f"engaged on the ground: {verdict(self.ground)}\nenvelope (MPC_TILTMAX_AIR "
                f"{ENVELOPE_PARAMS['MPC_TILTMAX_AIR']:g}, MPC_XY_VEL_MAX {ENVELOPE_PARAMS['MPC_XY_VEL_MAX']:g}): "
                f"{verdict(self.envelope)}\nlanding in the mode: {verdict(self.landing)}")


def envelope_table(log, af) -> str:
    """Part 2 as a table (docs/px4.md): the figures of each manoeuvre."""
    env = px4_envelope(af)
    h = _velocity_period(log)
    rows = ["| manoeuvre | max tilt (deg) | max speed xy / up / down (m/s) | cruise (m/s) / needed | overshoot "
            "| estimate's error xy / z (m/s) |",
            "|---|---|---|---|---|---|"]
    for name, f in envelope_flights(log, af).items():
        cs = {c.name.split(" (")[0]: c for c in E.criteria(f, env, h, af)}
        over = cs.get("overshoot")
        rows.append(f"| {name} | {cs['tilt'].value:.1f} | {cs['horizontal speed'].value:.2f} / "
                    f"{cs['climb rate'].value:.2f} / {cs['descent rate'].value:.2f} | {cs['cruise'].value:.2f} / "
                    f"{cs['cruise'].limit:.2f} | {'-' if over is None else f'{100 * over.value:.0f} %'} | "
                    f"{f.allowance['xy']:.2f} / {f.allowance['z']:.2f} |")
    return "\n".join(rows)



SPEED_OF = {"xy": "horizontal speed", "up": "climb rate", "down": "descent rate"}
"""The speed criterion on a manoeuvre's binding axis (the envelope record's `speed_mps`)."""


def envelope_record(ulog, af) -> dict:
    """One boot's envelope figures (`hexagen px4 envelope --ulog U --write JSON`; docs/envelope.md's SIH
    table): per manoeuvre its tilt, its largest speed on its binding axis, its cruise and the cruise
    needed (the estimate's allowance taken off), the estimate's error; and why the boot fails
    (`judge_envelope`; empty: it passes)."""
    from pathlib import Path

    from hexagen.verify.px4.failsafe import Log

    log = Log.read(Path(ulog))
    env = px4_envelope(af)
    h = _velocity_period(log)
    flights = envelope_flights(log, af)
    out = {"ulog": Path(ulog).name, "why": judge_envelope(log, af, env, flights), "manoeuvres": {}}
    for name, f in flights.items():
        cs = {c.name.split(" (")[0]: c for c in E.criteria(f, env, h, af)}
        out["manoeuvres"][name] = {
            "binding": f.manoeuvre.binding, "tilt_deg": cs["tilt"].value,
            "speed_mps": cs[SPEED_OF[f.manoeuvre.binding]].value, "cruise_mps": cs["cruise"].value,
            "cruise_needed_mps": cs["cruise"].limit, "error_xy_mps": f.allowance["xy"], "error_z_mps": f.allowance["z"]}
    return out


def judge_envelope_record(rec: dict) -> list[str]:
    """A record's verdict: the boot's own (`why`, judged on the whole ULog when it was recorded) and, from
    its figures, each manoeuvre's cruise at least the cruise needed and the estimate's error at most
    ESTIMATE_ERROR_MAX_MPS."""
    out = [f"{rec['ulog']}: {w}" for w in rec["why"]]
    for name, m in rec["manoeuvres"].items():
        if not m["cruise_mps"] >= m["cruise_needed_mps"]:
            out.append(f"{rec['ulog']}: {name}: cruise {m['cruise_mps']:.2f} m/s < {m['cruise_needed_mps']:.2f}")
        if not max(m["error_xy_mps"], m["error_z_mps"]) <= ESTIMATE_ERROR_MAX_MPS:
            out.append(f"{rec['ulog']}: {name}: the estimate's error past {ESTIMATE_ERROR_MAX_MPS:g} m/s")
    return out


def format_envelope_records(records, af) -> str:
    """docs/envelope.md's SIH table: per manoeuvre each figure's range over the boots' records."""
    env = px4_envelope(af)
    allowed = " / ".join(f"{env[k] * (1 + E.SPEED_MARGIN):.3g}" for k in ("speed_xy_mps", "speed_up_mps",
                                                                         "speed_down_mps"))
    lines = [f"| manoeuvre | max tilt (deg) | max speed (m/s), allowed {allowed} + error | cruise (m/s) / needed "
             "| estimate's error xy / z (m/s) |", "|---|---|---|---|---|"]

    def span(name, key, fmt=".2f"):
        v = [r["manoeuvres"][name][key] for r in records]
        return f"{min(v):{fmt}}-{max(v):{fmt}}"

    for m in E.MANOEUVRES:
        n = m.name
        lines.append(f"| {n} | {span(n, 'tilt_deg', '.1f')} | {span(n, 'speed_mps')} | {span(n, 'cruise_mps')} / "
                     f"{span(n, 'cruise_needed_mps')} | {span(n, 'error_xy_mps')} / {span(n, 'error_z_mps')} |")
    return "\n".join(lines)
