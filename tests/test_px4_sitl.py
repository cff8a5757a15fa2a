"""hexagen's module flown inside PX4: SITL (px4_sitl_default) with PX4's SIH simulator, headless.

It needs a PX4-Autopilot tree (HEXAGEN_PX4_DIR, conftest.px4_tree): CI unpacks PX4's snapshot and
runs it; without a tree it skips. It installs the generated library and module, builds, flies
hexagen's module on ground truth and on EKF2 and PX4's stock controllers on EKF2 (same SIH setup,
same reference, one boot), and judges them (hexagen.verify.px4.sitl.judge), for s550-integral, the
airframe to fly. `make px4-sitl` is the same run from the command line; the README's tables are its
records.
"""

import json
from fractions import Fraction
from pathlib import Path

import pytest

from conftest import ROOT, px4_tree


def test_module_flies_in_px4_sih(tmp_path):
    """The SITL comparison (hexagen on ground truth, the stock cascade and hexagen on EKF2, in one
    boot), judged; then, in the same boot, the test tree's SIH wind (verify/px4/sih_wind.py): PX4's
    stock Hold leans into a steady 5.9 m/s wind by the angle the drag predicts; then the paper's
    circle in that wind with Dryden gusts, the stock cascade and hexagen on EKF2, judged; the gusts
    the ULog records have the model's spectrum."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4 import sih_wind
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, format_results, judge, judge_effort, sitl_campaign

    # the airframe the README says to fly (the paper's law, s550, and s550-integral are recorded beside it)
    af = load_airframe(FLY_AIRFRAME)
    gen = generated_for(af)
    north, east = sih_wind.toward()
    results = sitl_campaign(px4_tree(), gen, af, build_log=tmp_path / "build.log",
                            boot_params={"SDLOG_PROFILE": sih_wind.SDLOG_DEBUG},
                            postflight=lambda px4: sih_wind.fly_wind(px4, af, north, east))
    print("\n" + format_results(results))
    design = json.loads((gen / "design.json").read_text())
    record = sih_wind.wind_record(Path(results[0].ulog), af, design, sih_wind.WIND_TOWARD_DEG, 1)
    print(sih_wind.format_wind(record["figures"]) + "\n" + sih_wind.format_winds([record]))
    assert not judge(results) + judge_effort(results, design["noise_prediction"]["wrench"], design["torque_limit_nm"])
    assert not sih_wind.judge_record(record)
    assert not correlated_noise_misses(af, results, design["noise_prediction"]["wrench"])


def correlated_noise_misses(af, results, table: dict) -> list[str]:
    """The effort hexagen's hover on EKF2 made, against the prediction of that hover's own estimate
    errors as one autoregressive process per subsystem (verify/px4/noise.py, `effort_explained`)."""
    from hexagen.codegen.design import build_design
    from hexagen.verify.px4 import noise

    ekf = next(r for r in results if r.controller == "hexagen" and not r.ground_truth)
    var = noise.var_prediction(af, build_design(af), [noise.errors(Path(ekf.ulog), tuple(ekf.hover_window_us))])
    print(noise.format_prediction(table, var) + f"\nmeasured: thrust {ekf.thrust_std_n:.4g} N, torque "
          + ", ".join(f"{t:.4g}" for t in ekf.torque_std_nm) + " N m")
    return noise.effort_explained(var, table, ekf.thrust_std_n, ekf.torque_std_nm)


def test_effort_explained_refuses_each_miss():
    """effort_explained on figures just inside and just past each rule: 25 % either way, and roll and
    pitch nearer than the table's."""
    from hexagen.verify.px4.noise import effort_explained

    table = {"thrust_std_n": 0.56, "torque_std_nm": [0.06, 0.027, 0.0067]}

    def var(f=1.0, x=1.0, y=1.0, z=1.0):
        return {"thrust_std_n": 0.48 * f, "torque_std_nm": [0.04 * x, 0.017 * y, 0.0074 * z]}

    meas = (0.48, [0.04, 0.017, 0.0074])
    assert effort_explained(var(), table, *meas) == []
    assert effort_explained(var(1.24, 0.76, 1.24, 0.76), table, *meas) == []
    for k, bad in enumerate(({"f": 1.26}, {"f": 0.74}, {"x": 1.26}, {"y": 0.74}, {"z": 1.26})):
        assert len(effort_explained(var(**bad), table, *meas)) == 1, k
    near = {"thrust_std_n": 0.56, "torque_std_nm": [0.041, 0.027, 0.0067]}  # the table as near on x as the model
    assert "no nearer" in " ".join(effort_explained(var(x=1.1), near, *meas))


