"""Benchmarks that print figures (never timed tests): design time, C controller and mixer
per call on the host, closed-loop flight speed, campaign throughput (one core, a local Dask
cluster, parallel efficiency), Cortex-M4F code size and stack depth, and instructions per step
on the Cortex-M4F (QEMU -icount) next to the same law emitted by CasADi's Function.generate in
double and in float."""

from __future__ import annotations

import ctypes as C
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hexagen import resource
from hexagen.verify.build import STRICT_FLAGS, shared_library

BENCH = resource("verify", "flight", "driver", "hexa_bench.c")

ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os"]

INSTRUCTION_TARGET = 1000
"""Design goal for controller + mixer on the Cortex-M4F, instructions per step (a figure, not a test)."""


def _missing(tool: str, install: str) -> int:
    """A figure that cannot be measured: said on stdout; an error (exit 1) where
    HEXAGEN_REQUIRE_TOOLCHAINS is set (CI), which must never skip."""
    if os.environ.get("HEXAGEN_REQUIRE_TOOLCHAINS"):
        print(f"error: {tool} is required (HEXAGEN_REQUIRE_TOOLCHAINS): {install}", file=sys.stderr)
        return 1
    print(f"NOT MEASURED ({tool} missing): {install}")
    return 0


def _best(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _warm(c) -> None:
    from hexagen.verify.campaign.montecarlo import loop_for

    loop_for(c)


def campaign_throughput(flights: int) -> None:
    """Flights per second of the circle-wind campaign on one core (in this process, no Dask)
    and on a local Dask cluster of one worker per core, and the parallel efficiency."""
    import dataclasses
    import os

    from hexagen.verify.campaign.montecarlo import fly_batch, load_campaign, loop_for
    from hexagen.verify.campaign.runner import Job, dask_client, execute

    c = load_campaign("circle-wind")
    loop_for(c)  # build once, outside the timing
    t = time.perf_counter()
    fly_batch(c, list(range(flights)))
    one = flights / (time.perf_counter() - t)
    cores = os.cpu_count() or 1
    print(f"campaign circle-wind (69.8 s flights in wind, uncertain vehicle), one core, no Dask: "
          f"{one:.2f} flights/s ({flights} flights)")
    n = flights * cores
    with tempfile.TemporaryDirectory() as tmp, dask_client(workers=cores) as client:
        client.run(_warm, c)  # every worker imports hexagen and loads its loop before the timing
        job = Job(dataclasses.replace(c, batch=max(1, flights // 4)), n, Path(tmp))
        stats = execute([job], client, progress=False)
    many = stats["flown"] / stats["seconds"]
    print(f"campaign circle-wind on a local Dask cluster of {cores} workers: {many:.2f} flights/s ({n} flights); "
          f"parallel efficiency {100 * many / (cores * one):.0f} %; 10,000 flights would take "
          f"{10_000 / many / 60:.1f} min")
    print("(throughput on this machine as it is now: other processes on its cores lower both figures)")


def main(flights: int = 24) -> int:
    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import fly, generated_for

    af = load_airframe("s550")
    print(f"design (s550, all four subsystems): {_best(lambda: build_design(af), 3) * 1e3:.1f} ms")

    fly("flight-circle")  # build and warm up
    t_fly = _best(lambda: fly("flight-circle"), 3)
    print(f"closed-loop flight, 69.8 s at 1 kHz plant / 100 Hz controller: {t_fly:.3f} s "
          f"({69.8131 / t_fly:.0f}x real time)")

    if flights > 0:
        campaign_throughput(flights)

    gcc = shutil.which("arm-none-eabi-gcc")
    for craft in (af, load_airframe("s550-integral")):  # the paper's law, and with integral action
        name = craft.stem
        gen = generated_for(craft)
        lib = C.CDLL(str(shared_library([BENCH, gen / "hexa_controller.c", gen / "hexa_mixer.c"], [gen],
                                        "hexa_bench", ("-O2",))))
        lib.hexa_bench_ns.argtypes = [C.c_int]
        lib.hexa_bench_ns.restype = C.c_double
        ns = min(lib.hexa_bench_ns(1_000_000) for _ in range(5))
        print(f"{name}: controller + mixer step on this host (C, -O2, best of 5 x 1e6 calls): {ns:.0f} ns/call")
        if gcc is None:
            return _missing("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
        with tempfile.TemporaryDirectory() as tmp:
            for src in ("hexa_controller.c", "hexa_mixer.c", "hexa_px4.c"):
                obj = Path(tmp) / f"{src}.o"
                subprocess.run([gcc, *STRICT_FLAGS, *ARM, "-fstack-usage", "-c", str(gen / src),
                                "-o", str(obj)], check=True, cwd=tmp)
                size = subprocess.run([gcc.replace("gcc", "size"), str(obj)], capture_output=True, text=True,
                                      check=True).stdout.splitlines()[1].split()
                su = (Path(tmp) / f"{src}.su")
                if not su.exists():
                    su = obj.with_suffix(".su")
                stack = max(int(line.split("\t")[1]) for line in su.read_text().splitlines())
                print(f"{name}: {src} on Cortex-M4F -Os: text {size[0]} B, data {size[1]} B, bss {size[2]} B; "
                      f"deepest frame {stack} B")
    return _instructions(af)


def _instructions(af) -> int:
    """Instructions per step of the generated C and of CasADi's C for the same law, on the
    Cortex-M4F under qemu-system-arm -icount, compiled alike (PX4's -Os and math flags)."""
    from dataclasses import asdict

    from hexagen.codegen.design import build_design
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.oracle import casadi_law
    from hexagen.verify.target import qemu as target

    gen = generated_for(af)
    _, qemu = target.tools()
    if qemu is None:
        return _missing("qemu-system-arm", "apt-get install qemu-system-arm")
    d = asdict(build_design(af))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        srcs = [casadi_law.generate(d, out, real) for real in ("double", "float")]
        elf = target.build(gen, "bench.c", out, extra_sources=srcs, defines=["HEXA_BENCH_CASADI"])
        n = target.instructions_per_call(target.run(elf, icount=True))
    mixer = n["controller+mixer"] - n["controller"]
    flags = " ".join(target.TARGET_FLAGS)
    print(f"Cortex-M4F under qemu-system-arm (mps2-an386, -icount; {flags}), instructions per step: "
          f"controller {n['controller']:.0f}, mixer {mixer:.0f}, controller + mixer {n['controller+mixer']:.0f} "
          f"(goal <= {INSTRUCTION_TARGET}); the loss detector "
          f"{n['controller+mixer+detector'] - n['controller+mixer']:.0f} more")
    print(f"same law by CasADi Function.generate, same flags: double {n['casadi-double']:.0f}, "
          f"float {n['casadi-float']:.0f} instructions per step; hexagen / CasADi = "
          f"{n['controller+mixer'] / n['casadi-double']:.3f} (double), "
          f"{n['controller+mixer'] / n['casadi-float']:.3f} (float)")
    return 0
