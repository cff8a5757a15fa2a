"""The README's deterministic Cortex-M4F figures (code size and instructions per step under QEMU
-icount, next to CasADi's Function.generate), printed by `hexagen report` so they are never typed
in; tests/test_readme.py fails when the README's copy drifts. (The scenario table comes from
`hexagen scenarios --markdown`; host timings are machine-dependent and stay in `hexagen bench`.)"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

from hexagen.model.airframe import Airframe

TARGET_BEGIN = "<!-- hexagen report: target -->"
END = "<!-- end of hexagen report -->"


def target_figures(af: Airframe) -> str:
    """Code size of the airframe's generated C and instructions per step on the Cortex-M4F (QEMU
    -icount), with the same law from CasADi's Function.generate; deterministic for the pinned
    toolchain (and, the design being exact, for any CPU that computed it)."""
    from dataclasses import asdict

    from hexagen.codegen.design import build_design
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.oracle import casadi_law
    from hexagen.verify.target import qemu as target

    generated = generated_for(af)

    gcc, _ = target.tools()
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for src in ("hexa_controller.c", "hexa_mixer.c"):
            obj = out / f"{src}.o"
            subprocess.run([gcc, "-std=c99", *target.TARGET_FLAGS, "-c", str(generated / src), "-o", str(obj)],
                           check=True)
            size = subprocess.run([gcc.replace("gcc", "size"), str(obj)], capture_output=True, text=True,
                                  check=True).stdout.splitlines()[1].split()
            sizes[src] = int(size[0])
        d = asdict(build_design(af))
        srcs = [casadi_law.generate(d, out, real) for real in ("double", "float")]
        elf = target.build(generated, "bench.c", out, extra_sources=srcs, defines=["HEXA_BENCH_CASADI"])
        n = target.instructions_per_call(target.run(elf, icount=True))
    both = n["controller+mixer"]
    return "\n".join([
        TARGET_BEGIN,
        f"On the Cortex-M4F (`{' '.join(target.TARGET_FLAGS)}`) the s550's controller is "
        f"{sizes['hexa_controller.c']} B of text and its mixer {sizes['hexa_mixer.c']} B; under "
        f"`qemu-system-arm -icount` one step takes {n['controller']:.0f} instructions for the controller "
        f"and {both - n['controller']:.0f} for the mixer, {both:.0f} together (the goal is 1,000), "
        f"against {n['casadi-double']:.0f} (double) and {n['casadi-float']:.0f} (float) for the same law "
        f"emitted by CasADi's `Function.generate` with the same flags: "
        f"{both / n['casadi-double']:.3f} and {both / n['casadi-float']:.3f} of CasADi's. The loss detector "
        f"(`hexa_loss_detector_step` and `_command`) adds {n['controller+mixer+detector'] - both:.0f} a step.",
        END])


def main() -> int:
    from hexagen.model.airframe import load_airframe

    print(target_figures(load_airframe("s550")))
    return 0
