"""A rotor lost in flight in PX4's SIH, flown by hexagen's mode and by PX4's stock cascade in the same
boot, and judged from the ULog (issue 26 item 6). Both SIH boots that lose rotors use it: the direct
route's (verify/px4/direct.py) and the allocator route's failure boot (verify/px4/failsafe.py).

Each loss (`Loss`: who flies, PX4's Motor n, on a hover or on the paper's circle) starts in the air on
six rotors: the test reference (hexa_sitl_reference) at ROTOR_ALTITUDE_M, flown by hexagen's mode
(External 1) or by PX4's stock cascade (Offboard); PX4's failure injection (`failure motor off`,
SYS_FAILURE_EN) stops the motor; ROTOR_HOLD_S on five rotors; then a landing until the land detector
disarms (hexagen: a sink-rate setpoint in its mode, edges.py's rate; the stock: PX4's Land); the motor
is put back and the next loss takes off again (`fly`). A loss on the circle lets the circle run
CIRCLE_LEAD_S before the rotor stops.

What is measured, on ground truth, over the hold: how far the loss pushed the vehicle off its
reference, the largest horizontal distance between its offset from the reference and that offset when
the rotor stopped (the reference is the trajectory_setpoint, in EKF2's frame: its bias cancels in the
difference; in a hover this is the distance from where the rotor stopped); the largest tilt over the
hold and the landing; the heading's turn. In SIH there is no ESC telemetry, so PX4 learns of the loss
only from the injection's stop mask: its allocator stops the motor but keeps mixing for six
(CA_FAILURE_MODE removes a motor only on a telemetry failure report); hexagen's module flies its
five-rotor mixer in both routes (the allocator route takes the motors from the allocator).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

FLOWN_EVENT = "hexa_robust_control_rotor_flown"
ROTOR_ALTITUDE_M = 10.0
"""m: the losses' height, issue 26's trial's (where PX4's stock Hold lost a rotor)."""
ROTOR_CLIMB_S = 8.0
ROTOR_SETTLE_S = 4.0
ROTOR_HOLD_S = 10.0
"""s: the climb to ROTOR_ALTITUDE_M on the reference (from the land detector's takeoff), the hold in
the loss's mode after it, and the flight on five rotors before the landing."""
CIRCLE_LEAD_S = 6.0
"""s on the circle (r 4 m, 0.09 rad/s, the paper's) before the rotor stops, after the settling hold."""
CIRCLE = (4.0, 0.09)
ROTOR_DEVIATION_MAX = 1.4
"""m: how far off its reference hexagen may be pushed over the hold when the boot flies no stock loss
on that path: PX4's stock cascade in issue 26's trial (1.4 m and 0.9 m, two boots, SIH's Hexa-X).
With the stock's losses on the path in the boot, hexagen may be pushed no farther than the least of
them."""
ROTOR_TILT_MAX_DEG = 30.0
"""deg: issue 26's tilt bound, over the hold and the landing."""
FLOWN_WITHIN_S = 0.5
"""s from the stop to the ground station's event and to the five-rotor mixer logged running."""
LAND_WITHIN_S = 60.0
LAND_SPEED_MPS = 0.7
"""m/s: the landing's sink rate (verify/px4/edges.py's, NED down)."""
TAKEOFF_WITHIN_S = 30.0
"""s a loss waits for the land detector's takeoff in Offboard before its climb starts."""
UNREPORTED_FACTOR = 1.5
"""A loss with PX4's failure report withheld (a vehicle without ESC telemetry, HEXA_SIM_NO_ESC) may
push hexagen this many times as far as the stock's reported loss (issue 26 item 6)."""
NO_ESC_PARAM = "HEXA_SIM_NO_ESC"
"""The module's SITL-only parameter that withholds PX4's failure reports from it (module_sitl.yaml)."""


@dataclass(frozen=True)
class Loss:
    who: str  # "hexagen" (its mode, External 1) or "stock" (PX4's cascade, Offboard)
    motor: int  # PX4's Motor n (CA_ROTOR n - 1)
    path: str = "hover"  # or "circle"
    reported: bool = True  # False: PX4's failure report withheld from hexagen's module (its detector finds it)

    def __post_init__(self):
        if self.who not in ("hexagen", "stock") or self.path not in ("hover", "circle") or self.motor < 1 or (
                self.who == "stock" and not self.reported):
            raise ValueError(f"not a rotor loss: {self}")

    @property
    def name(self) -> str:
        return f"{self.who}-{self.motor}-{self.path}" + ("" if self.reported else "-unreported")


def mark_off(loss: Loss) -> str:
    return f"mark: rotor-off-{loss.name}"


def mark_land(loss: Loss) -> str:
    return f"mark: rotor-land-{loss.name}"


def _flying(px4) -> bool:
    return bool(re.search(r"\blanded: (False|0)\b", px4.cmd("listener", "vehicle_land_detected", "-n", 1)))


def fly(px4, losses, airborne: bool = True) -> None:
    """On the running SIH session, each of `losses` in turn as the module docstring says; the first
    starts from the air (`airborne`: in Hold after a flight), each other from the ground. Each climbs
    to ROTOR_ALTITUDE_M in Offboard on the reference (PX4's stock cascade; from the ground: armed in
    Hold, then Offboard, which takes off: PX4's Takeoff mode after a landing in these boots ramps up
    again and again without leaving the ground, the land detector still landed at each ramp's end),
    then hexagen's losses switch to its mode; ROTOR_SETTLE_S later, on the circle CIRCLE_LEAD_S
    after the circle's start, the rotor stops."""
    from hexagen.verify.px4.failsafe import _wait_status  # (failsafe imports this module)

    px4.cmd("param", "set", "CA_FAILURE_MODE", 1)
    radius, rate = CIRCLE
    for k, loss in enumerate(losses):
        px4.cmd("param", "set", "SYS_FAILURE_EN", 1)
        px4.cmd("hexa_sitl_reference", "stop")
        px4.cmd("hexa_sitl_reference", "start", 10000, radius, rate, ROTOR_ALTITUDE_M)
        px4.sleep(1)
        if k > 0 or not airborne:
            px4.cmd("commander", "mode", "auto:loiter")
            px4.sleep(1)
            px4.cmd("commander", "arm")
            px4.sleep(1)
        px4.cmd("commander", "mode", "offboard")
        t = px4.clock()
        while px4.clock() - t < TAKEOFF_WITHIN_S and not _flying(px4):
            px4.sleep(1)
        px4.sleep(ROTOR_CLIMB_S)
        if loss.who == "hexagen":
            px4.cmd("commander", "mode", "ext1")
        if loss.path == "circle":
            # the circle from where the vehicle holds (the reference restarted, its hover skipped)
            px4.sleep(ROTOR_SETTLE_S)
            px4.cmd("hexa_sitl_reference", "stop")
            px4.cmd("hexa_sitl_reference", "start", 0, radius, rate, ROTOR_ALTITUDE_M)
            px4.sleep(CIRCLE_LEAD_S)
        else:
            px4.sleep(ROTOR_SETTLE_S)
        if not loss.reported:  # a vehicle without ESC telemetry: the module learns nothing from PX4
            px4.cmd("param", "set", NO_ESC_PARAM, 1)
            px4.sleep(1)
        px4.cmd("hexa_sitl_relay", "mark", mark_off(loss).removeprefix("mark: "))
        px4.cmd("failure", "motor", "off", "-i", loss.motor)
        px4.sleep(ROTOR_HOLD_S)
        px4.cmd("hexa_sitl_relay", "mark", mark_land(loss).removeprefix("mark: "))
        if loss.who == "hexagen":
            # a sink rate where the vehicle is, as a landing setpoint in the mode (the land detector
            # looks for a descent that the ground stops)
            px4.cmd("hexa_sitl_reference", "stop")
            px4.cmd("hexa_sitl_reference", "start", 10000, radius, rate, "nan", "nan", "nan", LAND_SPEED_MPS)
        else:
            px4.cmd("commander", "land")
        _wait_status(px4, r"arming_state: 1\b", LAND_WITHIN_S)  # disarmed by the land detector
        px4.cmd("failure", "motor", "ok", "-i", loss.motor)
        if not loss.reported:
            px4.cmd("param", "set", NO_ESC_PARAM, 0)
        px4.cmd("hexa_sitl_reference", "stop")
        px4.cmd("param", "set", "SYS_FAILURE_EN", 0)
        px4.sleep(2)


def windows(log, loss: Loss) -> tuple[int, int, int]:
    """(the rotor's stop, the hold's end (the landing's start), touchdown: the land detector's first
    landed sample after it, or LAND_WITHIN_S after the start) in us, from a failsafe.Log."""
    t_off, t_land = log.mark(mark_off(loss)), log.mark(mark_land(loss))
    ld = log.land
    down = ld["timestamp"][(ld["timestamp"] > t_land) & (ld["landed"] > 0)]
    return t_off, t_land, int(down[0]) if down.size else int(t_land + LAND_WITHIN_S * 1e6)


def pushed_off(log, t0: int, t1: int) -> float:
    """Largest horizontal distance (m) over [t0, t1] between the vehicle's ground-truth offset from its
    reference (trajectory_setpoint, held between samples) and that offset at t0; with no setpoints
    (or a held one) the distance from where it was at t0."""
    gt = log.local_gt
    w = (gt["timestamp"] >= t0) & (gt["timestamp"] <= t1)
    if not w.any():
        return math.nan
    t, x, y = gt["timestamp"][w], gt["x"][w], gt["y"][w]
    sp = log.setpoints
    if sp is not None:
        held = np.isfinite(sp["position[0]"]) & np.isfinite(sp["position[1]"])
        ts = sp["timestamp"][held]
        if ts.size:
            k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 1)
            x, y = x - sp["position[0]"][held][k], y - sp["position[1]"][held][k]
    return float(np.max(np.hypot(x - x[0], y - y[0])))


