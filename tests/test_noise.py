"""The estimate's noise: the design-time prediction of the control effort and tracking error it
causes (codegen/noise.py), against a Monte-Carlo simulation of the law written out in numpy (its own
discretisation by scipy's expm, its own loop) and against long flights of the compiled C on the
truth plant with that noise; the flight's noise generator and the SIH measurement's fit against the
process's own definition."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from hexagen.codegen.design import build_design
from hexagen.model.airframe import load_airframe
from hexagen.model.vocabulary import VIRTUAL_INPUTS

PREDICTED = ("s550-integral", "s550", "typhoon-h480", "s550-tuned")


def _flown_plant_scipy(Ac, Bc, h, tau_motor):
    """The subsystem's chain (and the motors' lag) over one held period, by scipy's expm."""
    n = Ac.shape[0]
    q = n + (1 if tau_motor > 0 else 0)
    M = np.zeros((q + 1, q + 1))
    M[:n, :n] = Ac
    if tau_motor > 0:
        M[:n, n] = Bc[:, 0]
        M[n, n], M[n, q] = -1.0 / tau_motor, 1.0 / tau_motor
    else:
        M[:n, q] = Bc[:, 0]
    E = expm(h * M)
    return E[:q, :q], E[:q, q]


def _simulate_law(af, d, sub, chains=400, steps=4000, burn=600, seed=0):
    """u and the true errors of one subsystem, flown as the C runs its law: u = (K - γL)(x + ν)
    (+ the integral action, updated by K_ξ - γL_ξ times the integrator row of x + ν and u), the noise
    Gauss-Markov per state started stationary; `chains` independent flights side by side."""
    from hexagen.model.airframe import NOISE_SLOTS

    rng = np.random.default_rng(seed)
    idx = list(sub.states)
    n = len(idx)
    Ac = np.asarray(d.A_continuous)[np.ix_(idx, idx)]
    Bc = np.asarray(d.B_continuous)[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])]
    A, B = _flown_plant_scipy(Ac, Bc, af.h, af.time_constant)
    sig = np.array([af.noise[f"{NOISE_SLOTS[i][0]}_std"][NOISE_SLOTS[i][1]] for i in idx])
    tau = np.array([af.noise[f"{NOISE_SLOTS[i][0]}_tau"][NOISE_SLOTS[i][1]] for i in idx])
    a = np.array([math.exp(-af.h / t) if t > 0 else 0.0 for t in tau])

    def gauss_markov():
        nu = rng.standard_normal((chains, n)) * sig
        for _ in range(steps + burn):
            yield nu
            nu = a * nu + sig * np.sqrt(1 - a * a) * rng.standard_normal((chains, n))

    return _fly_law(sub, A, B, gauss_markov(), chains, burn)


def _fly_law(sub, A, B, noises, chains, burn):
    """u and the true errors of one subsystem flown as the C runs its law, u = (K - γL)(x + ν) plus the
    integral action (updated by K_ξ - γL_ξ times the integrator row of x + ν and u), on plant (A, B),
    the estimate's error ν of each step from `noises`; the first `burn` steps dropped."""
    n = len(sub.states)
    G = np.asarray(sub.robust_gain)
    p = np.zeros((chains, A.shape[0]))
    action = np.zeros(chains)
    us, errs = [], []
    for k, nu in enumerate(noises):
        meas = p[:, :n] + nu
        u = meas @ G[:n] + action
        if sub.integral:
            it = sub.integral
            action = action + G[n] * (meas @ np.asarray(it["update_state"]) + it["update_input"] * u)
        if k >= burn:
            us.append(u)
            errs.append(p[:, :n].copy())
        p = p @ A.T + np.outer(u, B)
    return np.concatenate(us), np.concatenate(errs)


def _noisy(name):
    af = load_airframe(name)
    assert af.noise is not None, f"{name}: the shipped airframe has no [noise]"
    return af, build_design(af)


