"""Citations stay inside the project: every "erratum N" names an item of docs/design.md's
numbered list, and nothing cites a file outside the repository."""

import re
import subprocess

import pytest

from conftest import ROOT, figures_close

DESIGN = ROOT / "docs" / "design.md"
TEXT_SUFFIXES = {".py", ".j2", ".toml", ".md", ".c", ".h", ".txt", ".cfg", ""}


def _tracked_text_files():
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in out.splitlines():
        p = ROOT / rel
        if p.suffix in TEXT_SUFFIXES and p.is_file() and not rel.startswith("generated/design.json"):
            yield rel, p.read_text(encoding="utf-8", errors="replace")


def defined_errata() -> set[int]:
    """Numbers of the items of section 4 ("Reading the paper: corrections") of docs/design.md."""
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("## 4.", 1)[1].split("\n## ", 1)[0]
    return {int(n) for n in re.findall(r"^(\d+)\. \*\*", section, flags=re.M)}


def test_design_notes_define_the_errata():
    assert defined_errata() == set(range(1, 12))


def test_every_erratum_cited_is_defined():
    defined = defined_errata()
    cited = []
    for rel, text in _tracked_text_files():
        if rel == "docs/design.md" or rel == "tests/test_docs.py":
            continue
        for m in re.finditer(r"errat(?:um|a)((?:\s*(?:\d+|,|and))+)", text, flags=re.I):
            for n in re.findall(r"\d+", m.group(1)):
                cited.append((rel, int(n)))
    assert cited, "the code cites the corrections; the pattern must find them"
    bad = [(rel, n) for rel, n in cited if n not in defined]
    assert not bad, bad


def test_nothing_cites_a_file_outside_the_project():
    """Only CI's script may use the workplace's shared folder (it unpacks PX4's snapshot from there
    when it exists); nothing else names a file outside the project."""
    bad = []
    for rel, text in _tracked_text_files():
        if rel == "tests/test_docs.py":
            continue
        for pat in (r"(?<!docs/)\bDESIGN\.md", r"\.\./shared", r"/work/", r"STYLE\.md"):
            if pat == r"\.\./shared" and rel.startswith(".ci/"):
                continue
            if re.search(pat, text):
                bad.append((rel, pat))
    assert not bad, bad


def _scenario_row(text: str, scenario: str, airframe: str) -> list[str]:
    """The cells of docs/verification.md's scenario table row (`hexagen scenarios --markdown`, which
    tests/test_scenarios.py checks against a fresh run) of `scenario` on `airframe`."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[:2] == [f"`{scenario}`", f"`{airframe}`"]:
            return cells
    raise AssertionError(f"docs/verification.md: no scenario row {scenario} on {airframe}")


def _cm(cell: str, which: int = 0) -> float:
    return float(re.findall(r"([\d.]+) cm", cell)[which])


def test_verification_prose_figures_are_the_scenario_table():
    """The figures docs/verification.md's prose quotes from its scenario table, at the prose's
    precision: the paper's law's circle lag (flight-circle on s550) and its offset in the steady wind,
    the altitude offset of a mass ±20 %, s550-integral's gusty circle (mean and worst over the seeds),
    the position error limit's tilt (position-step)."""
    text = (ROOT / "docs" / "verification.md").read_text()
    prose = " ".join(text.split())
    lag = re.search(r"it lags the circle by ~(\d+) cm", prose)
    mass = re.search(r"an altitude offset \(([\d.]+) cm for ±20 %", prose)
    gusts = re.search(r"in the paper's gusty wind to ([\d.]+) cm mean over (\w+) gust seeds \(([\d.]+) cm worst", prose)
    tilt = re.search(r"\(and the 20 m step of `position-step`\) with ~(\d+)° of tilt", prose)
    steady = re.search(r"\(`wind-steady`, no integral action: about (\d+) m downwind\)", prose)
    assert lag and mass and gusts and tilt and steady, "docs/verification.md: a sentence quoting the table is gone"
    assert int(steady.group(1)) == round(_cm(_scenario_row(text, "wind-steady", "s550")[2]) / 100)
    assert int(lag.group(1)) == round(_cm(_scenario_row(text, "flight-circle", "s550")[2]))
    for scenario in ("mass-plus-20", "mass-minus-20"):
        assert mass.group(1) == f"{_cm(_scenario_row(text, scenario, 's550')[3]):.1f}", scenario
    row = _scenario_row(text, "wind-gusts", "s550-integral")
    assert (gusts.group(1), gusts.group(3)) == (f"{_cm(row[2]):.1f}", f"{_cm(row[2], 1):.1f}")
    assert gusts.group(2) == "five" and "5 seeds" in row[5]
    tilt_deg = float(_scenario_row(text, "position-step", "s550-integral")[4].rstrip("°"))
    assert abs(tilt_deg - int(tilt.group(1))) <= 0.5


def _prose(name: str) -> str:
    """docs/`name`, its lines joined (a sentence may wrap anywhere)."""
    return " ".join((ROOT / "docs" / name).read_text().split())


def _groups(text: str, pattern: str, where: str) -> list[str]:
    m = re.search(pattern, text)
    assert m, f"{where}: no match for {pattern!r}"
    return list(m.groups())