DIRECT_PART_OF = {"test_direct_route_refuses_wrong_layouts_on_the_ground": "ground",
                  "test_direct_route_flies_in_px4_sih": "flight",
                  "test_direct_route_flies_a_lost_rotor_on_five": "rotors"}
"""The direct route's boot in three parts, each its test's: all three in one boot in a full run (on
the ground the wrong layouts, then the flight, then the rotor losses), a mutant's one killer flies
its own part alone (the mutation gate's direct-route faults then take one part's time, not three)."""


class _GroundOnly(Exception):
    """Ends a boot after its ground steps: no flying part was asked."""


@pytest.fixture(scope="module")
def direct_boot(request, tmp_path_factory):
    """The direct route (HEXA_OUT_MODE 1: hexagen's own mixer to actuator_motors) on the generated
    airframe's SIH, its parts those the session's tests ask (DIRECT_PART_OF): a dict of the ground
    steps run and why they fail ('ran', 'ground_why'), the flight's judged
    results and the boot's ULog ('results', 'ulog')."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4 import direct
    from hexagen.verify.px4.sitl import FLY_AIRFRAME, SEGMENTS, sitl_boot

    selected = {item.originalname for item in request.session.items}
    parts = {p for t, p in DIRECT_PART_OF.items() if t in selected}
    af = load_airframe(FLY_AIRFRAME)
    gen = generated_for(af)
    out = {"gen": gen, "ran": [], "ground_why": [], "results": None, "ulog": None}

    def refusals(px4):  # judged at once: a step untold ends the boot before its flight
        out["ran"].extend(direct.run(px4, gen))
        px4.sleep(0.5)  # (the last event's trip over UDP)
        out["ground_why"] = direct.judge(out["ran"], px4.told())
        if out["ground_why"] or parts == {"ground"}:
            raise _GroundOnly()

    try:
        boot, results = sitl_boot(px4_tree(), gen, af, build_log=tmp_path_factory.mktemp("direct") / "build.log",
                                  boot_params={"HEXA_OUT_MODE": 1},
                                  segments=SEGMENTS if "flight" in parts else (),
                                  preflight=refusals if "ground" in parts else None,
                                  postflight=direct.fly_rotor_loss if "rotors" in parts else None)
    except _GroundOnly:
        return out
    out["results"], out["ulog"] = results, Path(boot.ulog)
    return out


def _flown(boot, part: str):
    assert not boot["ground_why"], f"the boot ended on the ground, before its {part}: {boot['ground_why']}"
    assert boot["ulog"] is not None, f"the direct route's boot flew no {part}"
    return boot


def test_direct_route_refuses_wrong_layouts_on_the_ground(direct_boot):
    """On the ground, each wrong rotor layout or motor output of verify/px4/direct.py told to the
    ground station and cleared when put back (judged on what the session heard and, after a flight,
    on the boot's logged events as well)."""
    from hexagen.verify.px4 import direct
    from hexagen.verify.px4.sitl import EVENTS_SUFFIX

    b = direct_boot
    assert len(b["ran"]) == len(direct.steps(b["gen"])) and not b["ground_why"], b["ground_why"]
    if b["ulog"] is not None:
        assert not direct.judge(b["ran"], json.loads(b["ulog"].with_suffix(EVENTS_SUFFIX).read_text()))


def test_direct_route_flies_in_px4_sih(direct_boot):
    """The direct route's flight and criteria as the allocator route's, the stock cascade in the
    same boot."""
    from hexagen.verify.px4.sitl import format_results, judge, judge_effort

    b = _flown(direct_boot, "flight")
    results = b["results"]
    assert results, "the direct route's boot flew no segment"
    print("\n" + format_results(results))
    design = json.loads((b["gen"] / "design.json").read_text())
    assert not judge(results) + judge_effort(results, design["noise_prediction"]["wrench"], design["torque_limit_nm"])


def test_direct_route_flies_a_lost_rotor_on_five(direct_boot):
    """In the direct route's boot, after the flight, a rotor lost in the mode (verify/px4/direct.py
    fly_rotor_loss): flown on five rotors, no hand-back, landed in the mode."""
    from hexagen.verify.px4 import direct
    from hexagen.verify.px4.failsafe import Log

    why, lines = direct.judge_rotor_losses(Log.read(_flown(direct_boot, "rotor losses")["ulog"]))
    print("rotors lost in the direct route's boot:\n" + "\n".join(lines))
    assert not why


def test_direct_route_steps_and_their_judge():
    """The steps' layouts are what their names say (checked on the generated airframe's entries with
    the host library's checks: the shape kept where the step says, the rotor check refusing at the
    step's rotor), and the judge refuses a step whose event, or its argument, is missing, or came
    after the step's parameters were put back."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.cbind import Generated
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4 import direct

    gen = generated_for(load_airframe("s550-tuned"))
    g = Generated(gen)
    base = direct.airframe_params(gen)
    for step in direct.steps(gen):
        p = base | step.params
        layout = [[p[f"CA_ROTOR{i}_{k}"] for i in range(6)] for k in ("PX", "PY", "KM", "CT")]
        shape_ok = g.px4_check_geometry(*layout)[0] == 0
        assert shape_ok == (step.event != direct.SHAPE_EVENT), step.name
        if step.event == direct.ROTOR_EVENT:
            assert g.px4_check_rotors(*layout) == (-3, step.argument), step.name
        elif step.event == direct.OUTPUTS_EVENT:
            assert g.px4_check_rotors(*layout)[0] == 0 and p["PWM_MAIN_FUNC1"] == 102
    step = direct.steps(gen)[3]
    ran = [(step, 10.0, 11.0, True)]
    told = {"name": step.event, "time_boot_ms": 10_020, "arguments": "02"}
    assert not direct.judge(ran, [told])
    assert direct.judge([(step, 10.0, 11.0, False)], [told])  # told, but cleared before the hold's end
    assert direct.judge(ran, [told | {"arguments": "01"}])  # another motor
    assert direct.judge(ran, [told | {"time_boot_ms": 11_500}])  # after the step
    assert direct.judge(ran, [told | {"name": direct.ROTOR_EVENT}])
    assert direct.judge(ran, [])


@pytest.mark.parametrize("record", ["px4-sitl.json", "px4-sitl-s550-integral.json", "px4-sitl-s550-tuned-boot-1.json"])
def test_readme_px4_table_is_the_recorded_run(record):
    """docs/px4.md shows the figures of the recorded SITL runs, as `format_results` prints them."""
    from hexagen.verify.px4.sitl import format_results

    assert format_results(json.loads((ROOT / "docs" / record).read_text())) in (ROOT / "docs" / "px4.md").read_text()


BOOTS = 10
"""SIH boots of the current harness recorded of the airframe to fly (docs/px4-sitl-<airframe>-boot-N.json),
each judged, over which each criterion's spread is measured (at least ten; earlier boots are judged too)."""


def _records():
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4.sitl import FLY_AIRFRAME

    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{FLY_AIRFRAME}-boot-*.json"),
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    design = json.loads((generated_for(load_airframe(FLY_AIRFRAME)) / "design.json").read_text())
    return paths, [json.loads(p.read_text()) for p in paths], design


def test_recorded_boots_of_the_airframe_to_fly_each_meet_the_criteria():
    """At least BOOTS boots of FLY_AIRFRAME are recorded in docs/; each meets the tracking criteria
    (judge) and the control-effort ones (judge_effort: thrust and each torque against the design's
    prediction, the circle on the estimate against the stock cascade of the same boot); pooled over
    the boots its noise is within the stated multiples of the stock cascade's (pooled_effort);
    docs/px4.md's table is `hexagen px4 boots` of them, the design's predicted σ beside the measured."""
    from hexagen.verify.px4.sitl import current, format_boots, judge, judge_effort, pooled_effort

    paths, records, design = _records()
    assert len(current(records)) >= BOOTS, [p.name for p in paths]
    assert [int(p.stem.rsplit("-", 1)[1]) for p in paths] == list(range(1, len(paths) + 1))
    for p, rec in zip(paths, records, strict=True):
        wrench, limit = design["noise_prediction"]["wrench"], design["torque_limit_nm"]
        assert not judge(rec) + judge_effort(rec, wrench, limit), p.name
    assert pooled_effort(records, design["torque_limit_nm"]) == []
    assert format_boots(records, design["noise_prediction"]) in (ROOT / "docs" / "px4.md").read_text()


WIND_BOOTS = 3
"""Wind boots recorded of the airframe to fly (docs/px4-sitl-<airframe>-wind-N.json, `hexagen px4 sitl
--wind DEG --wind-seed N --wind-record`): three wind directions or gust seeds at least (issue 27)."""


def test_recorded_wind_boots_each_meet_the_criteria_and_the_table_is_current():
    """At least WIND_BOOTS wind boots of FLY_AIRFRAME are recorded, over at least three wind
    directions or seeds; each meets SIH's wind check and the paper's-case criteria (judge_record);
    docs/px4.md's table is `hexagen px4 winds` of them, the project's plant in the same weather beside."""
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.px4 import sih_wind
    from hexagen.verify.px4.sitl import FLY_AIRFRAME

    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{FLY_AIRFRAME}-wind-*.json"),
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    records = [json.loads(p.read_text()) for p in paths]
    assert len(records) >= WIND_BOOTS and len({(r["toward_deg"], r["seed"]) for r in records}) >= WIND_BOOTS
    for p, rec in zip(paths, records, strict=True):
        assert not sih_wind.judge_record(rec), p.name
    table = sih_wind.format_winds(records, plant=sih_wind.plant_figures(load_airframe(FLY_AIRFRAME)))
    assert table in (ROOT / "docs" / "px4.md").read_text(), table


def test_recorded_rotor_losses_each_pass_and_the_table_and_readme_are_current():
    """docs/px4-sih-rotor-losses.json's boots (two failure boots in the allocator route, one direct):
    at least three rotors of both spins in a hover and one on the circle, each boot judged as CI judges
    it (rotor_loss.judge_record), every hexagen loss beside a stock loss on its path; docs/px4.md's
    table is `hexagen px4 rotors` of them; the README's two ranges are the records' extremes."""
    from hexagen.verify.px4 import rotor_loss

    records = json.loads((ROOT / "docs" / "px4-sih-rotor-losses.json").read_text())
    assert {r["route"] for r in records} == {"allocator", "direct"}
    for rec in records:
        assert not rotor_loss.judge_record(rec), rec["ulog"]
    hexa = [x for r in records for x in r["losses"] if x["who"] == "hexagen"]
    stock = [x for r in records for x in r["losses"] if x["who"] == "stock"]
    spin = {1: "cw", 2: "ccw", 3: "cw", 4: "ccw"}  # the generated s550-tuned airframe's Motors 1-4 (CA_ROTORn_KM signs)
    hover = {x["motor"] for x in hexa if x["path"] == "hover" and x.get("reported", True)}
    assert any(not x.get("reported", True) for x in hexa), "no loss with the report withheld recorded (step 4f)"
    assert len(hover) >= 3 and {spin[m] for m in hover} == {"cw", "ccw"}
    assert any(x["path"] == "circle" for x in hexa)
    assert all(any(y["path"] == x["path"] for y in stock) for x in hexa)
    table = rotor_loss.format_records(records)
    assert table in (ROOT / "docs" / "px4.md").read_text(), table
    readme = (ROOT / "README.md").read_text()
    for who in (hexa, stock):
        lo, hi = min(x["pushed_m"] for x in who), max(x["pushed_m"] for x in who)
        assert f"{lo:.2f}-{hi:.2f} m" in " ".join(readme.split()), (lo, hi)


def test_a_rotor_record_is_refused_just_past_each_rule():
    """rotor_loss.judge_record passes a record just inside each rule and refuses one just past it:
    hexagen pushed farther than the least of the stock's losses on its path (another path's does not
    count), a tilt past 30 deg, a rule the ULog judged broken."""
    from hexagen.verify.px4 import rotor_loss

    def rec(pushed=0.5, tilt=29.9, why=(), circle_stock=0.1):
        losses = [{"who": "hexagen", "motor": 1, "path": "hover", "pushed_m": pushed, "tilt_deg": tilt, "turn_deg": 3},
                  {"who": "stock", "motor": 1, "path": "hover", "pushed_m": 2.0, "tilt_deg": 15, "turn_deg": 50},
                  {"who": "stock", "motor": 2, "path": "hover", "pushed_m": 1.0, "tilt_deg": 15, "turn_deg": 50},
                  {"who": "stock", "motor": 2, "path": "circle", "pushed_m": circle_stock, "tilt_deg": 15,
                   "turn_deg": 50}]
        return {"ulog": "x.ulg", "route": "allocator", "why": list(why), "losses": losses}

    assert rotor_loss.judge_record(rec(pushed=0.99)) == []
    for bad, words in ((dict(pushed=1.01), "pushed 1.01 m > 1.00 m"), (dict(tilt=30.1), "tilt 30.1"),
                       (dict(why=["the mode was left"]), "the mode was left")):
        why = rotor_loss.judge_record(rec(**bad))
        assert len(why) == 1 and words in why[0], (bad, why)
    # without a stock loss on its path: issue 26's figure
    r = rec(pushed=1.39)
    r["losses"] = r["losses"][:1]
    assert rotor_loss.judge_record(r) == []
    r["losses"][0]["pushed_m"] = 1.41
    assert rotor_loss.judge_record(r)


def test_an_honest_boot_passes_with_the_stated_probability():
    """From the spread of each criterion over the recorded boots, an honest boot fails none with
    probability at least CI_PASS_TARGET; docs/px4.md's spread table is `hexagen px4 boots`'s."""
    from hexagen.verify.px4.sitl import CI_PASS_TARGET, ci_pass_probability, format_spread

    _, records, design = _records()
    assert ci_pass_probability(records, design) >= CI_PASS_TARGET
    assert format_spread(records, design) in (ROOT / "docs" / "px4.md").read_text()


def test_failure_probability_is_calibrated():
    """Spread.p_fail is a prediction: for boots drawn from one log-normal margin, the probability it
    gives that one more boot exceeds a limit placed at that boot's own margin is uniform on (0, 1)
    (the probability integral transform of Student's t, exact for normal draws). Checked on 4,000
    seeded draws of 5 boots: the share below 1 %, 5 % and 50 % within binomial tolerance. A normal
    tail in place of Student's, or the new boot's own variance left out, gives too many small ones."""
    import numpy as np

    from hexagen.verify.px4.sitl import Spread

    rng = np.random.default_rng(7)
    n, trials = 5, 4000
    ps = []
    for _ in range(trials):
        x = rng.normal(-0.3, 0.1, n + 1)
        ps.append(Spread("c", tuple(np.exp(x[:n] - x[n]))).p_fail)  # limit = the new boot's value
    ps = np.asarray(ps)
    for q in (0.01, 0.05, 0.5):
        tol = 4 * np.sqrt(q * (1 - q) / trials)
        assert abs(np.mean(ps < q) - q) <= tol, (q, np.mean(ps < q))


def test_spread_and_pooled_judges_refuse():
    """A criterion whose margins crowd its limit has a high failure probability, one far below it a
    tiny one; the pooled comparison refuses hexagen's noise just above 1.5 x (thrust) or 2 x (torque)
    the stock's mean, and passes it just below."""
    import copy

    from hexagen.verify.px4.sitl import Spread, pooled_effort

    assert Spread("c", (0.9, 0.95, 1.0, 0.97, 0.93)).p_fail > 0.1
    assert Spread("c", (0.3, 0.32, 0.31, 0.29, 0.3)).p_fail < 1e-4
    rec = json.loads((ROOT / "docs" / "px4-sitl-s550-tuned-boot-1.json").read_text())

    def pooled(thrust_ratio, torque_ratio):
        r = copy.deepcopy(rec)
        ekf = next(x for x in r if x["controller"] == "hexagen" and not x["ground_truth"])
        stock = next(x for x in r if x["controller"] == "stock")
        ekf["thrust_std_n"] = thrust_ratio * stock["thrust_std_n"]
        ekf["torque_std_nm"] = [torque_ratio * stock["torque_std_nm"][0], 0.0, 0.0]
        return pooled_effort([r, r], [4.0, 4.8, 0.4])

    assert pooled(1.49, 1.99) == []
    assert "thrust" in " ".join(pooled(1.51, 1.0))
    assert "torque x" in " ".join(pooled(1.0, 2.01))


def test_readme_size_table_is_the_boards_built():
    """docs/px4.md's flash table is `hexagen px4 size` of the NuttX boards built in the tree (CI
    builds fmu-v6x's multicopter variant).
    hexagen's own share (its symbols in the ELF) is compiled from the same sources
    by the same compiler and is checked exactly; the firmware's total within 4 KB (0.2 % of the
    flash), since PX4's build embeds its tree's git state and paths."""
    import re

    from conftest import unavailable
    from hexagen.verify.px4.sitl import firmware_size

    tree = px4_tree()
    text = (ROOT / "docs" / "px4.md").read_text()
    rows = dict(re.findall(r"^\| `(px4_\S+)` \| (.*)$", text, re.M))
    assert {"px4_fmu-v6x_multicopter"} <= set(rows)
    built = [b for b in sorted(rows) if any((tree / "build" / b).glob("*.elf"))]
    if not built:
        unavailable("a NuttX board built in the PX4 tree", "hexagen px4 build --board px4_fmu-v6x_multicopter")
    for board in built:
        size = firmware_size(tree, board)
        region, used, _, module_flash, module_ram = re.match(
            r"(\w+) ([\d,]+) B of ([\d,]+) KB \(\S+ %\) \| ([\d,]+) B \| ([\d,]+) B \|", rows[board]).groups()
        assert region == size.flash_region
        assert abs(int(used.replace(",", "")) - size.flash_used) <= 4096, (board, size.row())
        assert (int(module_flash.replace(",", "")), int(module_ram.replace(",", ""))) == (size.module_flash,
                                                                                         size.module_ram), size.row()


def test_effort_criteria_refuse_each_excess():
    """judge_effort on a recorded boot altered one figure at a time: hexagen's thrust σ at and just
    above 1.25 x the prediction; a torque axis above the larger of 1.25 x its prediction and 2 % of
    its limit (x: the floor binds, y: the prediction); the circle on the estimate above 0.7 x."""
    import copy

    from hexagen.verify.px4.sitl import judge_effort

    rec = json.loads((ROOT / "docs" / "px4-sitl-s550-tuned-boot-1.json").read_text())
    limit = [4.0, 4.8, 0.4]  # N m: the floor is 0.08 / 0.096 / 0.008
    pred = {"thrust_std_n": 0.5, "torque_std_nm": [0.05, 0.1, 0.004]}  # 1.25 x: 0.625 N; 0.0625 / 0.125 / 0.005

    def altered(**kw):
        r = copy.deepcopy(rec)
        ekf = next(x for x in r if x["controller"] == "hexagen" and not x["ground_truth"])
        stock = next(x for x in r if x["controller"] == "stock")
        ekf.update({"thrust_std_n": 0.25, "torque_std_nm": [0.0, 0.0, 0.0],
                    "circle_rms_xy_estimate": 0.5 * stock["circle_rms_xy_estimate"]})
        for k, f in kw.items():
            ekf[k] = f(stock)
        return judge_effort(r, pred, limit)

    assert altered() == []
    assert altered(thrust_std_n=lambda s: 0.625) == []
    assert "thrust" in " ".join(altered(thrust_std_n=lambda s: 0.6251))
    assert altered(torque_std_nm=lambda s: [0.08, 0.1249, 0.0079]) == []
    assert "torque x" in " ".join(altered(torque_std_nm=lambda s: [0.0801, 0.0, 0.0]))
    assert "torque y" in " ".join(altered(torque_std_nm=lambda s: [0.0, 0.1251, 0.0]))
    assert "torque z" in " ".join(altered(torque_std_nm=lambda s: [0.0, 0.0, 0.0081]))
    assert "estimate" in " ".join(altered(circle_rms_xy_estimate=lambda s: 0.71 * s["circle_rms_xy_estimate"]))


def _fake_px4(tmp_path, rate: Fraction):
    """A PX4 tree whose `px4` is a stand-in: it gets ready at once, and its clock (the test relay's
    `clock` verb) runs at `rate` x wall time, as a loaded machine's SIH may; `param` calls are kept."""
    import stat

    bindir = tmp_path / "build/px4_sitl_default/bin"
    root = tmp_path / "build/px4_sitl_default/rootfs"
    bindir.mkdir(parents=True)
    root.mkdir()
    # the build's etc/ (PX4 links it into rootfs/ only when it first runs: a fresh build has no rootfs/etc)
    (root.parent / "etc/init.d-posix/airframes").mkdir(parents=True)
    (root.parent / "etc/init.d-posix/airframes/7900_hexagen_fake").write_text("")
    scripts = {
        # its clock's origin written (whole, by a rename) before it says it is ready
        "px4": "#!/bin/sh\ndate +%s%N > clock0.tmp && mv clock0.tmp clock0\n"
               "echo $$ > px4.pid\necho \"factor=${PX4_SIM_SPEED_FACTOR:-none}\"\n"
               "echo \"model=$PX4_SIM_MODEL out=${PX4_PARAM_HEXA_OUT_MODE:-none}\"\necho 'Ready for takeoff'\n"
               "echo 'INFO [logger] Opened full log file: ./log/2026-12-21/fake.ulg'\nexec sleep 60\n",
        # a shell's clock, not a Python's: a few ms per read even on a loaded machine, where a Python
        # start can take longer than the waits the test tells apart
        "px4-hexa_sitl_relay": "#!/bin/sh\nnow=$(date +%s%N)\n"
                               f"echo \"clock: $(( (now - $(cat clock0)) * {rate.numerator} / {rate.denominator}"
                               " / 1000 ))\"\n",
        "px4-param": "#!/bin/sh\necho \"$@\" >> params.log\n",
        "px4-logger": "#!/bin/sh\n",
        "px4-shutdown": "#!/bin/sh\nkill $(cat px4.pid)\n",
    }
    for name, text in scripts.items():
        (bindir / name).write_text(text)
        (bindir / name).chmod(stat.S_IRWXU)
    return tmp_path, root


def test_session_waits_in_simulated_time(tmp_path):
    """SIHSession at speed factor 2 on a PX4 whose clock runs at half of wall time (a machine that
    cannot keep up): `sleep(0.6)` returns once 0.6 s of PX4's clock have passed (1.2 s of wall time,
    not the 0.3 s the asked factor would suggest); PX4 got PX4_SIM_SPEED_FACTOR, the link-loss
    timeouts PX4's rcS scales by it are reset to PX4's defaults before the setup's parameters, and
    the achieved factor is about 0.5."""
    import time

    from hexagen.verify.px4.sitl import LOSS_TIMEOUTS, SIHSession, SIHSetup

    tree, root = _fake_px4(tmp_path, rate=Fraction(1, 2))
    console = tmp_path / "console.log"
    setup = SIHSetup({"SIH_MASS": 1.5}, boot_params={"HEXA_OUT_MODE": 1})
    with SIHSession(tree, setup, console=console, speed=2) as px4:
        c0 = px4.clock()
        t0 = time.monotonic()  # after the clock's read and ended before the next: the reads' time is not the wait's
        px4.sleep(0.6)
        waited, advanced = time.monotonic() - t0, px4.clock() - c0
    assert advanced >= 0.6 and waited >= 1.1, (advanced, waited)
    assert "factor=2" in console.read_text()
    # the generated airframe's SITL wrapper booted, the start-time parameter given before the modules
    assert "model=hexagen_fake out=1" in console.read_text()
    calls = (root / "params.log").read_text().splitlines()
    assert calls[0].split() == ["reset", *LOSS_TIMEOUTS] and calls[1].startswith("set SIH_MASS"), calls
    assert 0.35 < px4.achieved < 0.6, px4.achieved
    assert px4.ulog == root / "log/2026-12-21/fake.ulg"


def test_speed_factor_is_checked():
    from hexagen.verify.px4.sitl import PX4Error, sih_speed

    assert sih_speed(2) == 2.0
    for bad in (0.5, 11, float("nan")):
        with pytest.raises(PX4Error, match="speed factor"):
            sih_speed(bad)


def _flown_log(left=False, far_m=1.0, tilt_deg=20.0, event_s=0.01, motor=1, mixer_s=0.02, lands=True):
    """A direct-route log around the rotor step, written from judge_rotor_flown's rules: the rotor
    stops at 10 s in hexagen's mode (External 1 = nav_state 23), the landing starts at 20 s and the
    land detector lands it at 35 s (if `lands`); the vehicle moves `far_m` north at most and tilts
    `tilt_deg` at most, both peaking 1 s after the stop; the ground station is told after `event_s`
    with `motor`, the five-rotor mixer logged running after `mixer_s`; `left`: the mode is left (to
    Hold, 4) at 12 s."""
    import numpy as np

    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.failsafe import NAV_EXTERNAL1, Log

    us = 1_000_000
    t = np.arange(0, 40 * us, 20_000)
    nav = np.full(t.size, NAV_EXTERNAL1)
    if left:
        nav = np.where(t > 12 * us, 4, nav)
    status = {"timestamp": t, "nav_state": nav}
    bump = np.sin(np.pi * np.clip((t - 10 * us) / (2 * us), 0, 1))
    gt = {"timestamp": t, "x": far_m * bump, "y": np.zeros(t.size), "z": np.full(t.size, -10.0)}
    half = np.radians(tilt_deg * bump) / 2
    zero = np.zeros(t.size)
    att = {"timestamp": t, "q[0]": np.cos(half), "q[1]": np.sin(half), "q[2]": zero, "q[3]": zero}
    land = {"timestamp": t, "landed": ((t >= 35 * us) & lands).astype(int)}
    hexa = {"timestamp": t, "lost_channel": np.where(t >= 10 * us + mixer_s * us, 1, 0)}
    events = [{"name": rotor_loss.FLOWN_EVENT, "id": 1, "time_boot_ms": int(10_000 + 1000 * event_s),
               "arguments": f"{motor:02x}"}]
    loss = rotor_loss.Loss("hexagen", 1)
    marks = [(10 * us, f"INFO [hexa_sitl_relay] {rotor_loss.mark_off(loss)}"),
             (20 * us, f"INFO [hexa_sitl_relay] {rotor_loss.mark_land(loss)}")]
    return Log(status, hexa, None, None, None, att, land, marks, local_gt=gt, events=events)


def test_the_rotor_flown_judge_refuses_each_rule_just_past_its_limit():
    """rotor_loss.judge_flown passes a log just inside each rule and refuses one just past it: the
    event late or naming another motor, the mode left (a hand-back), the five-rotor mixer not logged
    within 0.5 s, pushed more than 1.4 m off the reference (or farther than the boot's stock loss), a
    tilt past 30 deg, no landing."""
    from hexagen.verify.px4 import rotor_loss

    loss = rotor_loss.Loss("hexagen", 1)
    assert rotor_loss.judge_flown(_flown_log(far_m=1.39, tilt_deg=29.5, event_s=0.45, mixer_s=0.45), loss) == []
    for bad, words in ((dict(event_s=0.6), "no hexa_robust_control_rotor_flown"),
                       (dict(motor=2), "did not name Motor 1"), (dict(left=True), "left hexagen's mode"),
                       (dict(mixer_s=0.6), "did not run within 0.5 s"), (dict(far_m=1.45), "pushed 1.45 m"),
                       (dict(tilt_deg=31.0), "tilt 31 deg"), (dict(lands=False), "not down")):
        why = rotor_loss.judge_flown(_flown_log(**bad), loss)
        assert len(why) == 1 and words in why[0], (bad, why)
    # against the boot's stock loss: no farther than the stock went
    assert rotor_loss.judge_flown(_flown_log(far_m=0.49), loss, stock_far=0.5) == []
    why = rotor_loss.judge_flown(_flown_log(far_m=0.51), loss, stock_far=0.5)
    assert len(why) == 1 and "this boot's stock" in why[0], why


def test_pushed_off_the_reference_is_measured_against_a_moving_reference():
    """rotor_loss.pushed_off on the circle: a vehicle that follows its moving reference with a constant
    offset (EKF2's bias: the setpoint is in the estimate's frame) was pushed nowhere; one that falls
    behind by d, or is pushed d sideways, was pushed d; with no setpoint logged, the distance from
    where it was (a hover). Expected values from the geometry, not from the function."""
    import numpy as np

    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.failsafe import Log

    t = np.arange(0, 10_000_000, 10_000)
    w, r = 0.09, 4.0
    ref = {"timestamp": t, "position[0]": r * np.sin(w * t * 1e-6), "position[1]": r * np.cos(w * t * 1e-6) - r}
    bump = np.sin(np.pi * t / t[-1])  # 0 at both ends, 1 midway

    def log(dx, dy, setpoints=True):
        gt = {"timestamp": t, "x": ref["position[0]"] + 0.6 + dx, "y": ref["position[1]"] - 0.3 + dy}
        return Log({}, {}, None, None, None, {}, {}, [], local_gt=gt, setpoints=ref if setpoints else None)

    assert rotor_loss.pushed_off(log(0 * t, 0 * t), 0, t[-1]) < 1e-9
    assert abs(rotor_loss.pushed_off(log(0.8 * bump, 0 * t), 0, t[-1]) - 0.8) < 1e-3
    assert abs(rotor_loss.pushed_off(log(0.3 * bump, 0.4 * bump), 0, t[-1]) - 0.5) < 1e-3
    # NaN setpoints (a landing's altitude-only setpoint) are passed over, the last held one stands
    nan_ref = dict(ref, **{"position[0]": np.where(t > 5_000_000, np.nan, ref["position[0]"])})
    still = {"timestamp": t, **{k: np.full(t.size, ref[f"position[{i}]"][500]) for i, k in enumerate("xy")}}
    held = Log({}, {}, None, None, None, {}, {}, [], local_gt=still, setpoints=nan_ref)
    assert rotor_loss.pushed_off(held, 5_000_000, t[-1]) < 1e-9
    # no setpoints: a hover's distance from where the rotor stopped (a quarter circle's chord)
    assert abs(rotor_loss.pushed_off(log(0 * t, 0 * t, setpoints=False), 0, t[-1])
               - float(np.max(np.hypot(ref["position[0]"] - ref["position[0]"][0],
                                       ref["position[1]"] - ref["position[1]"][0])))) < 1e-9


def test_hexagen_is_judged_against_the_least_the_stock_was_pushed_on_the_same_path():
    """rotor_loss.judge: hexagen's hover loss against the stock's hover losses (the least of them), not
    against the circle's; the stock's losses are not judged on deviation, only on landing."""
    import dataclasses
    import unittest.mock as mock

    from hexagen.verify.px4 import rotor_loss
    from hexagen.verify.px4.rotor_loss import Loss

    base = _flown_log(far_m=0.6)
    marks = list(base.messages)
    for loss in (Loss("stock", 2), Loss("stock", 3), Loss("stock", 2, "circle")):
        marks += [(10_000_000, f"INFO {rotor_loss.mark_off(loss)}"), (20_000_000, f"INFO {rotor_loss.mark_land(loss)}")]
    log = dataclasses.replace(base, messages=marks)
    got = {}

    def figures(_log, loss):
        return got[loss]

    losses = (Loss("hexagen", 1), Loss("stock", 2), Loss("stock", 3), Loss("stock", 2, "circle"))
    with mock.patch.object(rotor_loss, "figures", figures):
        got.update({losses[0]: (0.6, 10.0, 5.0), losses[1]: (0.65, 14.0, 40.0), losses[2]: (2.0, 15.0, 40.0),
                    losses[3]: (0.1, 9.0, 30.0)})
        assert rotor_loss.judge(log, losses)[0] == []
        got[losses[1]] = (0.55, 14.0, 40.0)
        why, lines = rotor_loss.judge(log, losses)
        assert len(why) == 1 and "max 0.55 m, this boot's stock" in why[0], why
        assert len(lines) == 4