def figures(log, loss: Loss) -> tuple[float, float, float]:
    """(how far off its reference the loss pushed the vehicle over the hold, m; largest tilt over the
    hold and the landing, deg; the heading's largest turn over the hold, deg), from ground truth."""
    t_off, t_land, t_down = windows(log, loss)
    far = pushed_off(log, t_off, t_land)
    a = log.attitude_gt
    wa = (a["timestamp"] >= t_off) & (a["timestamp"] <= t_land)
    q0, q1, q2, q3 = (a[f"q[{i}]"][wa] for i in range(4))
    yaw = np.unwrap(np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 ** 2 + q3 ** 2)))
    turn = float(np.degrees(np.max(np.abs(yaw - yaw[0])))) if yaw.size else math.nan
    return far, log.tilt_max(t_off, t_down), turn


def judge_flown(log, loss: Loss, stock_far: float | None = None, figs: tuple | None = None) -> list[str]:
    """From the rotor's stop (hexagen's loss): the ground station told (FLOWN_EVENT naming the motor)
    and the five-rotor mixer logged running (hexa_control_status.lost_channel), each within
    FLOWN_WITHIN_S; the mode kept (External 1, no hand-back) until the vehicle is down; pushed off its
    reference over the hold no farther than the stock cascade's losses on the same path in the boot
    (`stock_far`, m; ROTOR_DEVIATION_MAX without one); below ROTOR_TILT_MAX_DEG over the hold and the
    landing; down within LAND_WITHIN_S of the landing's start. A loss with the report withheld: found by
    the module's own detector (hexa_control_status.rotors_detected naming the motor) within
    FLOWN_WITHIN_S, and pushed off no farther than UNREPORTED_FACTOR times the stock's. `figs`: the
    loss's `figures`, where the caller has them already."""
    from hexagen.verify.px4.failsafe import NAV_EXTERNAL1

    t_off, t_land, t_down = windows(log, loss)
    if log.nav_at(t_off) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when the rotor stopped"]
    out = []
    within = FLOWN_WITHIN_S * 1e6
    told = [e for e in log.events or [] if e["name"] == FLOWN_EVENT
            and t_off - 1000 <= 1000 * e["time_boot_ms"] <= t_off + within]
    if not told:
        out.append(f"the ground station got no {FLOWN_EVENT} within {FLOWN_WITHIN_S:g} s of the lost rotor")
    elif bytes.fromhex(told[0]["arguments"])[:1] != bytes([loss.motor]):
        out.append(f"the rotor-flown event did not name Motor {loss.motor}")
    st = log.status
    w = (st["timestamp"] >= t_off) & (st["timestamp"] < t_down)
    if np.any(st["nav_state"][w] != NAV_EXTERNAL1):
        out.append("left hexagen's mode after the lost rotor (a hand-back to PX4's controllers)")
    hs = log.hexa
    run = hs["timestamp"][(hs["timestamp"] >= t_off) & (hs["lost_channel"] == loss.motor)]
    if not run.size or run[0] - t_off > within:
        out.append(f"the five-rotor mixer of channel {loss.motor} did not run within {FLOWN_WITHIN_S:g} s "
                   "(hexa_control_status)")
    if not loss.reported:
        bit = 1 << (loss.motor - 1)
        found = hs["timestamp"][(hs["timestamp"] >= t_off) & ((hs["rotors_detected"].astype(int) & bit) != 0)]
        if not found.size or found[0] - t_off > within:
            out.append(f"the module's loss detector did not find Motor {loss.motor} within {FLOWN_WITHIN_S:g} s "
                       "(hexa_control_status.rotors_detected)")
    far, tilt, _ = figures(log, loss) if figs is None else figs
    limit, whose = (ROTOR_DEVIATION_MAX, "issue 26's stock") if stock_far is None else (stock_far, "this boot's stock")
    if not loss.reported:
        limit, whose = UNREPORTED_FACTOR * limit, f"{UNREPORTED_FACTOR:g} x {whose}, the report withheld"
    if not far <= limit:
        out.append(f"pushed {far:.2f} m off its reference over the hold (max {limit:.2f} m, {whose})")
    if not tilt <= ROTOR_TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg on five rotors (max {ROTOR_TILT_MAX_DEG:g})")
    if t_down >= t_land + LAND_WITHIN_S * 1e6:
        out.append(f"not down within {LAND_WITHIN_S:g} s of the landing's start")
    return out