def test_design_notes_design_figures_are_the_designs():
    """docs/design.md's figures computed by `hexagen design` and tune's helpers: the linear law's
    tilt on the 4 m error, the lag's share of the thrust σ, SIH's over-prediction, γ_T against γ_max
    and the coarse grid, the far step and wind tilt per metre, the tuned file's γ₁ and changes."""
    import dataclasses
    import math
    import tomllib

    from hexagen.codegen.design import build_design, clipped_step
    from hexagen.codegen.riccati import guarantee_range
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.campaign import tune as T
    from hexagen.verify.flight.scenarios import load_scenarios

    text = _prose("design.md")
    af = load_airframe("model/airframes/s550-integral.toml")
    d = build_design(af)
    (linear,) = _groups(text, r"than 70° of tilt \(s550-integral's linear loops: over (\d+)°\)", "design.md")
    peaks = [math.degrees(4.0 * clipped_step(d.subsystem(n), 1.0, 0.0)["peak_angle"]) for n in ("theta", "phi")]
    assert min(peaks) > int(linear) > 70, peaks
    (low,) = _groups(text, r"without the lag the thrust σ of `s550-integral` comes out (\d+) % low", "design.md")
    lagless = build_design(dataclasses.replace(af, time_constant=0.0)).noise_prediction["wrench"]["thrust_std_n"]
    assert int(low) == round(100 * (1 - lagless / d.noise_prediction["wrench"]["thrust_std_n"]))
    pred = [float(x) for x in _groups(text, r"torque σ ([\d.]+) / ([\d.]+) / [\d.]+ N m, where", "design.md")]
    meas = [float(x) for x in _groups(text, r"measured [\d.]+ N and ([\d.]+) / ([\d.]+) / [\d.]+ N m", "design.md")]
    over = [int(x) for x in _groups(text, r"over-predicted by (\d+) % and (\d+) %", "design.md")]
    assert over == [round(100 * (p / m - 1)) for p, m in zip(pred, meas, strict=True)]

    g_t, g_max = _groups(text, r"for s550-integral's x-θ and y-φ γ_T is ([\d.]+) while γ_max is (\d+), and in each "
                               r"of its subsystems γ_T is below the coarse grid's first step", "design.md")
    for s in d.subsystems:
        th = s.theorem1
        t = guarantee_range(th["lambda_min_Q"], th["lambda_max_BPB"], th["norm_L"])
        assert t < T.GAMMA_MARGIN * s.gamma_max / T.GAMMA_POINTS, s.name
        if s.name in ("theta", "phi"):
            assert (g_t, g_max) == (f"{t:.1f}", f"{s.gamma_max:.0f}"), s.name
    tilt_x, tilt_y = _groups(text, r"\(s550-integral: ([\d.]+) and ([\d.]+)°/m;", "design.md")
    per_m = [math.degrees(T.far_step_tilt(af, d.subsystem(n), d.A_continuous, d.B_continuous,
                                          d.subsystem(n).robust_gain)) for n in ("theta", "phi")]
    assert (tilt_x, tilt_y) == tuple(f"{v:.1f}" for v in per_m)
    wind, speed = _groups(text, r"against the weight: ([\d.]+)° at ([\d.]+) m/s\)", "design.md")
    assert (wind, float(speed)) == (f"{T.wind_tilt_deg(af):.1f}", load_scenarios()["wind-gusts"].wind_mean)

    tuned_path = ROOT / "model" / "airframes" / "s550-tuned.toml"
    tuned = load_airframe(str(tuned_path))
    raw, parent = tomllib.loads(tuned_path.read_text()), tomllib.loads(
        (ROOT / "model" / "airframes" / "s550-integral.toml").read_text())
    zq, zg0, zg1, pq, pg0, pg1 = _groups(text, r"It softens z \(Q x ([\d.]+), γ ([\d.]+) -> ([\d.]+)\) and ψ "
                                               r"\(Q x ([\d.]+), γ ([\d.]+) -> ([\d.]+)\)", "design.md")
    for sub, q, g0, g1 in (("z", zq, zg0, zg1), ("psi", pq, pg0, pg1)):
        new, old = raw["controller"][sub], parent["controller"][sub]
        assert [float(q) * v for v in old["Q"]] == pytest.approx(new["Q"]), sub
        assert (g0, g1) == (f"{old['gamma']:.3g}", f"{new['gamma']:.2g}"), sub
    old_l, new_l, step, wind2, held = _groups(
        text, r"lowers the position error limit from ([\d.]+) to ([\d.]+) m \(([\d.]+)° of far step at the corners "
              r"plus ([\d.]+)° of wind, ([\d.]+)° held by the limited error\)", "design.md")
    assert (float(old_l), float(new_l)) == (af.position_error_limit, tuned.position_error_limit)
    comment = (f"the far step tilts {step} deg at the campaign's corners, plus {wind2} deg for the wind-gusts wind, "
               f"below max_tilt_deg; the limited error holds {held} deg")
    assert comment in tuned_path.read_text() and wind2 == wind
    assert f"{tuned.position_error_limit * max(per_m):.1f}" == step
    td = build_design(tuned)
    held_deg = min(td.position_error_step[n]["holding_tilt_deg"] for n in ("theta", "phi"))
    assert held == f"{held_deg:.1f}"
    g1 = _groups(text, r"γ₁ ([\d.]+), ([\d.]+), ([\d.]+), ([\d.]+) for z, ψ, x-θ, y-φ", "design.md")
    assert g1 == [f"{td.subsystem(n).theorem1['gamma1_max']:.1f}" for n in ("z", "psi", "theta", "phi")]
    assert [d.subsystem(n).theorem1["gamma1_max"] for n in ("z", "psi")] == [0.0, 0.0]  # "had none"
    (budget,) = _groups(text, r"`hexagen tune --airframe F --budget (\S+) --out G`", "design.md")
    assert f"--budget {budget}`" in tuned_path.read_text()


def test_design_notes_flight_figures_are_the_tables():
    """docs/design.md's flown figures are docs/verification.md's scenario table and docs/campaigns.md's
    campaign results: s550-tuned in wind-gusts, the rotor losses on s550-tuned, the rotor-loss and
    circle-gusts-tuned campaigns."""
    import math

    text = _prose("design.md")
    table = (ROOT / "docs" / "verification.md").read_text()
    campaigns = (ROOT / "docs" / "campaigns.md").read_text()
    mean, worst = _groups(text, r"`wind-gusts` holds it to ([\d.]+) cm mean, ([\d.]+) cm worst", "design.md")
    row = _scenario_row(table, "wind-gusts", "s550-tuned")
    assert (mean, worst) == (f"{_cm(row[2]):.1f}", f"{_cm(row[2], 1):.1f}")
    cm, deg = (int(x) for x in _groups(text, r"stay within (\d+) cm and (\d+)° on `s550-tuned`", "design.md"))
    rows = [_scenario_row(table, s, "s550-tuned") for s in ("rotor-loss-hover", "rotor-loss-circle-wind")]
    largest = max(float(re.search(r"largest xy error ([\d.]+) cm", r[5]).group(1)) for r in rows)
    tilt = max(float(r[4].rstrip("°")) for r in rows)
    assert (cm, deg) == (math.ceil(largest), math.ceil(tilt)), (largest, tilt)  # the worst, rounded up

    def rate(name):
        part = campaigns.split(f"<!-- campaign {name} -->", 1)[1]
        return re.search(r"\*\*Success rate ([\d.]+) %\*\* \((\d+) of (\d+)\)", part).groups()

    (flights,) = _groups(text, r"succeeds in every one of its (\d+) flights", "design.md")
    got, of = rate("rotor-loss")[1:]
    assert got == of == flights
    (both,) = _groups(text, r"with both rules the campaign succeeds in ([\d.]+) % of its flights", "design.md")
    assert both == rate("circle-gusts-tuned")[0]


