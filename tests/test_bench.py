"""`make bench` keeps working: it prints its figures (no timing is asserted: figures, not tests)."""

import subprocess
import sys

from conftest import ROOT


def test_bench_prints_figures():
    r = subprocess.run([sys.executable, "-m", "hexagen", "bench", "--flights", "2"], cwd=ROOT, capture_output=True,
                       text=True, check=False)
    assert r.returncode == 0, r.stderr
    for needle in ("design (s550", "s550: controller + mixer step", "s550-integral: controller + mixer step",
                   "x real time", "flights/s", "parallel efficiency"):
        assert needle in r.stdout, r.stdout