def judge(log, losses, got: dict | None = None) -> tuple[list[str], list[str]]:
    """Every loss of `losses` judged: hexagen's by judge_flown against the least the stock's losses on
    the same path were pushed off (issue 26: hexagen's deviation no more than the stock's), the
    stock's on landing; and a line of figures per loss: (why not, figures). `got`: each loss's
    `figures`, where the caller has them already."""
    got = {loss: figures(log, loss) for loss in losses} if got is None else got
    why = []
    for loss in losses:
        if loss.who == "hexagen":
            stock = [f[0] for s, f in got.items() if s.who == "stock" and s.path == loss.path]
            why += [f"Motor {loss.motor} ({loss.path}{'' if loss.reported else ', unreported'}): {w}"
                    for w in judge_flown(log, loss, min(stock, default=None), got[loss])]
        else:
            _, t_land, t_down = windows(log, loss)
            if t_down >= t_land + LAND_WITHIN_S * 1e6:
                why.append(f"the stock cascade did not land after losing Motor {loss.motor} ({loss.path})")
    lines = [f"{loss.who:<8} Motor {loss.motor} {loss.path:<6}{'' if loss.reported else ' (report withheld)'}"
             f": pushed {far:.2f} m off its reference, tilt "
             f"{tilt:.1f} deg, heading turned {turn:.0f} deg over the hold" for loss, (far, tilt, turn) in got.items()]
    return why, lines