def test_airframes_guide_figures_are_the_tables_and_the_records():
    """docs/airframes.md's figures: the paper's law's offsets (metres in the wind, centimetres for a
    mass ±20 %) and s550-integral's gusts (centimetres) and far step (~20°) from docs/verification.md's
    table; s550-integral's thrust noise against the stock cascade's in its recorded SIH boot; the
    noise table's anisotropy; the example error's γ_max."""
    import json

    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import AirframeError, load_airframe
    from hexagen.verify.px4 import sitl

    text = _prose("airframes.md")
    table = (ROOT / "docs" / "verification.md").read_text()
    assert re.search(r"leaves a steady error \(metres in a 5\.9 m/s wind once rotor drag is modelled, centimetres "
                     r"of altitude for ±20 % mass\)", text)
    assert _cm(_scenario_row(table, "wind-steady", "s550")[2]) >= 100
    for scenario in ("mass-plus-20", "mass-minus-20"):
        assert 1 <= _cm(_scenario_row(table, scenario, "s550")[3]) < 100, scenario
    assert "gusty 5.9 m/s wind to centimetres where the paper's law is blown metres away" in text
    assert 1 <= _cm(_scenario_row(table, "wind-gusts", "s550-integral")[2], 1) < 100
    assert _cm(_scenario_row(table, "wind-gusts", "s550")[2]) >= 100
    (near,) = _groups(text, r"a 20 m step\) near (\d+)°", "airframes.md")
    assert round(float(_scenario_row(table, "position-step", "s550-integral")[4].rstrip("°")), -1) == int(near)
    (times,) = _groups(text, r"estimate's noise into (\d+) times the stock cascade's thrust noise \(its recorded SIH "
                             r"boot\)", "airframes.md")
    by = sitl._by(json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text()))
    assert int(times) == round(by[("hexagen", False)].thrust_std_n / by[("stock", False)].thrust_std_n)
    (ratio,) = _groups(text, r"the lateral velocity error is ([\d.]+) times the forward one", "airframes.md")
    for name in ("s550-integral", "s550-tuned"):
        v = load_airframe(f"model/airframes/{name}.toml").noise["velocity_std"]
        assert ratio == f"{v[1] / v[0]:.1f}", name

    example = re.search(r"error: model/airframes/my\.toml: controller\.psi\.gamma: must be < gamma_max = ([\d.]+) "
                        r"\(A \+ B\(K - gamma L\) is not Schur beyond it\), got 50", text)
    assert example, "docs/airframes.md: the example error is gone"
    src = (ROOT / "model" / "airframes" / "s550.toml").read_text()
    assert src.count("\ngamma = 11.93\n") == 1, "s550.toml: the psi gamma the example replaces"
    broken = src.replace("\ngamma = 11.93\n", "\ngamma = 50\n")
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "my.toml"
        path.write_text(broken)
        try:
            build_design(load_airframe(str(path)))
        except AirframeError as e:
            message = str(e)
        else:
            raise AssertionError("a psi gamma of 50 was accepted")
    assert f"gamma_max = {example.group(1)} " in message, message
    assert float(example.group(1)) == pytest.approx(build_design(load_airframe("s550")).subsystem("psi").gamma_max,
                                                    rel=1e-5)


def test_c_api_guide_tolerances_are_the_codes():
    """docs/c-api.md's PX4 check tolerances are codegen/px4.py's constants."""
    from hexagen.codegen import px4

    text = _prose("c-api.md")
    (shape,) = _groups(text, r"`HEXA_PX4_SHAPE_TOLERANCE` \((\d+) %\)", "c-api.md")
    rotor, units = _groups(text, r"`HEXA_PX4_ROTOR_TOLERANCE` \(([\d.]+)\) .*? within (\d+) % of 1", "c-api.md")
    assert float(shape) / 100 == px4.SHAPE_TOLERANCE
    assert float(rotor) == px4.ROTOR_TOLERANCE == float(units) / 100


