"""On-target equivalence: the generated C compiled for the Pixhawk's Cortex-M4F with PX4's flags
(-Os, fpv4-sp-d16 hard-float, -fno-math-errno -freciprocal-math -fno-signed-zeros
-fno-trapping-math), run under qemu-system-arm (mps2-an386, semihosting) on a vector set drawn
from every stratum of tests/test_equivalence.py, and compared with the float64 reference
within the same bound (64 ε times the propagated magnitude; newlib's sinf/cosf/sqrtf and the
reciprocal-math rewrite of a division add a few roundings, well inside the factor-two margin
of that bound). Status codes and saturation flags are compared exactly where the reference
says float32 can decide them.
"""

from collections import Counter

import pytest

from conftest import require_tool
from hexagen.verify.oracle import reference as R
from hexagen.verify.target import qemu as target
from test_equivalence import (
    CONTROLLER_STRATA,
    LOST_STRATA,
    MIXER_STRATA,
    check_controller,
    check_mixer,
    check_px4,
    controller_cases,
    lost_mixer_cases,
    mixer_cases,
    px4_cases,
)

pytestmark = pytest.mark.verify

TARGET_AIRFRAMES = ("s550-permuted", "typhoon-h480", "s550-integral", "s550-zoh-integral")
"""Permuted channels; the Typhoon's THR_MDL_FAC = 1; the position error limit (its stratum) and
the controller with integral action compiled for the target."""
EVERY = {"controller": 5, "mixer": 3, "lost": 3, "px4": 2}
"""One case in this many of each stratified stream goes to the target (every stratum is kept)."""


@pytest.mark.parametrize("name", TARGET_AIRFRAMES)
def test_cortex_m4f_under_qemu_matches_reference(equiv, laws, tmp_path, name):
    require_tool("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "apt-get install qemu-system-arm")
    lw = laws[name]
    idx = 40 + len(name)
    ctrl = [c for k, c in enumerate(controller_cases(lw, idx)) if k % EVERY["controller"] == 0 or c[0] not in
            CONTROLLER_STRATA]
    mix = [(st, w, 0, res) for k, (st, w, res) in enumerate(mixer_cases(lw, idx + 1))
           if k % EVERY["mixer"] == 0 or st not in MIXER_STRATA]
    mix += [c for k, c in enumerate(lost_mixer_cases(lw, idx + 3)) if k % EVERY["lost"] == 0 or c[0] == "range"]
    px4 = [c for k, c in enumerate(px4_cases(lw, idx + 2)) if k % EVERY["px4"] == 0]
    target.write_vectors(
        tmp_path / "vectors.h",
        controller=[[*R.controller_inputs(x, ref, om), *gamma] for _, x, ref, om, gamma, _ in ctrl],
        mixer=[[*w, ch] for _, w, ch, _ in mix],
        px4=[[*pos, *vel, roll, pitch, yaw, *rates] for _, pos, vel, roll, pitch, yaw, rates in px4])
    elf = target.build(equiv[2][name], "equivalence.c", tmp_path)
    out = target.parse(target.run(elf))
    assert [len(out[k]) for k in "CMP"] == [len(ctrl), len(mix), len(px4)]

    counts = Counter()
    for (stratum, x, ref, om, gamma, res), (status, vals) in zip(ctrl, out["C"], strict=True):
        check_controller(lw, res, status, vals[:4], vals[4:], ("target", stratum, x.tolist(), ref, om, gamma))
        counts["controller " + stratum] += 1
    for (stratum, w, ch, res), (status, sat, vals) in zip(mix, out["M"], strict=True):
        check_mixer(lw, res, status, sat, vals[0:6], vals[6:12], vals[12:18], vals[18:24], vals[24],
                    ("target", stratum, ch, w))
        counts["mixer " + stratum] += 1
    for case, (status, vals) in zip(px4, out["P"], strict=True):
        counts["px4 " + check_px4(lw, case, status, vals)] += 1
    strata = {s.split(" ", 1)[1] for s in counts}
    assert (set(CONTROLLER_STRATA) | set(MIXER_STRATA) | set(LOST_STRATA) | {"nonfinite", "range", "near_singular"}
            <= strata)
    print(f"{name} on Cortex-M4F (QEMU): {dict(counts)}")
