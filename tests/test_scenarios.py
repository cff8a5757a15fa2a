"""The scenario suite of `make verify`: the generated C flown against the truth plant, each
scenario judged by the thresholds argued in verify/flight/scenarios.toml."""

import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, Lazy, require_module
from hexagen.model.airframe import load_airframe
from hexagen.verify.flight.fly import fly, markdown_table, run_scenario
from hexagen.verify.flight.scenarios import airframe, load_scenarios

SCENARIOS = load_scenarios()
REQUIRED = {"paper-circle", "flight-circle", "hover", "wind", "mass-plus-20", "mass-minus-20",
            "inertia-plus-30", "inertia-minus-30", "motor-lag-50ms", "attitude-20deg",
            "thrust-coeff-minus-10", "noise-delay", "wind-steady", "wind-gusts", "windup", "tangent-circle", "helix",
            "figure-eight",
            "typhoon-tangent", "position-step"}
CASES = [(n, a) for n, sc in SCENARIOS.items() for a in sc.airframes()]


@pytest.fixture(scope="module")
def results():
    """Every scenario on every airframe it names: what `hexagen scenarios` flies (`all_results`), each
    flown when a test first asks for it (a mutant's killer flies its own scenario alone)."""
    return Lazy(CASES, lambda case: run_scenario(SCENARIOS[case[0]], airframe(case[1])))


@pytest.fixture(scope="module")
def flights(results):
    """Each scenario's first flight on its own airframe."""
    return Lazy([n for n, a in CASES if a == SCENARIOS[n].airframe],
                lambda n: results[(n, SCENARIOS[n].airframe)].flights[0])


_OTHERS: dict = {}


def get(flights, name):
    if name in flights:
        return flights[name]
    if name not in _OTHERS:
        _OTHERS[name] = fly(name)
    return _OTHERS[name]


def test_suite_has_the_required_scenarios():
    assert set(SCENARIOS) >= REQUIRED
    paper = SCENARIOS["paper-circle"]
    assert (paper.radius, paper.angular_rate, paper.altitude) == (4.0, 0.09, 3.0)
    assert paper.duration == pytest.approx(2 * np.pi / 0.09, abs=1e-4)  # 69.8131 s, docs/design.md erratum 5
    assert SCENARIOS["wind"].wind_mean == 5.9 and SCENARIOS["wind"].turbulence_w20 > 0


@pytest.mark.parametrize(("name", "airframe"), CASES, ids=[f"{n}-{a}" for n, a in CASES])
def test_scenario(results, name, airframe):
    r = results[(name, airframe)]
    for f in r.flights:
        m = f.metrics
        print(f"{name} ({airframe}, {f.direction_deg:g} deg, seed {f.seed}): rms xy {m.rms_xy:.4f} m, "
              f"rms z {m.rms[2]:.4f} m, tilt {m.max_tilt_deg:.2f} deg, saturated {100 * m.saturated_fraction:.2f} %")
        assert f.trajectory.completed and not m.diverged
    assert r.passed, r.failures


def test_contract_scenarios_as_the_issue_asks():
    """wind-steady from >= 4 directions, wind-gusts >= 5 seeds judged on the mean, both with rotor
    drag; the integral airframe flies the plant-error scenarios; windup
    compares against no anti-windup."""
    ws, wg, wu = SCENARIOS["wind-steady"], SCENARIOS["wind-gusts"], SCENARIOS["windup"]
    assert len(set(ws.directions_deg)) >= 4 and ws.wind_mean == 5.9 and ws.turbulence_w20 == 0
    assert len(set(wg.seeds)) >= 5 and wg.judge == "mean" and wg.turbulence_w20 > 0 and wg.wind_mean == 5.9
    assert ws.rotor_drag and wg.rotor_drag
    assert not any(sc.rotor_drag for sc in SCENARIOS.values() if sc.wind_mean == 0)  # still air: the paper's
    for name in ("mass-plus-20", "mass-minus-20", "thrust-coeff-minus-10", "wind-steady", "wind-gusts",
                 "flight-circle"):
        assert "s550-integral" in SCENARIOS[name].airframes(), name
    assert SCENARIOS["windup"].thresholds["overshoot_ratio"] == 0.5 and wu.airframe == "s550-integral"
    integral = load_airframe("s550-integral")
    th = {n: SCENARIOS[n].thresholds_for(integral) for n in SCENARIOS}
    assert th["wind-steady"]["rms_xy"] <= 0.05
    assert th["mass-plus-20"]["offset_z"] <= 0.002 and th["mass-minus-20"]["offset_z"] <= 0.002
    assert th["flight-circle"]["no_worse_than"] == "s550"


