"""The direct route (HEXA_OUT_MODE 1) in SIH: its rotor and output checks seen refusing, on the
ground of the boot that then flies it.

hexagen's own mixer drives PX4's Motor n + 1 as the design's rotor of output channel n + 1, so in
the direct route the module checks CA_ROTOR* rotor by rotor (`hexa_px4_check_rotors`) and PX4's
output functions (each of the design's motors on its own channel, once), beside the shape check
both routes make. Each step here sets a layout or an output mapping on the booted airframe's
parameters, waits, and puts them back; the judge asks that the ground station was told the step's
event, with its argument, while the step's parameters stood, and that the mode was still refused at
the end of the hold (a step of two parameters passes through a layout of its own in between). A
refusal that did not clear when the parameters were put back leaves the next step of the same kind
untold (the module tells each change to a wrong layout once), and the flight that follows engages
only if the last one cleared.

The steps' layouts follow from the mathematics, not from the checks: a turned hexagon, two entries
exchanged and every spin reversed keep PX4's shape numbers (the allocator would normalise them
alike), so only the rotor check refuses them, at rotor 0; one spin reversed changes the yaw shape,
so the shape check refuses it (the event both routes send); Motor 2 on output 1 is refused at
Motor 2. SIH's vehicle does not move with them (sih_vehicle.py reads its rotors once, at boot).

After the flight the same boot loses a rotor in the direct route (`fly_rotor_loss`): PX4's failure
injection stops Motor ROTOR_LOST at ROTOR_ALTITUDE_M, the module flies on the other five with the
design's five-rotor mixer (hexa_mixer_step_lost), holds for ROTOR_HOLD_S and lands in the mode on a
reference at the ground; `judge_rotor_flown` reads it from the ULog.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROTOR_EVENT = "hexa_robust_control_rotor_order"
OUTPUTS_EVENT = "hexa_robust_control_motor_outputs"
SHAPE_EVENT = "hexa_robust_control_geometry"
FLOWN_EVENT = "hexa_robust_control_rotor_flown"
LOSSES = (("hexagen", 1),)
"""The rotor step's losses, in flying order: (who flies: "hexagen" or "stock", PX4's Motor n stopped;
Motor 1 is a clockwise rotor of the generated airframe). One: hexagen's, landed in its mode. PX4's
stock cascade in the same boot is not flown: a loss needs the vehicle in the air on six rotors (the
module keeps a lost rotor lost until disarmed, so two losses in one flight are two rotors), and a
PX4 Takeoff after a landing does not leave the ground in this direct-route boot (tried after a
landing in hexagen's mode, after an Offboard landing and after PX4's Land, four boots: the position
controller's thrust held at zero for 30 s, the takeoff state at "flight" and the land detector at
landed; not understood, the allocator route's failure boot takes off again after its landings).
hexagen is judged against PX4's stock cascade as issue 26 measured it (ROTOR_DEVIATION_MAX)."""
ROTOR_ALTITUDE_M = 10.0
"""m: the rotor step's height, issue 26's trial's (where PX4's stock Hold lost a rotor)."""
ROTOR_CLIMB_S = 8.0
ROTOR_HOLD_S = 10.0
"""s: the climb to ROTOR_ALTITUDE_M in the mode, and the hover on five rotors before the landing."""
ROTOR_DEVIATION_MAX = 1.4
"""m: the largest horizontal distance from where the rotor stopped, over the hold, hexagen may reach
when the boot's stock loss gives no figure: PX4's stock cascade in issue 26's trial (1.4 m and 0.9 m,
two boots, SIH's Hexa-X). With the stock's loss in the boot, hexagen may reach no more than its."""
ROTOR_TILT_MAX_DEG = 30.0
"""deg: issue 26's tilt bound, over the hold and the landing."""
LAND_WITHIN_S = 60.0
LAND_SPEED_MPS = 0.7
"""m/s: the landing's sink rate (verify/px4/edges.py's, NED down)."""


def mark_off(who: str, motor: int) -> str:
    return f"mark: rotor-off-{who}-{motor}"


def mark_land(who: str, motor: int) -> str:
    return f"mark: rotor-land-{who}-{motor}"


HOLD_S = 2.5
"""How long each step's parameters stand (s of PX4's clock): the module re-checks on the next
parameter update, one 10-ms step later; 2.5 s so that its 1-Hz idle hexa_control_status, read at the
end of the hold, was published after the step's last parameter."""
INHIBIT_GEOMETRY = 1 << 6
"""HexaRobustControl's INHIBIT_GEOMETRY bit of hexa_control_status.inhibit."""


@dataclass(frozen=True)
class Step:
    name: str
    params: dict[str, float]
    event: str
    argument: int  # the event's first (uint8) argument


def airframe_params(generated: Path) -> dict[str, float]:
    """The `param set-default` values of the generated PX4 airframe (what the booted vehicle has)."""
    text = (Path(generated) / "px4/ROMFS/airframe").read_text()
    return {k: float(v) for k, v in re.findall(r"^param set-default (\S+) (\S+)$", text, re.M)}


def steps(generated: Path) -> list[Step]:
    """The refusal steps for the generated airframe's CA_ROTOR* entries and output functions."""
    p = airframe_params(generated)
    n = int(p["CA_ROTOR_COUNT"])
    px, py, km = ([p[f"CA_ROTOR{i}_{k}"] for i in range(n)] for k in ("PX", "PY", "KM"))

    def layout(xs, ys, ks) -> dict[str, float]:
        out = {}
        for i in range(n):
            out |= {f"CA_ROTOR{i}_PX": xs[i], f"CA_ROTOR{i}_PY": ys[i], f"CA_ROTOR{i}_KM": ks[i]}
        return out

    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    turned = layout([c * x - s * y for x, y in zip(px, py, strict=True)],
                    [s * x + c * y for x, y in zip(px, py, strict=True)], km)
    order = [1, 0, *range(2, n)]
    swapped = layout([px[i] for i in order], [py[i] for i in order], [km[i] for i in order])
    reversed_spins = layout(px, py, [-k for k in km])
    one_spin = layout(px, py, [-km[0], *km[1:]])
    outputs = {"PWM_MAIN_FUNC1": p["PWM_MAIN_FUNC2"], "PWM_MAIN_FUNC2": p["PWM_MAIN_FUNC1"]}
    return [Step("turned by 30 degrees (a Hexa-X)", turned, ROTOR_EVENT, 0),
            Step("CA_ROTOR0 and CA_ROTOR1 exchanged", swapped, ROTOR_EVENT, 0),
            Step("every spin reversed", reversed_spins, ROTOR_EVENT, 0),
            Step("Motor 1 and Motor 2 on each other's outputs", outputs, OUTPUTS_EVENT, 2),
            Step("one spin reversed (another shape)", one_spin, SHAPE_EVENT, -1)]


def _set(px4, name: str, value: float) -> None:
    """`param set`: an output function (PWM_*) as the integer it is, the rest as PX4 prints floats."""
    px4.cmd("param", "set", name, int(value) if name.startswith("PWM") else f"{value:.6g}")


def _refused_now(px4) -> bool:
    """The module's last hexa_control_status (1 Hz while idle) has the mode refused for the layout."""
    m = re.search(r"\binhibit: (\d+)", px4.cmd("listener", "hexa_control_status", "-n", 1))
    return bool(m and int(m.group(1)) & INHIBIT_GEOMETRY)


def run(px4, generated: Path) -> list[tuple[Step, float, float, bool]]:
    """Each step on the running SIH session `px4`: its parameters set, HOLD_S, the airframe's put
    back, HOLD_S. Returns (step, t0, t1, refused) in PX4's clock (s): when its parameters were set and
    when they were put back, and whether the mode was still refused for the layout at the end of the
    hold (a step of two parameters passes through a layout of its own between them: a refusal told
    for that one alone, and cleared by the step's second parameter, is not the step's)."""
    base = airframe_params(generated)
    ran = []
    for step in steps(generated):
        t0 = px4.clock()
        for k, v in step.params.items():
            _set(px4, k, v)
        px4.sleep(HOLD_S)
        refused = _refused_now(px4)
        t1 = px4.clock()
        for k in step.params:
            _set(px4, k, base[k])
        px4.sleep(HOLD_S)
        ran.append((step, t0, t1, refused))
    return ran


def judge(ran: list[tuple[Step, float, float, bool]], events: list[dict]) -> list[str]:
    """Why a step was not told as it should have been (empty: each was): the step's event, with its
    argument (where it has one), sent while the step's parameters stood, and the mode still refused
    at the end of the hold."""
    why = []
    for step, t0, t1, refused in ran:
        if not refused:
            why.append(f"{step.name}: the mode no longer refused at the end of the hold (hexa_control_status)")
        got = [e for e in events if e["name"] == step.event and t0 * 1000 - 1 <= e["time_boot_ms"] <= t1 * 1000 + 1
               and (step.argument < 0 or bytes.fromhex(e["arguments"])[:1] == bytes([step.argument]))]
        if not got:
            seen = sorted({(e["name"], e["arguments"][:2]) for e in events
                           if t0 * 1000 - 1 <= e["time_boot_ms"] <= t1 * 1000 + 1})
            why.append(f"{step.name}: no {step.event} (argument {step.argument}) while it stood (got {seen})")
    return why


def fly_rotor_loss(px4) -> None:
    """On the running SIH session, in Hold after the flight, each loss of LOSSES: hexagen's mode (or
    Offboard, PX4's stock cascade) at ROTOR_ALTITUDE_M, the motor stopped by PX4's failure injection
    (SYS_FAILURE_EN), ROTOR_HOLD_S on five rotors, then a landing until the land detector disarms
    (hexagen: a sink-rate setpoint in its mode; the stock: PX4's Land), the next loss taking off again
    with PX4's Takeoff."""
    px4.cmd("param", "set", "CA_FAILURE_MODE", 1)
    for k, (who, motor) in enumerate(LOSSES):
        if k > 0:
            _take_off(px4)
        px4.cmd("param", "set", "SYS_FAILURE_EN", 1)
        px4.cmd("hexa_sitl_reference", "stop")
        px4.cmd("hexa_sitl_reference", "start", 10000, 4.0, 0.09, ROTOR_ALTITUDE_M)
        px4.sleep(1)
        px4.cmd("commander", "mode", "ext1" if who == "hexagen" else "offboard")
        px4.sleep(ROTOR_CLIMB_S)
        px4.cmd("hexa_sitl_relay", "mark", mark_off(who, motor).removeprefix("mark: "))
        px4.cmd("failure", "motor", "off", "-i", motor)
        px4.sleep(ROTOR_HOLD_S)
        px4.cmd("hexa_sitl_relay", "mark", mark_land(who, motor).removeprefix("mark: "))
        if who == "hexagen":
            # a sink rate where the vehicle is, as a landing setpoint in the mode (the land detector
            # looks for a descent that the ground stops): edges.py's rate
            px4.cmd("hexa_sitl_reference", "stop")
            px4.cmd("hexa_sitl_reference", "start", 10000, 4.0, 0.09, "nan", "nan", "nan", LAND_SPEED_MPS)
        else:
            px4.cmd("commander", "land")
        t = px4.clock()
        while px4.clock() - t < LAND_WITHIN_S and "arming_state: 1" not in px4.cmd("listener", "vehicle_status",
                                                                                    "-n", 1):
            px4.sleep(1)
        px4.cmd("failure", "motor", "ok", "-i", motor)
        px4.cmd("hexa_sitl_reference", "stop")
        px4.cmd("param", "set", "SYS_FAILURE_EN", 0)  # as the failure boot, before a takeoff
        px4.sleep(2)


TAKEOFF_WITHIN_S = 30.0
"""s: a takeoff after a landing in the boot spools up slower than the first (PX4's hover-thrust
estimate starts again from nothing: 13.4 s from the command to the land detector's takeoff,
measured in this boot), so the step waits for the land detector rather than a fixed time."""


def _take_off(px4) -> None:
    """PX4's Takeoff from the ground, waited for until the land detector has the vehicle in the air,
    then 3 s up."""
    px4.cmd("commander", "mode", "auto:loiter")
    px4.sleep(1)
    px4.cmd("commander", "arm")
    px4.sleep(1)
    px4.cmd("commander", "takeoff")
    t = px4.clock()
    def flying() -> bool:
        return bool(re.search(r"\blanded: (False|0)\b", px4.cmd("listener", "vehicle_land_detected", "-n", 1)))

    while px4.clock() - t < TAKEOFF_WITHIN_S and not flying():
        px4.sleep(1)
    px4.sleep(3)


def rotor_windows(log, who: str = "hexagen", motor: int = 1) -> tuple[int, int, int]:
    """(the rotor's stop, the hold's end (the landing's start), touchdown: the land detector's first
    landed sample after it, or LAND_WITHIN_S after the start) in us, from a failsafe.Log."""
    t_off, t_land = log.mark(mark_off(who, motor)), log.mark(mark_land(who, motor))
    ld = log.land
    down = ld["timestamp"][(ld["timestamp"] > t_land) & (ld["landed"] > 0)]
    return t_off, t_land, int(down[0]) if down.size else int(t_land + LAND_WITHIN_S * 1e6)


def rotor_figures(log, who: str = "hexagen", motor: int = 1) -> tuple[float, float, float]:
    """(largest horizontal distance m from where the rotor stopped, over the hold; largest tilt deg
    over the hold and the landing; heading change deg over the hold) from the ground truth."""
    t_off, t_land, t_down = rotor_windows(log, who, motor)
    gt = log.local_gt
    w = (gt["timestamp"] >= t_off) & (gt["timestamp"] <= t_land)
    far = float(np.max(np.hypot(gt["x"][w] - gt["x"][w][0], gt["y"][w] - gt["y"][w][0]))) if w.any() else math.nan
    tilt = log.tilt(t_off, t_down)
    a = log.attitude_gt
    wa = (a["timestamp"] >= t_off) & (a["timestamp"] <= t_land)
    q0, q1, q2, q3 = (a[f"q[{i}]"][wa] for i in range(4))
    yaw = np.unwrap(np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 ** 2 + q3 ** 2)))
    turn = float(np.degrees(np.max(np.abs(yaw - yaw[0])))) if yaw.size else math.nan
    return far, float(np.max(tilt)) if tilt.size else math.nan, turn