@pytest.mark.parametrize("name", PREDICTED)
def test_prediction_against_the_law_simulated_in_numpy(name):
    """Each subsystem's σ of u and of its true errors, the Lyapunov solution against 1.6 million
    samples of the law flown in numpy (400 chains of 40 s): within 4 % (u) and 10 % (errors, whose
    slowest noise has τ up to 13 s: fewer independent samples)."""
    af, d = _noisy(name)
    pred = d.noise_prediction["subsystems"]
    for sub in d.subsystems:
        u, err = _simulate_law(af, d, sub)
        p = pred[sub.name]
        assert u.std() == pytest.approx(p["u_std"], rel=0.04), (name, sub.name)
        for i, e in enumerate(err.std(axis=0)):
            assert e == pytest.approx(p["error_std"][i], rel=0.10), (name, sub.name, sub.state_names[i])


@pytest.fixture(scope="module")
def noisy_flights():
    """600 s of hover (3 m, still air) of the compiled C against the truth plant, the estimate's
    noise the airframe's [noise], per predicted airframe."""
    from hexagen.verify.flight import scenarios as S
    from hexagen.verify.flight.fly import fly

    out = {}
    for name in PREDICTED:
        af, d = _noisy(name)
        sc = dataclasses.replace(S.load_scenarios()["hover"], airframe=name, duration=600.0, settle_time=30.0,
                                 noise_model="airframe")
        out[name] = (af, d, sc, fly(sc, af))
    return out


@pytest.mark.parametrize("name", PREDICTED)
def test_prediction_against_the_compiled_loop(noisy_flights, name):
    """The predicted σ of thrust, each torque and the x, y, z tracking errors against 600 s of the
    compiled loop on the truth plant (nonlinear, its motors' lag, the tilt compensation): within 15 %."""
    _af, d, sc, f = noisy_flights[name]
    tr = f.trajectory
    k = tr.t >= sc.settle_time
    w = tr.wrench[k].astype(float)
    err = (tr.s[:-1, 0:3] - tr.ref[:, 0:3])[k]
    p = d.noise_prediction
    flown = {"thrust": w[:, 0].std(), "torque x": w[:, 1].std(), "torque y": w[:, 2].std(),
             "torque z": w[:, 3].std(), "x": err[:, 0].std(), "y": err[:, 1].std(), "z": err[:, 2].std()}
    predicted = {"thrust": p["wrench"]["thrust_std_n"], "torque x": p["wrench"]["torque_std_nm"][0],
                 "torque y": p["wrench"]["torque_std_nm"][1], "torque z": p["wrench"]["torque_std_nm"][2],
                 "x": p["subsystems"]["theta"]["error_std"][0], "y": p["subsystems"]["phi"]["error_std"][0],
                 "z": p["subsystems"]["z"]["error_std"][0]}
    print(name, {q: f"{flown[q]:.4g} / {predicted[q]:.4g}" for q in flown})
    for q in flown:
        assert flown[q] == pytest.approx(predicted[q], rel=0.15), (name, q, flown[q], predicted[q])


def test_flight_noise_is_the_gauss_markov_process():
    """The flight's generator: each state's standard deviation and lag-1 correlation exp(-h/τ),
    within 4 standard errors of an AR(1)'s sample statistics (σ: √((1 + a²) / (1 - a²) / 2n))."""
    from hexagen.model.airframe import NOISE_SLOTS
    from hexagen.verify.flight.scenarios import gauss_markov_noise

    af = load_airframe("s550-integral")
    n = 200_000
    x = gauss_markov_noise(af.noise, n, af.h, seed=3)
    for i, (kind, axis) in enumerate(NOISE_SLOTS):
        sigma, tau = af.noise[f"{kind}_std"][axis], af.noise[f"{kind}_tau"][axis]
        a = math.exp(-af.h / tau) if tau > 0 else 0.0
        se = math.sqrt((1 + a * a) / (1 - a * a) / (2 * n))
        assert x[:, i].std() == pytest.approx(sigma, rel=4 * se), i
        rho = np.corrcoef(x[:-1, i], x[1:, i])[0, 1]
        assert rho == pytest.approx(a, abs=4 * math.sqrt((1 - a * a) / n) + 1e-9), i


