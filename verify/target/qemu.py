"""The generated C on its target: Cortex-M4F code run under qemu-system-arm (mps2-an386).

Builds a bare-metal program from the generated sources with PX4's flags for the Pixhawk
(`TARGET_FLAGS`), a start-up file and linker script of our own (verify/target/) and one of
two drivers: `equivalence.c` (runs a vector set and prints every output bit-exactly) or
`bench.c` (counts instructions per call with QEMU's -icount, where virtual time advances one
nanosecond per instruction, read through SysTick and calibrated against a loop of a known
number of instructions). Output reaches the host through ARM semihosting.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np

from hexagen import resource

TARGET_DIR = resource("verify", "target")

ARM_ABI = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
PX4_MATH = ["-fno-math-errno", "-freciprocal-math", "-fno-signed-zeros", "-fno-trapping-math"]
TARGET_FLAGS = [*ARM_ABI, "-Os", *PX4_MATH]
"""PX4's Cortex-M4F build of the generated C: the FPU ABI, -Os and PX4's math flags."""

QEMU = ["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none", "-serial", "none",
        "-semihosting-config", "enable=on,target=native"]


class TargetError(RuntimeError):
    pass


def tools() -> tuple[str | None, str | None]:
    """(arm-none-eabi-gcc, qemu-system-arm) paths, None where missing."""
    return shutil.which("arm-none-eabi-gcc"), shutil.which("qemu-system-arm")


def _bits(v) -> str:
    return f"0x{struct.unpack('<I', struct.pack('<f', float(v)))[0]:08x}u"


def write_vectors(path: Path, controller=(), mixer=(), px4=()) -> None:
    """vectors.h: float32 bit patterns of each case (controller: 24 inputs + 4 γ; mixer: the
    wrench and the lost output channel, 0 for none, as a float; PX4: position, velocity, roll, pitch,
    yaw, rates)."""
    lines = ["/* Written by hexagen.verify.target.qemu: input vectors as float32 bit patterns. */",
             "#include <stdint.h>"]
    for name, rows, width in (("CONTROLLER", controller, 28), ("MIXER", mixer, 5), ("PX4", px4, 12)):
        rows = [list(r) for r in rows]
        assert all(len(r) == width for r in rows)
        lines.append(f"#define HEXA_VEC_N_{name} {len(rows)}u")
        body = ",\n".join("    {" + ", ".join(_bits(v) for v in r) + "}" for r in rows) or "    {0}"
        lines.append(f"static const uint32_t HEXA_VEC_{name}[][{width}] = {{\n{body}\n}};")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def build(generated: Path, program: str, out: Path, extra_sources=(), defines=(), flags=TARGET_FLAGS) -> Path:
    """Compile the generated controller and mixer, and `extra_sources`, with `flags` and link
    them with `program` (a driver of verify/target/, built with `defines`) into
    out/<program>.elf."""
    gcc, _ = tools()
    if gcc is None:
        raise TargetError("arm-none-eabi-gcc not found: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    out.mkdir(parents=True, exist_ok=True)
    inc = [f"-I{generated}", f"-I{TARGET_DIR}", f"-I{out}"]
    objs = []
    for src in (generated / "hexa_controller.c", generated / "hexa_mixer.c", *extra_sources):
        obj = out / f"{Path(src).stem}.o"
        _cc([gcc, "-std=c99", *flags, *inc, "-c", str(src), "-o", str(obj)])
        objs.append(obj)
    for src in (TARGET_DIR / "startup.c", TARGET_DIR / program):
        obj = out / f"{Path(src).stem}.o"
        _cc([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", *ARM_ABI, "-O2", *[f"-D{d}" for d in defines], *inc,
             "-c", str(src), "-o", str(obj)])
        objs.append(obj)
    elf = out / f"{Path(program).stem}.elf"
    _cc([gcc, *ARM_ABI, "-nostartfiles", "-T", str(TARGET_DIR / "mps2_an386.ld"), "--specs=nosys.specs",
         *[str(o) for o in objs], "-lm", "-o", str(elf)])
    return elf


def _cc(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise TargetError(" ".join(cmd) + "\n" + r.stderr)


def run(elf: Path, icount: bool = False, timeout: float = 300) -> str:
    """Run `elf` under qemu-system-arm; its semihosting output (non-zero exit: TargetError)."""
    _, qemu = tools()
    if qemu is None:
        raise TargetError("qemu-system-arm not found: apt-get install qemu-system-arm")
    cmd = [qemu, *QEMU, *(["-icount", "shift=0"] if icount else []), "-kernel", str(elf)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise TargetError(f"{' '.join(cmd)} exited with {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return r.stderr  # QEMU writes semihosting console output to its stderr


def parse(text: str) -> dict[str, list[tuple[int, np.ndarray]]]:
    """{"C"/"M"/"P": [(status, values as float32 → float64, ...)]} from equivalence.c's output;
    the mixer's saturation word is returned as the first value."""
    out: dict[str, list] = {"C": [], "M": [], "P": []}
    lines = text.splitlines()
    if not lines or lines[-1] != "END":
        raise TargetError(f"target output incomplete: {text[-500:]!r}")
    for line in lines[:-1]:
        tag, status, *words = line.split()
        st = struct.unpack("<i", struct.pack("<I", int(status, 16)))[0]
        if tag == "M":
            sat, words = int(words[0], 16), words[1:]
            vals = np.array([struct.unpack("<f", struct.pack("<I", int(w, 16)))[0] for w in words])
            out[tag].append((st, sat, vals))
        else:
            vals = np.array([struct.unpack("<f", struct.pack("<I", int(w, 16)))[0] for w in words])
            out[tag].append((st, vals))
    return out


def instructions_per_call(text: str) -> dict[str, float]:
    """bench.c's output as instructions per call: ticks of each loop minus the empty loop
    (or the loop's own copy-only twin), times instructions per tick from the calibration loop
    (2 instructions per iteration, `CAL_LOOPS` iterations)."""
    lines = text.splitlines()
    if not lines or lines[-1] != "END":
        raise TargetError(f"bench output incomplete: {text[-500:]!r}")
    ticks = {name: int(v, 16) for name, v in (line.split() for line in lines[:-1])}
    steps = ticks.pop("steps")
    per_tick = 2 * CAL_LOOPS / ticks.pop("calibration")
    out = {}
    for name, t in ticks.items():
        if name == "empty" or name.endswith("-copy"):
            continue
        base = ticks.get(f"{name}-copy", ticks["empty"])
        out[name] = (t - base) * per_tick / steps
    return out


CAL_LOOPS = 200_000
"""HEXA_BENCH_CAL_LOOPS of bench.c."""
