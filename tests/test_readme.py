"""The README and the guides in docs/ stay true: the C example compiles against the generated
headers, the commands and file lists name what exists, the README stays a front door."""

import re
import subprocess

from conftest import ROOT, require_tool

README = (ROOT / "README.md").read_text()
C_API = (ROOT / "docs" / "c-api.md").read_text()
PUBLISHED = README + "".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))
"""The README and every guide of docs/: where the file lists and commands are checked."""


def test_c_example_compiles(tmp_path):
    gcc = require_tool("gcc", "apt-get install gcc")
    blocks = re.findall(r"```c\n(.*?)```", C_API, flags=re.DOTALL)
    example = next(b for b in blocks if "run_100hz" in b)
    src = tmp_path / "example.c"
    src.write_text(example)
    r = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(ROOT / "generated"),
                        "-c", str(src), "-o", str(tmp_path / "example.o")], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 0, r.stderr


def test_readme_names_the_two_commands_and_real_files():
    assert "make generate" in README and "make test" in README
    for path in re.findall(r"`((?:model|verify|templates|generated|tests|docs)/[\w./-]+)`", PUBLISHED):
        assert (ROOT / path.rstrip("/")).exists(), path


def test_readme_is_a_front_door():
    """At most about 200 lines, and every guide it links to exists; each guide links back."""
    assert len(README.splitlines()) <= 200
    links = re.findall(r"\]\((docs/[\w.-]+\.md)\)", README)
    assert {"docs/airframes.md", "docs/c-api.md", "docs/px4.md", "docs/verification.md", "docs/campaigns.md",
            "docs/design.md"} <= set(links)
    for link in links:
        assert (ROOT / link).is_file(), link
    for guide in ("airframes", "c-api", "px4", "verification", "campaigns"):
        assert "](../README.md" in (ROOT / "docs" / f"{guide}.md").read_text(), guide


def test_readme_documents_every_public_function():
    headers = "".join((ROOT / "generated" / h).read_text() for h in ("hexa_controller.h", "hexa_envelope.h",
                                                                           "hexa_mixer.h", "hexa_px4.h"))
    for fn in re.findall(r"^(?:hexa_status_t|void|uint32_t) (hexa_\w+)\(", headers, flags=re.MULTILINE):
        assert fn in C_API, fn


def _block(begin: str) -> str:
    from hexagen.verify.target.report import END

    start = README.index(begin)
    return README[start:README.index(END, start) + len(END)]


def test_readme_target_figures_are_what_hexagen_report_prints():
    """Code size and instructions per step on the Cortex-M4F (QEMU -icount) are deterministic:
    the README's sentence must be `hexagen report`'s."""
    require_tool("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "apt-get install qemu-system-arm")
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.target.report import TARGET_BEGIN, target_figures

    assert _block(TARGET_BEGIN) == target_figures(load_airframe("s550"))


WORDS = {"one": 1, "two": 2, "three": 3, "four": 4, "ten": 10, "fifteen": 15, "twenty-five": 25}


def _readme_numbers(pattern: str) -> list[str]:
    """The groups of `pattern` in the README, its lines joined (a sentence may wrap anywhere)."""
    m = re.search(pattern, " ".join(README.split()))
    assert m, f"README.md: no match for {pattern!r}"
    return list(m.groups())


def test_readme_sih_figures_are_the_records_and_the_criteria():
    """The README's SIH paragraph: the boot counts and the measured tracking ratios are the recorded
    boots' (docs/px4-sitl-s550-tuned-boot-N.json), each criterion it states is the judge's constant
    (verify/px4/sitl.py; tests/test_px4_sitl.py judges the records by them), the wind boots' ratios
    are docs/px4-sitl-s550-tuned-wind-N.json's, s550-integral's boot meets the tracking criteria with
    about four times the thrust σ, and the campaign rate is docs/campaigns.md's (tests/test_campaign.py
    flies it again)."""
    import json
    import math

    from hexagen.verify.px4 import sih_wind, sitl

    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{sitl.FLY_AIRFRAME}-boot-*.json"))
    records = [json.loads(p.read_text()) for p in paths]
    ekf = [sitl._by(r)[("hexagen", False)] for r in records]
    stock = [sitl._by(r)[("stock", False)] for r in records]
    ratios = [a / b for e, s in zip(ekf, stock, strict=True) for a, b in sitl.tracking(e, s).values()]
    pooled = (sum(e.thrust_std_n for e in ekf) / len(ekf)) / (sum(s.thrust_std_n for s in stock) / len(stock))
    (total, older, new, track, lo, hi, est, effort, floor, thrust, thrust_max, torque_max) = _readme_numbers(
        r"in each of ([\w-]+) recorded boots \((\w+) on PX4's own SIH hexacopter, (\w+) on the generated "
        r"airframe\), its tracking error is at most ([\d.]+) x that of PX4's stock cascade in the same boot "
        r"\(measured ([\d.]+)-([\d.]+) x\), its circle error on the estimate at most ([\d.]+) x the stock's, "
        r"and its thrust and torque noise within ([\d.]+) x what the design predicts \(torque: or (\d+) % of "
        r"its limit\); pooled over the boots its thrust noise is ([\d.]+) x the stock's \(at most ([\d.]+) x\) "
        r"and its torque noise at most ([\d.]+) x or the floor")
    current = len(sitl.current(records))
    assert (WORDS[total], WORDS[older], WORDS[new]) == (len(records), len(records) - current, current)
    assert (lo, hi, thrust) == (f"{min(ratios):.2f}", f"{max(ratios):.2f}", f"{pooled:.2f}")
    assert [float(x) for x in (track, est, effort, thrust_max, torque_max)] == [
        sitl.EKF_RATIO_MAX, sitl.ESTIMATE_CIRCLE_RATIO, sitl.EFFORT_PREDICTED_RATIO, sitl.POOLED_THRUST_RATIO,
        sitl.POOLED_TORQUE_RATIO]
    assert float(floor) == 100 * sitl.EFFORT_TORQUE_FLOOR
    (target,) = _readme_numbers(r"how likely an honest boot is to pass: at least ([\d.]+) %\)")
    assert float(target) == 100 * sitl.CI_PASS_TARGET

    rate, runs = _readme_numbers(r"the paper's gusty circle on ([\d.]+) % or more of (\d+) uncertain vehicles "
                                 r"flying EKF2's noise")
    campaigns = (ROOT / "docs" / "campaigns.md").read_text().split("<!-- campaign circle-gusts-tuned -->", 1)[1]
    got, of = re.search(r"\*\*Success rate ([\d.]+) %\*\* \(\d+ of (\d+)\)", campaigns).groups()
    assert float(got) >= float(rate) and of == runs

    wind_paths = sorted((ROOT / "docs").glob(f"px4-sitl-{sitl.FLY_AIRFRAME}-wind-*.json"))
    winds = [json.loads(p.read_text()) for p in wind_paths]
    speed, e_lo, e_hi, n, t_lo, t_hi = _readme_numbers(
        r"In the paper's weather in PX4's SIH \(([\d.]+) m/s with Dryden gusts.*?its circle error on the estimate "
        r"is ([\d.]+)-([\d.]+) x the stock cascade's in (\w+) recorded boots, and on ground truth "
        r"([\d.]+)-([\d.]+) x")
    assert WORDS[n] == len(winds) and all(w["figures"]["speed"] == float(speed) for w in winds)
    by = [{r.controller: r for r in sih_wind._flights(w)} for w in winds]
    on_est = [b["hexagen"].circle_rms_xy_estimate / b["stock"].circle_rms_xy_estimate for b in by]
    on_truth = [math.hypot(b["hexagen"].circle_rms_xy, b["hexagen"].circle_rms_z)
                / math.hypot(b["stock"].circle_rms_xy, b["stock"].circle_rms_z) for b in by]
    assert (e_lo, e_hi) == (f"{min(on_est):.2f}", f"{max(on_est):.2f}")
    assert (t_lo, t_hi) == (f"{min(on_truth):.2f}", f"{max(on_truth):.2f}")

    (times,) = _readme_numbers(r"`s550-integral`, its untuned parent, meets the same tracking criteria in its "
                               r"recorded boot but is about (\w+) times as loud in thrust")
    parent = json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text())
    assert not sitl.judge(parent)
    loud = sitl._by(parent)[("hexagen", False)].thrust_std_n / (sum(e.thrust_std_n for e in ekf) / len(ekf))
    assert WORDS[times] == round(loud), loud