def test_anti_windup_halves_the_overshoot(results):
    r = results[("windup", "s550-integral")]
    on, off = r.flights[0].metrics, r.without_anti_windup.metrics
    print(f"windup: overshoot {on.overshoot:.3f} m, recovery {on.recovery_s:.2f} s with anti-windup; "
          f"{off.overshoot:.3f} m, {off.recovery_s:.2f} s without")
    assert off.overshoot > 1.0  # the step really winds a plain integrator up
    assert on.overshoot <= 0.5 * off.overshoot and on.recovery_s < off.recovery_s
    # the thrust really sat at its limits for seconds (the controller's clamps: 0 and 6 f_max)
    tr = r.flights[0].trajectory
    T = tr.wrench[:, 0]
    at_limit = np.mean((T >= 6 * 9.0 * (1 - 1e-6)) | (T <= 0.0)) * tr.t[-1]
    print(f"thrust at a limit for {at_limit:.2f} s")
    assert at_limit > 1.5


def test_integral_removes_the_wind_and_mass_offsets(results):
    paper = results[("wind-steady", "s550")].summary()["rms_xy_worst"]
    integ = results[("wind-steady", "s550-integral")].summary()["rms_xy_worst"]
    assert integ < paper / 20
    for name in ("mass-plus-20", "mass-minus-20", "thrust-coeff-minus-10"):
        assert abs(results[(name, "s550-integral")].flights[0].metrics.offset_z) < 0.002
        assert abs(results[(name, "s550")].flights[0].metrics.offset_z) > 0.01


README_TABLE = re.compile(r"<!-- scenarios:begin.*?-->\n(.*?)\n<!-- scenarios:end -->", re.DOTALL)


def test_readme_table_is_the_command_output(results):
    """docs/verification.md's scenario table is `hexagen scenarios --markdown`, byte for byte."""
    readme = (ROOT / "docs" / "verification.md").read_text()
    m = README_TABLE.search(readme)
    assert m, "docs/verification.md has no <!-- scenarios:begin --> ... <!-- scenarios:end --> block"
    want = markdown_table(list(results.values()))
    assert m.group(1) == want, "docs/verification.md's scenario table is stale: run `hexagen scenarios --markdown`"


def test_paper_circle_starts_with_4m_error(flights):
    """docs/design.md erratum 11: x(0) = 0 with x_d(0) = 4 m; the loop closes the error."""
    tr = get(flights, "paper-circle").trajectory
    assert tr.s[0, 0] == 0 and tr.ref[0, 0] == pytest.approx(4.0)
    assert abs(tr.s[-1, 0] - tr.ref[-1, 0]) < 0.05


def test_generated_c_is_what_flies(flights):
    """The s550 scenarios fly a fresh generation that is byte for byte the committed generated/."""
    from hexagen.verify.flight.fly import generated_for

    folder = generated_for(load_airframe("s550"))
    for p in (ROOT / "generated").rglob("*"):
        if p.is_file():
            assert (folder / p.relative_to(ROOT / "generated")).read_bytes() == p.read_bytes(), p.name


def test_mass_error_gives_predicted_altitude_offset(flights, designs):
    """No integral action: e_z = g (m_p/m_d - 1) / |K_1 - γ L_1| (linear analysis), to 5 %."""
    z = designs["s550"].subsystem("z")
    gain = abs(z.K[0] - z.gamma * z.L[0])
    # a thrust coefficient k' = 0.9 k acts as a mass ratio 1/0.9
    for name, scale in (("mass-plus-20", 1.2), ("mass-minus-20", 0.8), ("thrust-coeff-minus-10", 1 / 0.9)):
        tr = get(flights, name).trajectory
        offset = float(np.mean(tr.s[-500:, 2] - 3.0))
        want = -9.81 * (scale - 1) / gain
        assert offset == pytest.approx(want, rel=0.05), name


def test_wind_flight_is_reproducible():
    a, b = fly("wind"), fly("wind")
    np.testing.assert_array_equal(a.trajectory.s, b.trajectory.s)