def _envelope_row(text: str, manoeuvre: str, flown: str | None = None) -> list[str]:
    """The cells of a docs/envelope.md table row: the plant's (`flown` shaped or law alone; the table
    test_docs_table_is_what_hexagen_envelope_prints flies again) or the SIH boots' (`flown` None)."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] == manoeuvre and (flown is None) == (len(cells) == 5) and (flown is None or cells[1] == flown):
            return cells
    raise AssertionError(f"docs/envelope.md: no row {manoeuvre} {flown}")


def _range(cell: str) -> tuple[float, float]:
    lo, _, hi = cell.partition("-")
    return float(lo), float(hi or lo)


def test_envelope_guide_constants_are_the_codes():
    """docs/envelope.md's constants: the shaper's shares (tilt, speed, thrust, braking), its bandwidth
    and PX4's defaults (the limits table: the airframe reader's defaults, which test_envelope checks
    against PX4's sources), the check's ceilings, the judge's criteria and manoeuvres, the SIH judge's
    hold, cap and ground limits, and the figures derived from them (the allowance's margins, the
    SIH table's allowed speeds, what a landing speed or an unread MPC_XY_VEL_MAX would meet)."""
    import math

    from hexagen.codegen import design as D
    from hexagen.model import airframe as A
    from hexagen.verify.flight import envelope as E
    from hexagen.verify.px4 import edges

    text = _prose("envelope.md")
    (speed_share,) = _groups(text, r"no more than ([\d.]+) of each speed limit \(`HEXA_SHAPER_SPEED_SHARE`\)",
                             "envelope.md")
    assert float(speed_share) == D.SHAPER_SPEED_SHARE
    (braking,) = _groups(text, r"`HEXA_SHAPER_BRAKING` \(([\d.]+)\)", "envelope.md")
    assert float(braking) == D.SHAPER_BRAKING
    tilt, feedback, up, down = _groups(
        text, r"the acceleration limit and `g tan\(([\d.]+) tilt_max\)` \(the other (\d+) % of the tilt is the "
              r"feedback's.*?up, of the limit and `([\d.]+) \(thrust_max T_max cos\(tilt_max\) / m - g\)`; down, of "
              r"the limit and `([\d.]+) \(g - thrust_min T_max / m\)`", "envelope.md")
    assert float(tilt) == D.SHAPER_TILT_SHARE and int(feedback) == round(100 * (1 - D.SHAPER_TILT_SHARE))
    assert float(up) == float(down) == D.SHAPER_THRUST_SHARE
    (lead_share,) = _groups(text, r"`lead_xy` = ([\d.]+) `tilt_max` / `HEXA_SHAPER_TILT_PER_M`", "envelope.md")
    assert float(lead_share) == pytest.approx(1 - D.SHAPER_TILT_SHARE)
    (band,) = _groups(text, r"`HEXA_SHAPER_VELOCITY_BAND_M` \(([\d.]+) x the height error", "envelope.md")
    assert float(band) == D.SHAPER_BAND_FACTOR

    rows = {}
    for line in (ROOT / "docs" / "envelope.md").read_text().split("## Where the limits come from", 1)[1].splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[2].startswith("`"):
            rows[cells[2]] = cells[3]
    keys = {"`tilt_max_deg`": ["tilt_max_deg"], "`speed_xy`": ["speed_xy"], "`speed_up` / `speed_down`":
            ["speed_up", "speed_down"], "`accel_xy`": ["accel_xy"], "`accel_up` / `accel_down`":
            ["accel_up", "accel_down"], "`jerk`": ["jerk"], "`thrust_min` / `thrust_max`": ["thrust_min", "thrust_max"],
            "`bandwidth`": ["bandwidth"]}
    assert set(rows) == set(keys), rows
    for cell, names in keys.items():
        shown = [float(x) for x in re.findall(r"[\d.]+", rows[cell].split(",")[0])]
        assert shown == [A.ENVELOPE_DEFAULTS[n] for n in names], cell
    speed, accel, share = _groups(
        text, r"speeds up to (\d+) m/s and accelerations up to (\d+) m/s² as PX4's own maxima, `thrust_min` from every "
              r"rotor at its minimum to ([\d.]+) of the hover", "envelope.md")
    assert (float(speed), float(accel), float(share)) == (
        A.ENVELOPE_SPEED_CEILING_MPS, A.ENVELOPE_ACCEL_CEILING_MPS2, A.ENVELOPE_THRUST_MIN_CEILING)
    assert f"over {A.ENVELOPE_THRUST_MIN_CEILING:g} to 1" in text

    tilt_px4, speed_px4 = (float(x) for x in _groups(
        text, r"with `MPC_TILTMAX_AIR (\d+)` and `MPC_XY_VEL_MAX (\d+)` \(the issue's case\)", "envelope.md"))
    assert {"MPC_TILTMAX_AIR": tilt_px4, "MPC_XY_VEL_MAX": speed_px4} == edges.ENVELOPE_PARAMS
    env = E.px4_envelope(A.load_airframe("s550-tuned"))
    assert (math.degrees(env["tilt_max_rad"]), env["speed_xy_mps"]) == pytest.approx((tilt_px4, speed_px4))
    (ref,) = _groups(text, r"A user who sets `MPC_XY_VEL_MAX 3` gets ([\d.]+) m/s of reference", "envelope.md")
    assert float(ref) == pytest.approx(D.SHAPER_SPEED_SHARE * speed_px4)
    sizes = _groups(text, r"each of a (\d+) m horizontal step, a (\d+) m climb, a (\d+) m descent and a (\d+) m/s "
                          r"velocity setpoint stays within the tilt limit \+ (\d+)° and the speed limits \+ (\d+) %, "
                          r"travels at no less than (\d+) % of the binding speed \(the best ([\d.]+) s average\), "
                          r"overshoots by no more than (\d+) % and arrives \(its mean position over the last second "
                          r"within (\d+) % of the step, plus (\d+) cm, of the setpoint\)", "envelope.md")
    assert [float(x) for x in sizes[:4]] == [max(abs(c) for c in m.vector) for m in E.MANOEUVRES]
    assert [float(x) for x in sizes[4:]] == pytest.approx([
        E.TILT_MARGIN_DEG, 100 * E.SPEED_MARGIN, 100 * E.CRUISE_FRACTION, E.CRUISE_WINDOW_S, 100 * E.OVERSHOOT_MAX,
        100 * E.SETTLE_FRACTION, 5.0])
    assert E.SETTLE_WINDOW_S == 1.0  # "over the last second"

    (hold,) = _groups(text, r"each manoeuvre from a hover \((\d+) s of hold after the square\)", "envelope.md")
    assert float(hold) == edges.SETTLE_S
    assert f"Before the {edges.SETTLE_S:g} s hold" in text
    margin, limit, small = _groups(text, r"(\d+) % of PX4's ([\d.]+) m/s descent limit is ([\d.]+) m/s", "envelope.md")
    assert (float(margin), float(limit)) == (100 * E.SPEED_MARGIN, env["speed_down_mps"])
    assert float(small) == pytest.approx(E.SPEED_MARGIN * env["speed_down_mps"])
    cap, share = _groups(text, r"off by more than ([\d.]+) m/s \(`ESTIMATE_ERROR_MAX_MPS`, (\d+) % of the descent "
                               r"limit\)", "envelope.md")
    assert float(cap) == edges.ESTIMATE_ERROR_MAX_MPS == pytest.approx(float(share) / 100 * env["speed_down_mps"])
    allowed = [float(x) for x in _groups(text, r"allowed ([\d.]+) / ([\d.]+) / ([\d.]+) \+ error", "envelope.md")]
    assert allowed == pytest.approx([(1 + E.SPEED_MARGIN) * env[k] for k in ("speed_xy_mps", "speed_up_mps",
                                                                             "speed_down_mps")])
    default, allowed_xy = _groups(text, r"a (\d+) m/s `MPC_XY_VEL_MAX` default against ([\d.]+) \+", "envelope.md")
    assert (float(default), float(allowed_xy)) == (A.ENVELOPE_DEFAULTS["speed_xy"], allowed[0])
    (land,) = _groups(text, r"descending at `MPC_LAND_SPEED`'s ([\d.]+) m/s would fail the", "envelope.md")
    assert float(land) == edges.LAND_SPEED_MPS
    (tilt_ground,) = _groups(text, r"refused, tilt ≤ (\d+)°, no lift-off", "envelope.md")
    assert float(tilt_ground) == edges.GROUND_TILT_MAX_DEG


def test_envelope_guide_figures_are_the_tables_and_the_design():
    """docs/envelope.md's figures: the law alone's speed and tilt, the shaped speed and the climb's
    reachable speed from its plant table (test_docs_table_is_what_hexagen_envelope_prints flies it
    again); the band and the lead of s550-tuned from its design; the plant's cruise without the lead
    (flown again with a C whose lead is zero); the paper's laws flown through the shaper; the prose's
    figures of the SIH boots' table (the boots themselves are not recorded: nothing here re-flies
    them)."""
    import math
    from unittest import mock

    from hexagen.codegen import design as D
    from hexagen.codegen.render import generate
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight import envelope as E

    raw = (ROOT / "docs" / "envelope.md").read_text()
    text = _prose("envelope.md")
    af = load_airframe("s550-tuned")
    env = E.px4_envelope(af)
    limit, speed = _groups(text, r"its position error limit alone \(([\d.]+) m in `s550-tuned`\), which set its "
                                 r"speed \(([\d.]+) m/s,", "envelope.md")
    assert float(limit) == af.position_error_limit
    alone = _envelope_row(raw, "10 m step", "law alone")
    assert figures_close(speed, alone[3].split(" / ")[0])
    assert "a tilt that turned it over in the project's plant" in text
    assert float(_envelope_row(raw, "15 m/s velocity", "law alone")[2]) > 90
    (flown,) = _groups(text, r"in the project's plant ([\d.]+) m/s of flight \(the table below\)", "envelope.md")
    assert flown == _envelope_row(raw, "10 m step", "shaped")[3].split(" / ")[0]
    jerk, peak = _groups(text, r"with PX4's (\d+) m/s³ jerk limit even a time-optimal profile peaks at ([\d.]+) m/s",
                         "envelope.md")
    acc = E.shaper_limits(af, env)
    assert float(jerk) == env["jerk_mps3"]
    reach = E.reachable_speed(5.0, acc["up"], acc["down"], acc["jerk"])
    assert peak == f"{reach:.1f}" and reach < env["speed_up_mps"]
    climb_needed = _envelope_row(raw, "5 m climb", "shaped")[4].split(" / ")[1]
    assert figures_close(climb_needed, f"{E.CRUISE_FRACTION * reach:.2f}")

    d = D.build_design(af)
    fields = D.envelope_fields(af, d.subsystems)
    (band,) = _groups(text, r"`thrust_min` from hover; ([\d.]+) m for `s550-tuned`\)", "envelope.md")
    assert band == f"{fields['shaper_velocity_band_m']:.2f}"
    lead, tilt = _groups(text, r"the stiffer's; ([\d.]+) m for `s550-tuned` at `MPC_TILTMAX_AIR` (\d+)\)",
                         "envelope.md")
    assert lead == f"{(1 - D.SHAPER_TILT_SHARE) * math.radians(float(tilt)) / fields['shaper_tilt_per_m']:.2f}"
    without, ref, with_lead = _groups(
        text, r"a 15 m/s velocity setpoint cruised at ([\d.]+) m/s in the project's plant for a ([\d.]+) m/s "
              r"reference, .*? with it ([\d.]+) m/s in the plant", "envelope.md")
    velocity = E.MANOEUVRES[3]
    assert float(ref) == pytest.approx(D.SHAPER_SPEED_SHARE * env["speed_xy_mps"])
    assert figures_close(with_lead, _envelope_row(raw, velocity.name, "shaped")[4].split(" / ")[0])
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        with mock.patch.object(D, "shaper_tilt_per_m", lambda subs: 1e9):  # lead_xy ~ 0: the estimate's position
            generate(D.build_design(af), Path(tmp) / "out")
        f = E.fly(af, velocity, env, generated=Path(tmp) / "out")
        cruise = next(c for c in E.criteria(f, env, af.h, af) if c.name.startswith("cruise"))
    assert figures_close(without, f"{cruise.value:.2f}") and cruise.passed, cruise.value

    s550, paper, needed = [], [], []
    for name in ("s550", "paper-sim", "typhoon-h480"):
        paf = load_airframe(name)
        penv = E.px4_envelope(paf)
        for m in E.MANOEUVRES:
            cs = E.criteria(E.fly(paf, m, penv), penv, paf.h, paf)
            failed = [c.name for c in cs if not c.passed]
            if name == "typhoon-h480":
                assert failed in ([], ["cruise (xy)"]), (m.name, failed)
                if m.name == "10 m step":
                    needed = [c for c in cs if c.name == "cruise (xy)"]
            else:
                assert not failed, (name, m.name, failed)
                (s550 if name == "s550" else paper).append(next(c for c in cs if c.name == "horizontal speed").value)
    (over,) = _groups(text, r"`paper-sim` up to (\d+) % over its horizontal speed limit, within the 10 %",
                      "envelope.md")
    assert int(over) == round(100 * (max(paper) / env["speed_xy_mps"] - 1)) and max(s550) <= 1.1 * 3.0
    got, need = _groups(text, r"falls short of 80 % of its limit \(([\d.]+) m/s against ([\d.]+) on the 10 m step\)",
                        "envelope.md")
    assert not needed[0].passed and (got, need) == (f"{needed[0].value:.2f}", f"{needed[0].limit:.2f}")

    # the prose against the SIH boots' table (the table's figures have no record)
    errors = [x for m in E.MANOEUVRES for x in _envelope_row(raw, m.name)[4].split(" / ")]
    lo, hi = (float(x) for x in _groups(text, r"EKF2's speed differs from the ground truth's by ([\d.]+)-([\d.]+) m/s",
                                        "envelope.md"))
    assert (lo, hi) == (round(min(_range(e)[0] for e in errors), 1), round(max(_range(e)[1] for e in errors), 1))
    descent = _envelope_row(raw, "3 m descent")
    (est,) = _groups(text, r"while the estimate read ([\d.]+-[\d.]+), its position", "envelope.md")
    assert est == descent[3].split(" / ")[0]
    n_lo, n_hi = (float(x) for x in _groups(text, r"would fail the ([\d.]+)-([\d.]+) needed", "envelope.md"))
    bound = E.CRUISE_FRACTION * env["speed_down_mps"]
    assert (n_lo, n_hi) == pytest.approx((bound - hi, bound - lo))
    shown = _range(descent[3].split(" / ")[1])
    assert n_lo <= shown[0] <= shown[1] <= n_hi, shown


def test_px4_guide_boot_figures_are_the_records():
    """docs/px4.md's prose on the recorded SIH boots of s550-tuned (docs/px4-sitl-s550-tuned-boot-N.json;
    tests/test_px4_sitl.py checks the table against them): the torque floors, the generated airframe's
    boots and sihsim_hex's (thrust σ and its ratio to the prediction, tracking ratios, EKF2's bias, the
    circle on the estimate), the pooled ratios, s550-integral's thrust σ; and the wind boots' prose
    against docs/px4-sitl-s550-tuned-wind-N.json."""
    import json
    import math

    import numpy as np

    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4 import sih_wind, sitl

    text = _prose("px4.md")
    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{sitl.FLY_AIRFRAME}-boot-*.json"),
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    records = [json.loads(p.read_text()) for p in paths]
    design = json.loads((generated_for(load_airframe(sitl.FLY_AIRFRAME)) / "design.json").read_text())
    pred = design["noise_prediction"]["wrench"]["thrust_std_n"]
    floors = _groups(text, r"or (\d+) % of that axis's torque limit \(([\d.]+) / ([\d.]+) / ([\d.]+) N m\)", "px4.md")
    assert float(floors[0]) == 100 * sitl.EFFORT_TORQUE_FLOOR
    assert floors[1:] == [f"{sitl.EFFORT_TORQUE_FLOOR * x:.2g}" for x in design["torque_limit_nm"]]

    def rng(values, fmt):
        return f"{min(values):{fmt}}-{max(values):{fmt}}"

    def figures(recs):
        ekf = [sitl._by(r)[("hexagen", False)] for r in recs]
        stock = [sitl._by(r)[("stock", False)] for r in recs]
        track = [sitl.tracking(e, s) for e, s in zip(ekf, stock, strict=True)]
        return {"thrust": rng([e.thrust_std_n for e in ekf], ".3f"),
                "ratio": rng([e.thrust_std_n / pred for e in ekf], ".2f"),
                "hover": rng([t["hover"][0] / t["hover"][1] for t in track], ".2f"),
                "circle": rng([t["circle"][0] / t["circle"][1] for t in track], ".2f"),
                "bias": rng([float(np.linalg.norm(e.estimate_bias)) for e in ekf], ".2f"),
                "est": rng([100 * e.circle_rms_xy_estimate for e in ekf], ".1f"),
                "stock": rng([100 * s.circle_rms_xy_estimate for s in stock], ".1f")}

    current = sitl.current(records)
    older = [r for r in records if r not in current]
    g = _groups(text, r"On the generated airframe \((\d+)-(\d+)\): thrust σ ([\d.-]+) N \(([\d.-]+) x the predicted "
                      r"([\d.]+) N\), tracking ([\d.-]+) x the stock's error in hover and ([\d.-]+) x on the circle "
                      r"\(on ground truth, both through EKF2's ([\d.-]+) m bias\), on the estimate ([\d.-]+) cm "
                      r"against the stock's ([\d.-]+) cm", "px4.md")
    f = figures(current)
    assert [int(x) for x in g[:2]] == [records.index(current[0]) + 1, len(records)]
    assert g[2:] == [f["thrust"], f["ratio"], f"{pred:.3f}", f["hover"], f["circle"], f["bias"], f["est"], f["stock"]]
    o = _groups(text, r"Over the fifteen on `sihsim_hex`: thrust σ ([\d.-]+) N \(([\d.-]+) x the predicted "
                      r"([\d.]+) N\); tracking ([\d.-]+) x the stock's error in hover and ([\d.-]+) x on the circle; "
                      r"on the estimate ([\d.-]+) cm against the stock's ([\d.-]+) cm", "px4.md")
    f = figures(older)
    assert len(older) == 15
    assert o[0] == "-".join(f"{float(x):.2f}" for x in f["thrust"].split("-"))
    assert o[1:] == [f["ratio"], f"{pred:.3f}", f["hover"], f["circle"], f["est"], f["stock"]]

    ekf = [sitl._by(r)[("hexagen", False)] for r in records]
    stock = [sitl._by(r)[("stock", False)] for r in records]
    thrust, roll, pitch, yaw, yaw_stock = _groups(
        text, r"hexagen's thrust σ is ([\d.]+) x the stock cascade's \(at most [\d.]+ x\) and its roll and pitch "
              r"torque σ ([\d.]+) x and ([\d.]+) x \(at most [\d.]+ x\); its yaw torque, (\d+) x the stock's "
              r"([\d.]+) N m",
        "px4.md")
    assert thrust == f"{np.mean([e.thrust_std_n for e in ekf]) / np.mean([s.thrust_std_n for s in stock]):.2f}"
    torque = [np.mean([e.torque_std_nm[i] for e in ekf]) / np.mean([s.torque_std_nm[i] for s in stock])
              for i in range(3)]
    assert [roll, pitch, yaw] == [f"{torque[0]:.2f}", f"{torque[1]:.2f}", f"{torque[2]:.0f}"]
    assert yaw_stock == f"{np.mean([s.torque_std_nm[2] for s in stock]):.4f}"
    (parent,) = _groups(text, r"the thrust noise fell fourfold \(([\d.]+) N in its recorded boot\)", "px4.md")
    p = sitl._by(json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text()))[("hexagen", False)]
    assert parent == f"{p.thrust_std_n:.2f}" and round(p.thrust_std_n / np.mean([e.thrust_std_n for e in ekf])) == 4

    wind_paths = sorted((ROOT / "docs").glob(f"px4-sitl-{sitl.FLY_AIRFRAME}-wind-*.json"))
    winds = [json.loads(p.read_text()) for p in wind_paths]
    by = [{r.controller: r for r in sih_wind._flights(w)} for w in winds]
    est, truth, a, b_, h_th, s_th, plant, sih = _groups(
        text, r"circle error on the estimate is ([\d.-]+) x the stock cascade's \(criterion [\d.]+ x\); on ground "
              r"truth ([\d.-]+) x \(one boot ([\d.]+) against ([\d.]+) cm.*? Its thrust σ in the gusty hover is "
              r"([\d.-]+) N \(the stock's ([\d.-]+) N\).*? to ([\d.]+) cm \(xy, mean of five seeds\).*? "
              r"SIH's ([\d.-]+) cm on the estimate", "px4.md")
    on_est = [b["hexagen"].circle_rms_xy_estimate / b["stock"].circle_rms_xy_estimate for b in by]
    on_truth = [math.hypot(b["hexagen"].circle_rms_xy, b["hexagen"].circle_rms_z)
                / math.hypot(b["stock"].circle_rms_xy, b["stock"].circle_rms_z) for b in by]
    assert (est, truth) == (rng(on_est, ".2f"), rng(on_truth, ".2f"))
    worst = by[int(np.argmax(on_truth))]
    assert (a, b_) == tuple(f"{100 * math.hypot(worst[c].circle_rms_xy, worst[c].circle_rms_z):.1f}"
                            for c in ("hexagen", "stock"))
    assert sum(r > 1.0 for r in on_truth) == 1 and "met in two of three" in text
    assert sih == rng([100 * b["hexagen"].circle_rms_xy_estimate for b in by], ".1f")
    table = (ROOT / "docs" / "px4.md").read_text().split("<!-- winds -->", 1)[1].split("<!-- end of winds -->", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines() if ".ulg" in line]
    hs = [float(r[6].split(" / ")[0]) for r in rows]
    ss = [float(r[6].split(" / ")[1]) for r in rows]
    assert (h_th, s_th) == (rng(hs, ".2f"), rng(ss, ".2f"))
    assert plant == re.search(r"circle RMS xy ([\d.]+)\d cm mean", table).group(1)


