"""`make bench` keeps working: it prints its figures (no timing is asserted: figures, not tests)."""

import subprocess
import sys

from conftest import ROOT, require_tool


def test_bench_prints_figures():
    require_tool("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "apt-get install qemu-system-arm")
    r = subprocess.run([sys.executable, "-m", "hexagen", "bench", "--flights", "2"], cwd=ROOT, capture_output=True,
                       text=True, check=False)
    assert r.returncode == 0, r.stderr
    for needle in ("design (s550", "s550: controller + mixer step", "s550-integral: controller + mixer step",
                   "x real time", "flights/s", "parallel efficiency",
                   "on Cortex-M4F -Os: text", "instructions per step: controller",
                   "same law by CasADi Function.generate"):
        assert needle in r.stdout, r.stdout