def judge_rotor_flown(log, motor: int = 1, stock_far: float | None = None) -> list[str]:
    """From the rotor's stop (hexagen's loss of `motor`): the ground station told (FLOWN_EVENT naming
    the motor) within 0.5 s; the mode kept (External 1, no hand-back) until the vehicle is down; the
    five-rotor mixer logged running (hexa_control_status.lost_channel) within 0.5 s; no farther from
    where the rotor stopped over the hold than the stock cascade's loss of the same boot (`stock_far`,
    m; ROTOR_DEVIATION_MAX without one); below ROTOR_TILT_MAX_DEG over the hold and the landing; and
    down within LAND_WITHIN_S of the landing's start."""
    from hexagen.verify.px4.failsafe import NAV_EXTERNAL1

    t_off, t_land, t_down = rotor_windows(log, "hexagen", motor)
    if log.nav_at(t_off) != NAV_EXTERNAL1:
        return ["hexagen's mode was not active when the rotor stopped"]
    out = []
    told = [e for e in log.events or [] if e["name"] == FLOWN_EVENT and t_off - 1000 <= 1000 * e["time_boot_ms"]
            <= t_off + 500_000]
    if not told:
        out.append(f"the ground station got no {FLOWN_EVENT} within 0.5 s of the lost rotor")
    elif bytes.fromhex(told[0]["arguments"])[:1] != bytes([motor]):
        out.append(f"the rotor-flown event did not name Motor {motor}")
    st = log.status
    w = (st["timestamp"] >= t_off) & (st["timestamp"] < t_down)
    if np.any(st["nav_state"][w] != NAV_EXTERNAL1):
        out.append("left hexagen's mode after the lost rotor (a hand-back to PX4's controllers)")
    hs = log.hexa
    run = hs["timestamp"][(hs["timestamp"] >= t_off) & (hs["lost_channel"] == motor)]
    if not run.size or run[0] - t_off > 500_000:
        out.append(f"the five-rotor mixer of channel {motor} did not run within 0.5 s (hexa_control_status)")
    far, tilt, _ = rotor_figures(log, "hexagen", motor)
    limit, whose = (ROTOR_DEVIATION_MAX, "issue 26's stock") if stock_far is None else (stock_far, "this boot's stock")
    if not far <= limit:
        out.append(f"{far:.2f} m from where the rotor stopped over the hold (max {limit:.2f} m, {whose})")
    if not tilt <= ROTOR_TILT_MAX_DEG:
        out.append(f"tilt {tilt:.0f} deg on five rotors (max {ROTOR_TILT_MAX_DEG:g})")
    if t_down >= t_land + LAND_WITHIN_S * 1e6:
        out.append(f"not down within {LAND_WITHIN_S:g} s of the landing's start")
    return out


def judge_rotor_losses(log) -> tuple[list[str], list[str]]:
    """Every loss of LOSSES judged (hexagen's by judge_rotor_flown against the stock's deviation), and
    a line of figures per loss: (why not, figures)."""
    figures, why = {}, []
    for who, motor in LOSSES:
        figures[who, motor] = rotor_figures(log, who, motor)
    stock = [f[0] for (who, _), f in figures.items() if who == "stock"]
    stock_far = max(stock) if stock else None
    for who, motor in LOSSES:
        if who == "hexagen":
            why += [f"Motor {motor}: {w}" for w in judge_rotor_flown(log, motor, stock_far)]
        else:
            _, t_land, t_down = rotor_windows(log, who, motor)
            if t_down >= t_land + LAND_WITHIN_S * 1e6:
                why.append(f"the stock cascade did not land after losing Motor {motor}")
    lines = [f"{who:<8} Motor {motor}: {far:.2f} m from where it stopped, tilt {tilt:.1f} deg, heading turned "
             f"{turn:.0f} deg over the hold" for (who, motor), (far, tilt, turn) in figures.items()]
    return why, lines