_MARK_RE = re.compile(r"mark: rotor-off-(hexagen|stock)-(\d+)-(hover|circle)(-unreported)?\b")


def losses_in(log) -> list[Loss]:
    """The losses a boot's ULog holds, in flying order (its rotor-off marks)."""
    return [Loss(m.group(1), int(m.group(2)), m.group(3), m.group(4) is None) for _, text in log.messages
            if (m := _MARK_RE.search(text))]


def record(ulog) -> dict:
    """One boot's record (`hexagen px4 rotors --ulog U --write JSON`): the route hexagen flew, each loss's
    figures, and why the boot fails (`judge`; empty: it passes)."""
    from pathlib import Path

    from hexagen.verify.px4.failsafe import Log

    log = Log.read(Path(ulog))
    losses = losses_in(log)
    got = {loss: figures(log, loss) for loss in losses}
    why, _ = judge(log, losses, got)
    direct = bool(log.hexa["output_mode"].size and np.any(log.hexa["output_mode"] == 1))
    return {"ulog": Path(ulog).name, "route": "direct" if direct else "allocator", "why": why,
            "losses": [{"who": s.who, "motor": s.motor, "path": s.path, **({} if s.reported else {"reported": False}),
                        **dict(zip(("pushed_m", "tilt_deg", "turn_deg"), got[s], strict=True))}
                       for s in losses]}