def test_px4_guide_spread_prose_is_the_records():
    """docs/px4.md's prose on the spread of the SIH criteria (issue 25 item 5), recomputed from the
    recorded boots of s550-tuned and its design: the nearest criteria to their limits, each EKF2
    criterion's repeatability on this harness, the bound's largest share on either vehicle, the
    fifteen sihsim_hex boots' pass probability, the ground truth's hover per harness, EKF2's bias
    between sihsim_hex boots, the roll and pitch over-estimate, and the real-time against the faster
    boots."""
    import json

    import numpy as np

    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight.fly import generated_for
    from hexagen.verify.px4 import sitl

    text = _prose("px4.md")
    paths = sorted((ROOT / "docs").glob(f"px4-sitl-{sitl.FLY_AIRFRAME}-boot-*.json"),
                   key=lambda p: int(p.stem.rsplit("-", 1)[1]))
    records = [json.loads(p.read_text()) for p in paths]
    design = json.loads((generated_for(load_airframe(sitl.FLY_AIRFRAME)) / "design.json").read_text())
    current = sitl.current(records)
    older = [r for r in records if r not in current]
    assert len(older) == 15 and len(current) == 10

    def spread(recs):
        per = [(sitl._speed(r) > 1.0, sitl.boot_criteria(r, design)) for r in recs]
        return [sitl.Spread(c.name, tuple(b[i].margin for _, b in per), tuple(f for f, _ in per))
                for i, c in enumerate(per[0][1])]

    now, then = spread(current), spread(older)
    nearest = sorted(now, key=lambda s: -max(s.margins))[:2]
    g = _groups(text, r"the nearest a criterion comes to its limit is the yaw torque against its prediction at "
                      r"([\d.]+), then the circle against the stock cascade at ([\d.]+) \(([\d.]+) x of ([\d.]+) x\)",
                "px4.md")
    assert [s.name for s in nearest] == ["EKF2: torque z σ vs predicted", "EKF2: circle vs stock"]
    assert g == [f"{max(nearest[0].margins):.2f}", f"{max(nearest[1].margins):.2f}",
                 f"{max(nearest[1].margins) * sitl.EKF_RATIO_MAX:.2f}", f"{sitl.EKF_RATIO_MAX:g}"]
    ekf = [s for s in now if s.name.startswith("EKF2")]
    moved = max((max(s.margins) - min(s.margins)) / np.mean(s.margins) for s in ekf)
    assert _groups(text, r"each EKF2 criterion's margin within ([\d.]+) % over the ten boots", "px4.md") == [
        f"{100 * moved:.1f}"]
    assert max(then, key=lambda s: s.p_fail).name == "EKF2: hover vs stock"
    top = max(now, key=lambda s: s.p_fail)
    assert top.name == "ground truth: circle xy" and top.p_fail < 1e-6 and "That ratio was the largest share" in text
    assert _groups(text, r"On `sihsim_hex` the fifteen boots gave ([\d.]+) %", "px4.md") == [
        f"{100 * (1 - sum(s.p_fail for s in then)):.2f}"]

    def rng(values, fmt):
        return f"{min(values):{fmt}}-{max(values):{fmt}}"

    hover = [100 * sitl._by(r)[("hexagen", True)].hover_rms_xy for r in records]
    assert _groups(text, r"hover on ground truth \(([\d.-]+) cm, against ([\d.-]+) cm in boots 6-15 and ([\d.-]+) cm "
                         r"on the generated airframe\)", "px4.md") == [
        rng(hover[:5], ".1g"), rng(hover[5:15], ".1g"), rng(hover[15:], ".1g")]
    bias = [float(np.linalg.norm(sitl._by(r)[("hexagen", False)].estimate_bias)) for r in older]
    assert _groups(text, r"drawn at boot \(([\d.-]+) m between the `sihsim_hex` boots below\)", "px4.md") == [
        rng(bias, ".1f")]
    pred = design["noise_prediction"]["wrench"]["torque_std_nm"]
    over = [100 * (pred[i] / sitl._by(r)[("hexagen", False)].torque_std_nm[i] - 1) for r in older for i in (0, 1)]
    for k in ("The design's prediction of the effort over-estimates", "Over the fifteen boots the prediction "
                                                                      "over-estimates"):
        assert _groups(text, re.escape(k) + r" roll and pitch torque by ([\d-]+) %", "px4.md") == [rng(over, ".0f")]
    fast = np.array([sitl._speed(r) > 1.0 for r in older])
    g = _groups(text, r"over the fifteen `sihsim_hex` boots \((\d+) at real time, (\d+) faster\) .*? the largest "
                      r"difference in margin, hover vs stock \(([\d.]+)\)", "px4.md")
    assert [int(g[0]), int(g[1])] == [int((~fast).sum()), int(fast.sum())]
    diff = {s.name: abs(np.mean(np.array(s.margins)[fast]) - np.mean(np.array(s.margins)[~fast])) for s in then}
    sd = {s.name: float(np.std(s.margins, ddof=1)) for s in then}
    most = sorted(diff, key=lambda n: -diff[n] / sd[n])
    assert most[:2] == ["EKF2: torque y σ vs predicted", "ground truth: hover xy"]
    assert _groups(text, r"mean margins differ by at most ([\d.]+) standard deviations", "px4.md") == [
        f"{diff[most[0]] / sd[most[0]]:.1f}"]
    assert max(diff, key=diff.get) == "EKF2: hover vs stock" and g[2] == f"{diff['EKF2: hover vs stock']:.2f}"


