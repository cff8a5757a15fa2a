"""hexagen's module flown inside PX4: SITL (px4_sitl_default) with PX4's SIH simulator, headless.

The one test CI may skip: it needs a PX4-Autopilot tree (HEXAGEN_PX4_DIR), which CI cannot
fetch. It installs the generated library and module, builds, flies hexagen's module on ground
truth and on EKF2 and PX4's stock controllers on EKF2 (same SIH setup, same reference, one
boot), and judges them (hexagen.verify.px4.sitl.judge), for s550-integral, the airframe to fly.
`make px4-sitl` is the same run from the command line; the README's tables are its records.
"""

import json
import os
from pathlib import Path

import pytest

from conftest import ROOT

PX4_DIR = os.environ.get("HEXAGEN_PX4_DIR")


@pytest.mark.skipif(not PX4_DIR, reason="HEXAGEN_PX4_DIR unset: no PX4 tree (CI cannot fetch PX4's sources)")
def test_module_flies_in_px4_sih(tmp_path):
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import format_results, judge, sitl_campaign

    # the airframe the README says to fly (the paper's law, s550, is recorded beside it)
    af = load_airframe("s550-integral")
    results = sitl_campaign(Path(PX4_DIR), generated_for(af), af,
                            build_log=tmp_path / "build.log")
    print("\n" + format_results(results))
    assert not judge(results)


@pytest.mark.parametrize("record", ["px4-sitl.json", "px4-sitl-s550-integral.json"])
def test_readme_px4_table_is_the_recorded_run(record):
    """docs/px4.md shows the figures of the recorded SITL runs, as `format_results` prints them."""
    from hexagen.verify.px4.sitl import format_results

    assert format_results(json.loads((ROOT / "docs" / record).read_text())) in (ROOT / "docs" / "px4.md").read_text()