@pytest.mark.parametrize("tau", [0.0, 0.5, 2.0])
def test_sih_fit_recovers_a_gauss_markov_process(tau):
    """`hexagen px4 noise`'s fit on a process of known σ and τ (3,000 s at 100 Hz)."""
    from hexagen.verify.px4.noise import DT, gauss_markov_fit

    rng = np.random.default_rng(5)
    a = math.exp(-DT / tau) if tau > 0 else 0.0
    n, sigma = 300_000, 0.07
    w = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = sigma * w[0]
    for k in range(1, n):
        x[k] = a * x[k - 1] + sigma * math.sqrt(1 - a * a) * w[k]
    s, t = gauss_markov_fit(x + 0.3)  # a bias is no noise
    assert s == pytest.approx(sigma, rel=0.05)
    assert t == (0.0 if tau == 0 else pytest.approx(tau, rel=0.15))


def test_design_holds_and_prints_the_prediction(tmp_path):
    from hexagen.codegen.report import format_report

    af, d = _noisy("s550-integral")
    text = format_report(d)
    assert f"thrust {d.noise_prediction['wrench']['thrust_std_n']:.4g} N" in text
    assert '"noise_prediction"' in d.to_json()
    quiet = build_design(dataclasses.replace(af, noise=None))
    assert quiet.noise_prediction is None and "no [noise] table: no prediction" in format_report(quiet)


def test_design_notes_quote_the_prediction_and_the_sih_record():
    """docs/design.md's comparison with SIH: the prediction as the design prints it, the measured
    figures as the recorded boot holds them (docs/px4-sitl-s550-integral.json)."""
    import json
    import re

    from conftest import ROOT

    text = " ".join((ROOT / "docs" / "design.md").read_text().split())
    m = re.search(r"it predicts a thrust σ of ([\d.]+) N and torque σ ([\d.]+) / ([\d.]+) / ([\d.]+) N m, where the "
                  r"recorded boot \(docs/px4-sitl-s550-integral.json\) measured ([\d.]+) N and ([\d.]+) / ([\d.]+) / "
                  r"([\d.]+) N m", text)
    assert m, "docs/design.md: the SIH comparison sentence is gone"
    got = [float(g) for g in m.groups()]
    _, d = _noisy("s550-integral")
    w = d.noise_prediction["wrench"]
    assert got[:4] == [float(f"{v:.4g}") for v in (w["thrust_std_n"], *w["torque_std_nm"])]
    rec = next(r for r in json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text())
               if r["controller"] == "hexagen" and not r["ground_truth"])
    assert got[4:] == [float(f"{v:.4g}") for v in (rec["thrust_std_n"], *rec["torque_std_nm"])]


