"""hexagen's module flown inside PX4: SITL (px4_sitl_default) with PX4's SIH simulator, headless.

It needs a PX4-Autopilot tree (HEXAGEN_PX4_DIR, conftest.px4_tree): CI unpacks PX4's snapshot and
runs it; without a tree it skips. It installs the generated library and module, builds, flies
hexagen's module on ground truth and on EKF2 and PX4's stock controllers on EKF2 (same SIH setup,
same reference, one boot), and judges them (hexagen.verify.px4.sitl.judge), for s550-integral, the
airframe to fly. `make px4-sitl` is the same run from the command line; the README's tables are its
records.
"""

import json

import pytest

from conftest import ROOT, px4_tree


def test_module_flies_in_px4_sih(tmp_path):
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, format_results, judge, sitl_campaign

    # the airframe the README says to fly (the paper's law, s550, is recorded beside it)
    af = load_airframe(FLY_AIRFRAME)
    results = sitl_campaign(px4_tree(), generated_for(af), af,
                            build_log=tmp_path / "build.log")
    print("\n" + format_results(results))
    assert not judge(results)


@pytest.mark.parametrize("record", ["px4-sitl.json", "px4-sitl-s550-integral.json"])
def test_readme_px4_table_is_the_recorded_run(record):
    """docs/px4.md shows the figures of the recorded SITL runs, as `format_results` prints them."""
    from hexagen.verify.px4.sitl import format_results

    assert format_results(json.loads((ROOT / "docs" / record).read_text())) in (ROOT / "docs" / "px4.md").read_text()


def test_readme_size_table_is_the_boards_built():
    """docs/px4.md's flash table is `hexagen px4 size` of the NuttX boards built in the tree (CI
    builds fmu-v6x). hexagen's own share (its symbols in the ELF) is compiled from the same sources
    by the same compiler and is checked exactly; the firmware's total within 4 KB (0.2 % of the
    flash), since PX4's build embeds its tree's git state and paths."""
    import re

    from conftest import unavailable
    from hexagen.verify.px4.sitl import firmware_size

    tree = px4_tree()
    text = (ROOT / "docs" / "px4.md").read_text()
    rows = dict(re.findall(r"^\| `(px4_\S+)` \| (.*)$", text, re.M))
    assert {"px4_fmu-v6x_default", "px4_fmu-v5_default"} <= set(rows)
    built = [b for b in sorted(rows) if any((tree / "build" / b).glob("*.elf"))]
    if not built:
        unavailable("a NuttX board built in the PX4 tree", "hexagen px4 build --board px4_fmu-v6x_default")
    for board in built:
        size = firmware_size(tree, board)
        region, used, _, module_flash, module_ram = re.match(
            r"(\w+) ([\d,]+) B of ([\d,]+) KB \(\S+ %\) \| ([\d,]+) B \| ([\d,]+) B \|", rows[board]).groups()
        assert region == size.flash_region
        assert abs(int(used.replace(",", "")) - size.flash_used) <= 4096, (board, size.row())
        assert (int(module_flash.replace(",", "")), int(module_ram.replace(",", ""))) == (size.module_flash,
                                                                                         size.module_ram), size.row()