def test_px4_guide_flash_prose_is_the_size_table():
    """docs/px4.md's size table row (checked against a built board by test_px4_sitl.py) and the prose
    beside it: the percentage of the board's flash, and what the multicopter variant leaves."""
    text = _prose("px4.md")
    used, total, pct = _groups(text, r"\| `px4_fmu-v6x_multicopter` \| FLASH ([\d,]+) B of ([\d,]+) KB \(([\d.]+) %\)",
                               "px4.md")
    used, total = int(used.replace(",", "")), 1024 * int(total.replace(",", ""))
    assert pct == f"{100 * used / total:.2f}"
    assert _groups(text, r"which leaves (\d+) KB \(the row above\)", "px4.md") == [f"{(total - used) / 1024:.0f}"]


def test_px4_guide_rotor_loss_figures_are_the_record():
    """docs/px4.md's failsafe table on a lost rotor: each boot's figures in the prose (pushed off the
    reference, tilt, the heading's turn) are docs/px4-sih-rotor-losses.json's, which
    test_px4_sitl.py judges and prints as the rotor table."""
    import json

    text = _prose("px4.md")
    rec = json.loads((ROOT / "docs" / "px4-sih-rotor-losses.json").read_text())
    a, b = [r for r in rec if r["route"] == "allocator"][:2]  # the prose's two boots (the third: the table's)
    (d,) = [r for r in rec if r["route"] == "direct"]

    def pick(r, who, path, motors=(1, 2, 3)):
        return [x for m in motors for x in r["losses"] if (x["who"], x["path"], x["motor"]) == (who, path, m)]

    def m(xs):
        return ", ".join(f"{x['pushed_m']:.2f}" for x in xs)

    def span(xs, key, fmt):
        v = [x[key] for x in xs]
        return f"{min(v):{fmt}}-{max(v):{fmt}}"

    hx = pick(a, "hexagen", "hover") + pick(b, "hexagen", "hover")
    st = pick(a, "stock", "hover", (1, 2)) + pick(b, "stock", "hover", (1, 2))
    ca, cb = pick(a, "hexagen", "circle", (2,))[0], pick(b, "hexagen", "circle", (2,))[0]
    sa, sb = pick(a, "stock", "circle", (2,))[0], pick(b, "stock", "circle", (2,))[0]
    dh, ds = pick(d, "hexagen", "hover", (1,))[0], pick(d, "stock", "hover", (1,))[0]
    want = (f"over two boots, Motors 1, 2 and 3 (both spins) in a hover, hexagen {m(pick(a, 'hexagen', 'hover'))} "
            f"and {m(pick(b, 'hexagen', 'hover'))} m, tilt {span(hx, 'tilt_deg', '.1f')}°, the heading turned "
            f"{span(hx, 'turn_deg', '.0f')}°; the stock's Motors 1 and 2 {m(pick(a, 'stock', 'hover', (1, 2)))} and "
            f"{m(pick(b, 'stock', 'hover', (1, 2)))} m, {span(st, 'tilt_deg', '.1f')}°, turned "
            f"{span(st, 'turn_deg', '.0f')}°; Motor 2 on the paper's circle, hexagen {ca['pushed_m']:.2f} and "
            f"{cb['pushed_m']:.2f} m, {ca['tilt_deg']:.1f}° (on the landing) and {cb['tilt_deg']:.1f}°, the stock "
            f"{sa['pushed_m']:.2f} and {sb['pushed_m']:.2f} m, {sa['tilt_deg']:.1f} and {sb['tilt_deg']:.1f}°.")
    assert want in text, want
    want = (f"Motor 1, hexagen {dh['pushed_m']:.2f} m, {dh['tilt_deg']:.1f}°, the stock {ds['pushed_m']:.2f} m, "
            f"{ds['tilt_deg']:.1f}°")
    assert want in text, want


