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
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, format_results, judge, judge_effort, sitl_campaign

    # the airframe the README says to fly (the paper's law, s550, and s550-integral are recorded beside it)
    af = load_airframe(FLY_AIRFRAME)
    gen = generated_for(af)
    results = sitl_campaign(px4_tree(), gen, af, build_log=tmp_path / "build.log")
    print("\n" + format_results(results))
    limit = json.loads((gen / "design.json").read_text())["torque_limit_nm"]
    assert not judge(results) + judge_effort(results, limit)


@pytest.mark.parametrize("record", ["px4-sitl.json", "px4-sitl-s550-integral.json", "px4-sitl-s550-tuned-boot-1.json"])
def test_readme_px4_table_is_the_recorded_run(record):
    """docs/px4.md shows the figures of the recorded SITL runs, as `format_results` prints them."""
    from hexagen.verify.px4.sitl import format_results

    assert format_results(json.loads((ROOT / "docs" / record).read_text())) in (ROOT / "docs" / "px4.md").read_text()


BOOTS = 5
"""SIH boots recorded of the airframe to fly (docs/px4-sitl-<airframe>-boot-N.json), each judged."""


def test_recorded_boots_of_the_airframe_to_fly_each_meet_the_criteria():
    """At least BOOTS boots of FLY_AIRFRAME are recorded in docs/; each meets the tracking criteria
    (judge) and the control-effort ones (judge_effort: thrust, each torque, the circle on the
    estimate, against the stock cascade of the same boot); docs/px4.md's table is `hexagen px4
    boots` of them, the design's predicted σ beside the measured."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, format_boots, judge, judge_effort

    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{FLY_AIRFRAME}-boot-*.json"),
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    assert len(paths) >= BOOTS, [p.name for p in paths]
    assert [int(p.stem.rsplit("-", 1)[1]) for p in paths] == list(range(1, len(paths) + 1))
    design = json.loads((generated_for(load_airframe(FLY_AIRFRAME)) / "design.json").read_text())
    records = [json.loads(p.read_text()) for p in paths]
    for p, rec in zip(paths, records, strict=True):
        assert not judge(rec) + judge_effort(rec, design["torque_limit_nm"]), p.name
    assert format_boots(records, design["noise_prediction"]) in (ROOT / "docs" / "px4.md").read_text()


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


def test_effort_criteria_refuse_each_excess():
    """judge_effort on a recorded boot altered one figure at a time: hexagen's thrust σ just above
    and at 1.5 x the stock's; a torque axis above the larger of 2 x the stock's and 2 % of its
    limit (yaw: the 2 % floor, roll: 2 x the stock); the circle on the estimate above 0.7 x."""
    import copy

    from hexagen.verify.px4.sitl import judge_effort

    rec = json.loads((ROOT / "docs" / "px4-sitl-s550-tuned-boot-1.json").read_text())
    limit = [4.0, 4.8, 0.4]  # N m: the floor is 0.08 / 0.096 / 0.008

    def altered(**kw):
        r = copy.deepcopy(rec)
        ekf = next(x for x in r if x["controller"] == "hexagen" and not x["ground_truth"])
        stock = next(x for x in r if x["controller"] == "stock")
        ekf.update({"thrust_std_n": 0.5 * stock["thrust_std_n"], "torque_std_nm": [0.0, 0.0, 0.0],
                    "circle_rms_xy_estimate": 0.5 * stock["circle_rms_xy_estimate"]})
        for k, f in kw.items():
            ekf[k] = f(stock)
        return judge_effort(r, limit)

    assert altered() == []
    assert altered(thrust_std_n=lambda s: 1.5 * s["thrust_std_n"]) == []
    assert "thrust" in " ".join(altered(thrust_std_n=lambda s: 1.51 * s["thrust_std_n"]))
    assert altered(torque_std_nm=lambda s: [2 * s["torque_std_nm"][0], 0.0, 0.0079]) == []
    assert "torque x" in " ".join(altered(torque_std_nm=lambda s: [2.01 * s["torque_std_nm"][0], 0.0, 0.0]))
    assert "torque z" in " ".join(altered(torque_std_nm=lambda s: [0.0, 0.0, 0.0081]))
    assert "estimate" in " ".join(altered(circle_rms_xy_estimate=lambda s: 0.71 * s["circle_rms_xy_estimate"]))
