"""Citations stay inside the project: every "erratum N" names an item of docs/design.md's
numbered list, and nothing cites a file outside the repository."""

import re
import subprocess

import pytest

from conftest import ROOT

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