def test_envelope_guide_sih_figures_are_the_record():
    """docs/envelope.md's SIH table (between its markers) is `hexagen px4 envelope --record
    docs/px4-sih-envelope.json`'s, each recorded boot passes, and the prose's estimator figures are the
    record's: EKF2's speed error over the manoeuvres, the descent's cruise on the estimate."""
    import json

    from hexagen.model.airframe import load_airframe
    from hexagen.verify.px4 import edges
    from hexagen.verify.px4.sitl import FLY_AIRFRAME

    records = json.loads((ROOT / "docs" / "px4-sih-envelope.json").read_text())
    raw = (ROOT / "docs" / "envelope.md").read_text()
    m = re.search(r"<!-- envelope-sih: hexagen px4 envelope --record docs/px4-sih-envelope.json -->\n(.*?)\n"
                  r"<!-- /envelope-sih -->", raw, re.DOTALL)
    assert m, "docs/envelope.md: no envelope-sih block"
    assert m.group(1) == edges.format_envelope_records(records, load_airframe(FLY_AIRFRAME))
    assert len(records) == 3 and not [f for r in records for f in edges.judge_envelope_record(r)]
    text = _prose("envelope.md")
    errors = [x[k] for r in records for x in r["manoeuvres"].values() for k in ("error_xy_mps", "error_z_mps")]
    assert _groups(text, r"EKF2's speed differs from the ground truth's by ([\d.-]+) m/s in these manoeuvres",
                   "envelope.md") == [f"{min(errors):.1f}-{max(errors):.1f}"]
    down = [r["manoeuvres"]["3 m descent"]["cruise_mps"] for r in records]
    assert _groups(text, r"while the estimate read ([\d.-]+),", "envelope.md") == [f"{min(down):.2f}-{max(down):.2f}"]
    source = " ".join((ROOT / "verify" / "px4" / "edges.py").read_text().split())  # ESTIMATE_ERROR_MAX_MPS's note
    assert f"{min(errors):.2f}-{max(errors):.2f} m/s in the boots measured" in source