def test_readme_rotor_loss_figures_are_the_scenarios_and_the_records():
    """The README's rotor losses: the plant's rule (within 1 m and 30 deg, told within 0.1 s) is the
    rotor-loss-hover scenario's and the rotor-loss campaign's, over all six rotors; the SIH boots
    counted are docs/px4-sih-rotor-losses.json's (tests/test_px4_sitl.py checks the two ranges)."""
    import json
    import tomllib

    from hexagen.verify.flight.scenarios import load_scenarios

    metres, degrees, told = (float(x) for x in _readme_numbers(
        r"In the project's plant each of the six losses holds within ([\d.]+) m and (\d+)° when told within "
        r"([\d.]+) s \(`rotor-loss-\*` scenarios, the `rotor-loss` campaign\)"))
    campaign = tomllib.loads((ROOT / "verify" / "campaign" / "campaigns" / "rotor-loss.toml").read_text())
    assert sorted(campaign["parameters"]["lost_channel"]["values"]) == [1, 2, 3, 4, 5, 6]
    assert campaign["parameters"]["report_delay"]["high"] == told
    assert (campaign["success"]["max_xy"], campaign["success"]["tilt_deg"]) == (metres, degrees)
    for name, sc in load_scenarios().items():
        if name.startswith("rotor-loss") and not sc.report_only:
            if sc.rotor_failure.get("reported", True):
                assert sc.rotor_failure["report_delay"] == told, name
            assert (sc.thresholds["max_xy"], sc.thresholds["tilt_deg"]) == (metres, degrees), name
    hover = load_scenarios()["rotor-loss-hover"]
    assert sorted(hover.rotor_failure["channels"]) == [1, 2, 3, 4, 5, 6]
    # the unreported loss: found within the bound tests/test_scenarios.py holds the detector to, for all six
    from hexagen.verify.flight.scenarios import DETECT_WITHIN_S

    (found,) = _readme_numbers(r"in the plant each of the six within ([\d.]+) s,")
    assert float(found) == DETECT_WITHIN_S
    unreported = load_scenarios()["rotor-loss-hover-unreported"]
    assert sorted(unreported.rotor_failure["channels"]) == [1, 2, 3, 4, 5, 6]
    (boots,) = _readme_numbers(r"losing a rotor in the same boots \((\w+) boots; the test asks no farther than "
                               r"the stock\)")
    assert WORDS[boots] == len(json.loads((ROOT / "docs" / "px4-sih-rotor-losses.json").read_text()))