def judge_record(rec: dict) -> list[str]:
    """A record's verdict: the boot's own (`why`, which has the event, mixer and mode rules the ULog
    alone can judge) and, from its figures, each hexagen loss pushed no farther than the least of the
    stock's on its path and below ROTOR_TILT_MAX_DEG."""
    out = [f"{rec['ulog']}: {w}" for w in rec["why"]]
    for h in (x for x in rec["losses"] if x["who"] == "hexagen"):
        stock = [x["pushed_m"] for x in rec["losses"] if x["who"] == "stock" and x["path"] == h["path"]]
        limit = min(stock, default=ROTOR_DEVIATION_MAX) * (1.0 if h.get("reported", True) else UNREPORTED_FACTOR)
        if not h["pushed_m"] <= limit:
            out.append(f"{rec['ulog']}: Motor {h['motor']} ({h['path']}) pushed {h['pushed_m']:.2f} m > {limit:.2f} m")
        if not h["tilt_deg"] <= ROTOR_TILT_MAX_DEG:
            out.append(f"{rec['ulog']}: Motor {h['motor']} ({h['path']}) tilt {h['tilt_deg']:.1f} deg")
    return out


def format_records(records) -> str:
    """docs/px4.md's table of rotor losses in SIH: per boot and loss (motor, path), hexagen's and the
    stock's figures side by side, and each boot's verdict."""
    lines = ["| boot (ULog) | route | Motor, path | hexagen: pushed off, tilt, heading turned "
             "| PX4 stock: pushed off, tilt, heading turned | verdict |", "|---|---|---|---|---|---|"]

    def cell(x) -> str:
        return "—" if x is None else f"{x['pushed_m']:.2f} m, {x['tilt_deg']:.1f}°, {x['turn_deg']:.0f}°"

    for rec in records:
        verdict = "fails" if judge_record(rec) else "passes"
        def key(x) -> tuple:
            return x["motor"], x["path"], x.get("reported", True)

        keys = list(dict.fromkeys(key(x) for x in rec["losses"]))
        for k, (motor, path, told) in enumerate(keys):
            by = {x["who"]: x for x in rec["losses"] if key(x) == (motor, path, told)}
            lines.append(f"| {rec['ulog'] if k == 0 else ''} | {rec['route'] if k == 0 else ''} | {motor}, {path}"
                         f"{'' if told else ', report withheld'} | "
                         f"{cell(by.get('hexagen'))} | {cell(by.get('stock'))} | {verdict if k == 0 else ''} |")
    return "\n".join(lines)
