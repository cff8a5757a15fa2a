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

After the flight the same boot loses a rotor in the direct route (`fly_rotor_loss`, LOSSES, flown and
judged by verify/px4/rotor_loss.py): the module flies on the other five with the design's five-rotor
mixer (hexa_mixer_step_lost) and lands in the mode.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from hexagen.verify.px4 import rotor_loss
from hexagen.verify.px4.rotor_loss import Loss

ROTOR_EVENT = "hexa_robust_control_rotor_order"
OUTPUTS_EVENT = "hexa_robust_control_motor_outputs"
SHAPE_EVENT = "hexa_robust_control_geometry"
LOSSES = (Loss("hexagen", 1), Loss("stock", 1))
"""The direct route's losses (rotor_loss.fly), in a hover: hexagen's, landed in its mode, then PX4's
stock cascade's in the same boot (Offboard, the allocator's six-rotor mix with the motor stopped),
taken off again in Offboard (Motor 1 is a clockwise rotor of the generated airframe). Other rotors
and the circle are flown in the allocator route's failure boot (failsafe.ROTOR_LOSSES). A loss needs
the vehicle in the air on six rotors: the module keeps a lost rotor lost until disarmed, so two
losses in one flight are two rotors."""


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
    """The direct route's LOSSES on the running SIH session, from Hold after the flight."""
    rotor_loss.fly(px4, LOSSES)


def judge_rotor_losses(log) -> tuple[list[str], list[str]]:
    """LOSSES judged (rotor_loss.judge): (why not, a line of figures per loss)."""
    return rotor_loss.judge(log, LOSSES)