def _stable_var(n, order, seed):
    """A vector autoregressive process of `order` lags on n states, coupled across states and lags
    (as EKF2's errors are), stable: its companion matrix' spectral radius below 0.99."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        lags = [np.diag(rng.uniform(0.5, 0.95, n)) + 0.08 * rng.standard_normal((n, n))]
        lags += [0.15 * rng.standard_normal((n, n)) for _ in range(order - 1)]
        comp = np.zeros((n * order, n * order))
        comp[:n, :] = np.hstack(lags)
        comp[n:, :-n] = np.eye(n * (order - 1))
        if max(abs(np.linalg.eigvals(comp))) < 0.99:
            g = rng.standard_normal((n, n))
            return lags, 1e-4 * (g @ g.T + n * np.eye(n))
    raise AssertionError("no stable process drawn")


def _var_series(lags, drive, steps, chains, rng):
    """`chains` realisations of the process side by side, (steps, chains, n), from rest (the caller
    drops a burn-in)."""
    n, order = drive.shape[0], len(lags)
    chol = np.linalg.cholesky(drive)
    hist = [np.zeros((chains, n)) for _ in range(order)]  # latest first
    out = np.empty((steps, chains, n))
    for k in range(steps):
        nu = sum(h @ L.T for h, L in zip(hist, lags, strict=True)) + rng.standard_normal((chains, n)) @ chol.T
        hist = [nu, *hist[:-1]]
        out[k] = nu
    return out


def test_var_prediction_against_the_law_simulated_in_numpy():
    """`noise.var_sigma` (the loop with a coupled two-lag noise in companion form, its stationary
    covariance by doubling) against that law flown in numpy with the same process realised (400
    chains of 40 s, after 6 s from rest), per subsystem of s550-tuned: within 4 %."""
    from hexagen.codegen.noise import var_sigma

    af, d = _noisy("s550-tuned")
    rng = np.random.default_rng(11)
    for k, sub in enumerate(d.subsystems):
        idx = list(sub.states)
        n = len(idx)
        lags, drive = _stable_var(n, 2, 20 + k)
        Ac = np.asarray(d.A_continuous)[np.ix_(idx, idx)]
        Bc = np.asarray(d.B_continuous)[np.ix_(idx, [VIRTUAL_INPUTS.index(sub.input)])]
        A, B = _flown_plant_scipy(Ac, Bc, af.h, af.time_constant)
        chains, steps, burn = 400, 4000, 600
        us, _ = _fly_law(sub, A, B, _var_series(lags, drive, steps + burn, chains, rng), chains, burn)
        assert us.std() == pytest.approx(var_sigma(af, sub, d.A_continuous, d.B_continuous,
                                                                   lags, drive), rel=0.04), sub.name


def test_var_of_one_diagonal_lag_is_the_gauss_markov_prediction():
    """The autoregressive path with one lag, diagonal a = exp(-h/τ), and a diagonal drive
    σ²(1 - a²): the independent Gauss-Markov noise of the [noise] table, so design.json's prediction
    to 1e-9, per subsystem of each predicted airframe."""
    from hexagen.codegen.noise import gauss_markov, state_noise, var_sigma

    for name in PREDICTED:
        af, d = _noisy(name)
        for sub in d.subsystems:
            ab = [gauss_markov(*state_noise(af, i), af.h) for i in sub.states]
            lags = [np.diag([a for a, _ in ab])]
            drive = np.diag([b * b for _, b in ab])
            got = var_sigma(af, sub, d.A_continuous, d.B_continuous, lags, drive)
            assert got == pytest.approx(d.noise_prediction["subsystems"][sub.name]["u_std"], rel=1e-9), (name, sub.name)


def test_sih_var_fit_recovers_a_known_process():
    """`var_fit` on two 'boots' of a known coupled two-lag process (each 100,000 samples, each with its
    own bias, which is no noise): every coefficient within 0.02, the drive within 3 %."""
    from hexagen.verify.px4.noise import var_fit

    lags, drive = _stable_var(3, 2, 7)
    rng = np.random.default_rng(3)
    boots = [_var_series(lags, drive, 101_000, 1, rng)[1000:, 0, :] + bias for bias in (0.4, -2.0)]
    got, got_drive = var_fit(boots, 2)
    for L, G in zip(lags, got, strict=True):
        np.testing.assert_allclose(G, L, atol=0.02)
    np.testing.assert_allclose(got_drive, drive, rtol=0.03, atol=0.03 * np.abs(drive).max())


def test_sih_var_prediction_of_independent_errors_is_the_tables():
    """`var_prediction` on error series that are the [noise] table's own independent Gauss-Markov
    processes (each state by its name, 300 s of three 'boots'): the VAR model recovers design.json's
    prediction of the wrench, within 6 % on every axis: the states are taken by their names."""
    from hexagen.codegen.noise import gauss_markov, state_noise
    from hexagen.verify.px4.noise import state_name, var_prediction

    af, d = _noisy("s550-tuned")
    rng = np.random.default_rng(9)
    sets = []
    for _ in range(3):
        e = {}
        for i in range(12):
            a, b = gauss_markov(*state_noise(af, i), af.h)
            w = rng.standard_normal(30_000) * b
            x = np.empty(30_000)
            x[0] = w[0] / math.sqrt(max(1 - a * a, 1e-12))
            for k in range(1, 30_000):
                x[k] = a * x[k - 1] + w[k]
            e[state_name(i)] = x
        sets.append(e)
    got = var_prediction(af, d, sets, 1)
    want = d.noise_prediction["wrench"]
    assert got["thrust_std_n"] == pytest.approx(want["thrust_std_n"], rel=0.06)
    for i in range(3):
        assert got["torque_std_nm"][i] == pytest.approx(want["torque_std_nm"][i], rel=0.06), i