def test_verify_cli_prints_table():
    r = subprocess.run([sys.executable, "-m", "hexagen", "fly", "--scenario", "hover"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "hover" in r.stdout and "PASS" in r.stdout
    r = subprocess.run([sys.executable, "-m", "hexagen", "fly", "--scenario", "nope"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "unknown scenario" in r.stderr


def test_plots_like_the_papers_figures(tmp_path):
    require_module("matplotlib", "pip install 'hexagen[plot]' (make installs it)")
    r = subprocess.run([sys.executable, "-m", "hexagen", "fly", "--scenario", "paper-circle",
                        "--plot", str(tmp_path)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == [f"paper-circle-{a}.png" for a in ("path3d", "psi", "x", "y", "z")]
    for p in tmp_path.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_feedforward_removes_the_circle_lag(flights):
    plain = get(flights, "flight-circle").metrics.rms_xy
    ff = get(flights, "feedforward-circle").metrics.rms_xy
    assert ff < plain / 10


def test_controller_is_handed_the_plant_state(flights):
    """The driver's measurement (CasADi hexa_plant_measure) is the plant state in the paper's
    order with Euler-angle rates: checked against W(φ, θ) η̇ = ω_b solved with NumPy."""
    tr = get(flights, "attitude-20deg").trajectory
    for k in range(0, len(tr.t), 97):
        s = tr.s[k]
        phi, th = s[6], s[7]
        W = np.array([[1, 0, -np.sin(th)], [0, np.cos(phi), np.sin(phi) * np.cos(th)],
                      [0, -np.sin(phi), np.cos(phi) * np.cos(th)]])
        phd, thd, psd = np.linalg.solve(W, s[9:12])
        want = [s[0], s[3], s[1], s[4], s[2], s[5], th, thd, phi, phd, s[8], psd]
        np.testing.assert_allclose(tr.x[k], np.float32(want), rtol=1e-6, atol=1e-6)


def test_new_flights_exercise_the_paths_they_claim(flights):
    """tangent-circle: the yaw reference wraps through ±π and the yaw rate is nonzero; helix:
    vertical motion with vertical feed-forward after take-off; figure-eight: tilt in use after
    settling."""
    tr = get(flights, "tangent-circle").trajectory
    yaw = tr.ref[:, 9]
    assert np.any(np.abs(np.diff(yaw)) > np.pi) and np.all(np.abs(tr.ref[:, 10] - 0.09) < 1e-9)
    assert np.max(np.abs(np.angle(np.exp(1j * (tr.s[:-1, 8] - yaw))))) < np.radians(2)  # flew through the wrap
    hx = get(flights, "helix").trajectory
    assert np.ptp(hx.ref[hx.t > 20, 2]) > 1.9 and np.max(np.abs(hx.ref[:, 8])) > 0.03
    assert np.ptp(hx.s[:-1][hx.t > 20, 2]) > 1.9
    assert get(flights, "figure-eight").metrics.mean_tilt_deg > 5.0


def test_permuted_wiring_flies_exactly_as_the_s550(flights):
    """tests/airframes/s550-permuted.toml is the s550 with its rotors on other output channels; the
    driver maps channels back to rotors through the airframe, so the flight must be the s550's
    to the last bit of the state (a mixer writing rotor order would scramble the motors)."""
    ref = get(flights, "tangent-circle").trajectory
    perm = fly("tangent-circle", airframe=load_airframe("tests/airframes/s550-permuted.toml")).trajectory
    np.testing.assert_array_equal(perm.s, ref.s)


def test_gyroscopic_compensation_matters():
    """Rotor inertia 50 times the s550's (tests/airframes/s550-heavy-rotors.toml) on the
    figure-eight with the heading swept ±0.3 rad at 0.5 rad/s: the yaw torque demands leave the
    rotor momentum Ω far from zero while the roll and pitch rates are large, so Jp Ω × ω_b is a
    real torque. Compensated (the design knows Jp), the flight meets the figure-eight's bounds;
    designed with Jp = 0 against the same plant (…-uncompensated.toml), it must do at least ten
    times worse horizontally (measured: it diverges)."""
    import dataclasses

    base = SCENARIOS["figure-eight"]
    sc = dataclasses.replace(base, name="gyroscopic", heading="sweep", yaw_amplitude=0.3, yaw_frequency=0.5,
                             plant={"Jp": 3.0e-3}, absolute=["Jp"],
                             thresholds={**base.thresholds, "rms_yaw_deg": 0.5})
    heavy = load_airframe("tests/airframes/s550-heavy-rotors.toml")
    comp = fly(sc, airframe=heavy)
    assert comp.passed, comp.failures
    from hexagen.model.allocation import rotor_momentum_signs

    sigma = rotor_momentum_signs(heavy)
    Omega = comp.trajectory.rotor_speed @ sigma
    assert np.max(np.abs(Omega)) > 50  # rad/s: the gyroscopic terms are exercised
    plain = fly(sc, airframe=load_airframe("tests/airframes/s550-heavy-rotors-uncompensated.toml"))
    assert plain.metrics.diverged or plain.metrics.rms_xy > 10 * comp.metrics.rms_xy


def test_far_step_matches_the_design_analysis(results, designs):
    """position-step, a 20 m step (33 limits) flown by the C against the truth plant: its peak
    tilt and speed are what the design's far-step analysis of the linear loop predicts (within
    15 %), and far below what the linear law would ask for the whole step."""
    d = designs["s550-integral"]
    step = d.position_error_step["theta"]
    tr = results[("position-step", "s550-integral")].flights[0].trajectory
    tilt = float(np.max(np.degrees(np.arccos(np.cos(tr.s[:, 6]) * np.cos(tr.s[:, 7])))))
    speed = float(np.max(np.hypot(tr.s[:, 3], tr.s[:, 4])))
    print(f"position-step: peak tilt {tilt:.2f} deg (design {step['peak_tilt_deg']:.2f}), "
          f"peak speed {speed:.3f} m/s (design {step['peak_speed_mps']:.3f})")
    assert tilt == pytest.approx(step["peak_tilt_deg"], rel=0.15)
    assert speed == pytest.approx(step["peak_speed_mps"], rel=0.15)
    # without the limit the linear law answers 20 m with |K - γL|_x 20 / |K - γL|_theta rad of tilt
    g = d.subsystem("theta").robust_gain
    assert np.degrees(abs(g[0] / g[2]) * 20.0) > 5 * tilt


GUST_JUDGED = (("wind", "s550"), ("wind-gusts", "s550"))
"""The paper's law in gusts: judged on thresholds taken from the spread over other gust seeds."""


@pytest.mark.parametrize(("name", "airframe"), GUST_JUDGED, ids=[f"{n}-{a}" for n, a in GUST_JUDGED])
def test_gust_thresholds_follow_the_measured_spread(name, airframe):
    """Each threshold of a gust row lies between the mean + 4 and + 5 σ of the spread that
    `hexagen scenarios --spread` measures over 20 seeds it is not judged on (of one flight; of the
    mean of the scenario's flights where it judges their mean, the worst tilt of one): a spread that
    moves, or a threshold loosened or tightened by hand, fails here."""
    from hexagen.verify.flight import scenarios as S
    from hexagen.verify.flight.fly import SPREAD_SIGMAS, seed_spread, spread_bound

    sc = SCENARIOS[name]
    af = S.airframe(airframe)
    th = sc.thresholds_for(af)
    assert not sc.report_only_for(af)
    assert not set(sc.seeds) & set(range(101, 121))  # the spread's seeds are not the judged ones
    spread = seed_spread(sc, af)
    n = len(sc.runs()) if sc.judge == "mean" else 1
    for metric, values in spread.items():
        k = 1 if metric == "tilt_deg" else n  # the worst tilt is judged, not the mean
        lo, hi = spread_bound(values, k, SPREAD_SIGMAS), spread_bound(values, k, SPREAD_SIGMAS + 1)
        assert lo <= th[metric] <= hi, f"{name}: {metric} threshold {th[metric]} outside [{lo:.4g}, {hi:.4g}]"


def test_mean_judged_wind_offset_fails_a_wrong_prediction(monkeypatch):
    """wind-gusts judges the mean of its five flights' offsets: with the prediction moved by 30 % the
    scenario fails on that mean, and on nothing else."""
    from hexagen.verify.flight import fly as F
    from hexagen.verify.flight import scenarios as S

    true = S.steady_wind_offset
    monkeypatch.setattr(S, "steady_wind_offset", lambda af, sc, d, design=None: 1.3 * true(af, sc, d, design))
    r = F.run_scenario("wind-gusts", S.airframe("s550"))
    assert r.failures and all(f.startswith("mean of 5 flights: mean offset") for f in r.failures), r.failures


def test_zero_order_hold_integral_design_flies_as_the_euler_one():
    """tests/airframes/s550-zoh-integral.toml (s550-integral discretised by exact zero-order hold, so
    every term of its integral update weighs) flown in the plant: wind-gusts (the paper's circle in
    its wind, five gust seeds) passes and flies within 10 % of s550-integral's horizontal error and
    5 % of its vertical one (the same continuous design; at h = 10 ms the two discretisations differ
    at second order: measured 3 %)."""
    import dataclasses

    from hexagen.model.airframe import load_airframe
    from hexagen.verify.flight import scenarios as S
    from hexagen.verify.flight.fly import run_scenario

    sc = S.load_scenarios()["wind-gusts"]
    # judged by s550-integral's thresholds (its variant of the scenario: the same vehicle and tuning)
    sc = dataclasses.replace(sc, variants={**sc.variants, "s550-zoh-integral": sc.variants["s550-integral"]})
    euler = run_scenario(sc, load_airframe("model/airframes/s550-integral.toml"))
    zoh_af = load_airframe("tests/airframes/s550-zoh-integral.toml")
    assert zoh_af.discretisation == "zoh" and zoh_af.stem == "s550-zoh-integral"
    zoh = run_scenario(sc, zoh_af)
    assert euler.passed and zoh.passed, zoh.failures
    e, z = euler.summary(), zoh.summary()
    assert z["rms_xy_mean"] == pytest.approx(e["rms_xy_mean"], rel=0.10)
    assert z["rms_z_mean"] == pytest.approx(e["rms_z_mean"], rel=0.05)
    assert abs(z["tilt_worst"] - e["tilt_worst"]) < 1.0


def test_rotor_loss_scenarios_as_the_issue_asks():
    """Issue 26 item 5: each of the six rotors lost in hover; on the paper's circle in the paper's
    wind at least one rotor of each spin; within 1.0 m horizontally, tilt <= 30 deg, then a landing;
    the report comes late (PX4's failure detector needs time), not at the instant of the loss."""
    hover, circle = SCENARIOS["rotor-loss-hover"], SCENARIOS["rotor-loss-circle-wind"]
    assert sorted(hover.rotor_failure["channels"]) == [1, 2, 3, 4, 5, 6] and hover.trajectory == "hover"
    af = load_airframe(circle.airframe)
    spins = {r.spin for r in af.rotors if r.channel in circle.rotor_failure["channels"]}
    assert spins == {"cw", "ccw"} and circle.trajectory == "circle" and circle.radius == 4.0
    assert circle.wind_mean == 5.9 and circle.turbulence_w20 > 0 and circle.rotor_drag
    for sc in (hover, circle):
        th = sc.thresholds
        assert th["max_xy"] == 1.0 and th["tilt_deg"] == 30.0 and th["touchdown_speed"] <= 1.0
        assert sc.descent_rate > 0 and sc.descent_time > sc.rotor_failure["time"] and not sc.report_only
        assert sc.rotor_failure["report_delay"] >= 0.1 and sc.rotor_failure.get("reported", True)


def test_a_rotor_loss_never_reported_fails_the_scenario():
    """The same loss with the mixer never told (a vehicle without ESC telemetry): the six-rotor mixer
    keeps asking the dead rotor for thrust, and the scenario's rules refuse the flight; the five-rotor
    mixer is what holds it."""
    from dataclasses import replace

    sc = SCENARIOS["rotor-loss-hover"]
    told = fly(sc, lost_channel=1)
    silent = fly(replace(sc, rotor_failure=dict(sc.rotor_failure, reported=False)), lost_channel=1)
    assert told.passed, told.failures
    assert not silent.passed and silent.metrics.max_xy > 1.0 and silent.metrics.max_tilt_deg > 30.0
    print(f"channel 1 lost, told after 0.1 s: {told.metrics.max_xy:.3f} m, {told.metrics.max_tilt_deg:.1f} deg; "
          f"never told: {silent.metrics.max_xy:.3f} m, {silent.metrics.max_tilt_deg:.1f} deg")


def test_an_unreported_rotor_loss_is_found_by_the_generated_detector(results):
    """A vehicle without ESC telemetry (rotor-loss-hover-unreported: never told): the generated loss
    detector (hexa_loss_detector_step, run in every flight) names the lost rotor's own channel within
    DETECT_WITHIN_S, nothing before the loss, and the five-rotor mixer it switches to holds the
    scenario's rules (test_scenario judges the flights)."""
    from hexagen.verify.flight.scenarios import DETECT_WITHIN_S

    sc = SCENARIOS["rotor-loss-hover-unreported"]
    assert not sc.rotor_failure.get("reported", True) and sc.rotor_failure["detect"]
    assert sorted(sc.rotor_failure["channels"]) == [1, 2, 3, 4, 5, 6]
    for a in sc.airframes():
        for f in results[(sc.name, a)].flights:
            d, t = f.trajectory.detected, f.trajectory.t
            t_fail = sc.rotor_failure["time"]
            assert not np.any(d[t < t_fail - 1e-9]), (a, f.lost_channel)
            named = d[(t >= t_fail + DETECT_WITHIN_S - 1e-9)]
            assert named.size and np.all(named == f.lost_channel), (a, f.lost_channel, set(named))
            first = t[np.argmax(d != 0)] - t_fail
            print(f"{a} channel {f.lost_channel}: found after {first * 1000:.0f} ms, "
                  f"largest xy error {f.metrics.max_xy:.3f} m")


def test_the_loss_detector_names_no_rotor_in_any_other_flight(results):
    """The detector runs in every scenario flight: in those without a lost rotor (gusts, noise and
    delay, steps, the mass, inertia, motor-constant and motor-lag errors) it names nothing; where a
    rotor is lost and reported, it names nothing before the loss and never another rotor."""
    for name, a in CASES:
        sc = SCENARIOS[name]
        for f in results[(name, a)].flights:
            d, t = f.trajectory.detected, f.trajectory.t
            if not sc.rotor_failure:
                assert not np.any(d), (name, a, f.direction_deg, f.seed, set(d))
            else:
                assert not np.any(d[t < sc.rotor_failure["time"] - 1e-9]), (name, a, f.lost_channel)
                assert set(d) <= {0, f.lost_channel}, (name, a, f.lost_channel, set(d))


def test_the_loss_detector_names_no_rotor_over_uncertain_vehicles():
    """Campaign runs of circle-gusts (the most testing of the shipped campaigns for the detector: an
    uncertain vehicle, inertia +-20 %, motor constant -10..+5 %, motor lag 10-50 ms, a period of
    delay half the time, gusts, sensor noise, a start tilted by a few degrees): none names a rotor.
    Before the detector's model-error and timing allowances (codegen/failure.py), 23 of the first 100
    runs named one in their first 0.25 s."""
    from hexagen.verify.campaign import montecarlo as MC

    c = MC.load_campaign("circle-gusts")
    named = {}
    for run in range(60):
        _, traj = MC.fly_run(c, run)
        if np.any(traj.detected):
            named[run] = (float(traj.t[np.argmax(traj.detected != 0)]), int(traj.detected.max()))
    assert not named, f"runs that named a rotor (time s, channel): {named}"


def test_the_rotor_loss_rules_refuse_just_past_their_limits():
    """max_xy and touchdown_speed (metrics.judge): just past each limit refused, just inside passed; a
    vehicle that never came down refused."""
    from dataclasses import replace

    from hexagen.verify.flight import metrics as M

    th = {"rms_xy": 1.0, "rms_z": 1.0, "tilt_deg": 30.0, "max_xy": 1.0, "touchdown_speed": 1.0}
    base = M.Metrics(rms=(0.01, 0.01, 0.01), max_abs=(0.1, 0.1, 0.1), rms_xy=0.02, max_tilt_deg=10.0,
                     rms_yaw_deg=1.0, mean_tilt_deg=1.0, saturated_fraction=0.5, diverged=False, max_xy=0.5,
                     touchdown_speed=0.5)
    assert not M.judge(base, th, False)
    assert not M.judge(replace(base, max_xy=0.999, touchdown_speed=0.999), th, False)
    assert any("horizontal error" in f for f in M.judge(replace(base, max_xy=1.001), th, False))
    assert any("touchdown" in f for f in M.judge(replace(base, touchdown_speed=1.001), th, False))
    assert any("never came down" in f for f in M.judge(replace(base, touchdown_speed=float("nan")), th, False))
    hover = fly("hover").metrics  # 3 m up throughout: no touchdown to measure
    assert np.isnan(hover.touchdown_speed) and hover.max_xy < 0.001
