"""Monte-Carlo campaigns: campaign files validated in one line, draws from (seed, run) alone,
determinism, a campaign on a LocalCluster, resume after the client is killed, a clear error
when workers die, re-flying one run, the success-rate intervals."""

from __future__ import annotations

import dataclasses
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import stats

from conftest import ROOT
from hexagen.verify.campaign.montecarlo import CampaignError, draw, fly_run, load_campaign, shipped_campaigns
from hexagen.verify.campaign.report import success_rate
from hexagen.verify.campaign.runner import Job, RunnerError, execute, results, write_results

SHORT = """\
name = "short"
scenario = "wind"
duration = 4.0
settle_time = 1.0
batch = {batch}

[parameters.mass]
dist = "normal"
mean = 1.0
std = 0.05
min = 0.85
max = 1.15

[parameters.wind_mean]
dist = "uniform"
low = 0.0
high = 6.0

[parameters.turbulence_w20]
dist = "uniform"
low = 0.0
high = 6.0

[parameters.delay]
dist = "choice"
values = [0, 1]

[parameters.noise_pos]
dist = "constant"
value = 0.01
"""
"""A 4-second flight in wind: cheap enough for tens of flights per test."""


def short_campaign(tmp_path, batch=3, name="short.toml"):
    path = tmp_path / name
    path.write_text(SHORT.format(batch=batch))
    return path


def hexagen(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hexagen", *args], cwd=ROOT, capture_output=True, text=True,
                          check=False, **kw)


# -- campaign files -------------------------------------------------------------------------

BAD = [
    ("colour = 1\nscenario = 'wind'\n", "colour", "unknown key"),
    ("name = 'x'\n", "scenario", "missing"),
    ("scenario = 'windy'\n", "scenario", "unknown scenario"),
    ("scenario = 'wind'\n[parameters.weight]\ndist = 'uniform'\nlow = 0\nhigh = 1\n", "parameters.weight",
     "unknown parameter"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'uniform'\nlow = 1.2\nhigh = 0.8\n", "parameters.mass.high",
     "must be > low"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'uniform'\nlow = -0.1\nhigh = 1.1\n", "parameters.mass",
     "must lie in (0, inf)"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'normal'\nmean = 1\nstd = 0.1\n", "parameters.mass",
     "a normal needs min and max"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'normal'\nmean = 1\nstd = 0\nmin = 0.5\nmax = 1.5\n",
     "parameters.mass.std", "must be > 0"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'lognormal'\n", "parameters.mass.dist", "must be one of"),
    ("scenario = 'wind'\n[parameters.mass]\ndist = 'uniform'\nlow = 0.9\n", "parameters.mass.high", "missing"),
    ("scenario = 'wind'\n[parameters.delay]\ndist = 'choice'\nvalues = [0, 2]\n", "parameters.delay.values[1]",
     "outside the range"),
    ("scenario = 'wind'\n[parameters.delay]\ndist = 'uniform'\nlow = 0\nhigh = 1\n", "parameters.delay.dist",
     "integer parameter"),
    ("scenario = 'wind'\n[parameters.gamma_z]\ndist = 'uniform'\nlow = 0\nhigh = 1000\n", "parameters.gamma_z",
     "below gamma_max"),
    ("scenario = 'wind'\n[parameters.inertia]\ndist = 'constant'\nvalue = 1\n[parameters.Ix]\ndist = 'constant'\n"
     "value = 1\n", "parameters.Ix", "conflicts with parameters.inertia"),
    ("scenario = 'wind'\nseed = -1\n", "seed", "integer >= 0"),
    ("scenario = 'wind'\nduration = 5\nsettle_time = 6\n", "settle_time", "must be < duration"),
    ("scenario = 'wind'\n[report]\nenvelope = ['mass', 'k']\n", "report.envelope", "two different parameters"),
    ("scenario = 'wind'\n[success]\nrms_xy = 0\n", "success.rms_xy", "must be > 0"),
    ("scenario = 'wind'\nnoise_model = 'pink'\n", "noise_model", "must be one of"),
    ("scenario = 'wind'\nnoise_model = 'airframe'\n[parameters.noise_pos]\ndist = 'constant'\nvalue = 0.01\n",
     "parameters.noise_pos", "white-noise sigma"),
    ("scenario = 'wind\n", "(toml)", ""),
]


@pytest.mark.parametrize(("text", "field", "rule"), BAD, ids=[b[1] for b in BAD])
def test_bad_campaign_files_fail_in_one_line(tmp_path, text, field, rule):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(CampaignError) as exc:
        load_campaign(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {field}: "), msg
    assert rule in msg, msg


def test_bad_campaign_file_exits_2_and_writes_nothing(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("scenario = 'wind'\n[parameters.mass]\ndist = 'uniform'\nlow = 1.2\nhigh = 0.8\n")
    out = tmp_path / "out"
    r = hexagen("campaign", str(path), "--runs", "3", "--out", str(out), "--workers", "0")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and f"{path}: parameters.mass.high: must be > low" in r.stderr
    assert not out.exists()


def test_shipped_campaigns_load():
    assert {"circle-gusts", "circle-gusts-tuned", "circle-wind", "gamma-study"} <= set(shipped_campaigns())
    for name in shipped_campaigns():
        c = load_campaign(name)
        assert c.parameters and c.path == name


# -- draws ---------------------------------------------------------------------------------

def test_draws_depend_on_seed_run_and_name_only(tmp_path):
    c = load_campaign(short_campaign(tmp_path))
    assert draw(c, 7) == draw(c, 7)
    assert draw(c, 7) != draw(c, 8)
    assert draw(c, 7, seed=1) != draw(c, 7, seed=2)
    # adding a parameter leaves every other parameter's draw as it was (common random numbers)
    more = tmp_path / "more.toml"
    first = "[parameters.k]\ndist = 'uniform'\nlow = 0.9\nhigh = 1.0\n\n"  # declared before the others
    more.write_text(SHORT.format(batch=3).replace("[parameters.mass]", first + "[parameters.mass]"))
    d1, d2 = draw(c, 3), draw(load_campaign(more), 3)
    assert "k" in d2 and all(d2[k] == v for k, v in d1.items())


def test_distributions_match_scipy(tmp_path):
    # truncated normal (inverse CDF) against scipy.stats.truncnorm; choice weights; uniform bounds
    path = tmp_path / "d.toml"
    path.write_text("scenario = 'wind'\n[parameters.mass]\ndist = 'normal'\nmean = 1.0\nstd = 0.1\nmin = 0.95\n"
                    "max = 1.2\n[parameters.delay]\ndist = 'choice'\nvalues = [0, 1]\nweights = [1, 3]\n"
                    "[parameters.wind_mean]\ndist = 'uniform'\nlow = 2\nhigh = 5\n")
    c = load_campaign(path)
    d = [draw(c, i) for i in range(4000)]
    mass = np.array([x["mass"] for x in d])
    assert mass.min() >= 0.95 and mass.max() <= 1.2
    ref = stats.truncnorm((0.95 - 1.0) / 0.1, (1.2 - 1.0) / 0.1, loc=1.0, scale=0.1)
    assert stats.kstest(mass, ref.cdf).pvalue > 1e-3
    delay = np.array([x["delay"] for x in d])
    assert set(delay) == {0.0, 1.0}
    assert np.mean(delay) == pytest.approx(0.75, abs=4 * math.sqrt(0.75 * 0.25 / 4000))
    wind = np.array([x["wind_mean"] for x in d])
    assert wind.min() >= 2 and wind.max() <= 5 and stats.kstest(wind, stats.uniform(2, 3).cdf).pvalue > 1e-3


def test_success_rate_intervals():
    # Wilson score interval written out (Wilson 1927) and Clopper-Pearson from beta quantiles
    k, n, z = 37, 50, stats.norm.ppf(0.975)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    r = success_rate(k, n)
    assert r.wilson == pytest.approx((centre - half, centre + half), rel=1e-9)
    assert r.exact == pytest.approx((stats.beta.ppf(0.025, k, n - k + 1), stats.beta.ppf(0.975, k + 1, n - k)),
                                    rel=1e-6)
    assert success_rate(10, 10).exact[1] == 1.0


# -- running -------------------------------------------------------------------------------

def _table(path):
    return pq.read_table(path).to_pylist()


def test_campaign_on_a_local_cluster_is_deterministic_and_refly_matches(tmp_path):
    camp = short_campaign(tmp_path)
    a = tmp_path / "a"
    r = hexagen("campaign", str(camp), "--runs", "14", "--seed", "5", "--workers", "2", "--out", str(a),
                "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "14 flights flown" in r.stdout
    assert (a / "report.md").exists() and (a / "figures" / "histograms.png").exists()
    report = (a / "report.md").read_text()
    assert "Clopper-Pearson" in report and f"hexagen fly --campaign {camp} --run" in report
    rows = _table(a / "results.parquet")
    assert [x["run"] for x in rows] == list(range(14))
    # the same seed in this process, without Dask, gives the same table bit for bit
    c = dataclasses.replace(load_campaign(camp), seed=5)
    b = Job(c, 14, tmp_path / "b")
    execute([b], None, progress=False)
    assert _table(write_results(b)) == rows
    # another seed, another table
    other = Job(dataclasses.replace(c, seed=6), 14, tmp_path / "other")
    execute([other], None, progress=False)
    assert _table(write_results(other)) != rows
    # any run re-flies alone to the same figures, from the command line too
    assert fly_run(c, 9)[0] == rows[9]
    r = hexagen("fly", "--campaign", str(camp), "--run", "9", "--seed", "5")
    assert r.returncode in (0, 1), r.stderr
    assert re.search(rf"^  rms_xy +{re.escape(repr(rows[9]['rms_xy']))}$", r.stdout, flags=re.MULTILINE), r.stdout


def test_campaign_on_an_existing_scheduler(tmp_path):
    # --scheduler uses a cluster someone else started, unchanged; the airframe travels with the tasks
    from dask.distributed import LocalCluster

    camp = short_campaign(tmp_path)
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        r = hexagen("campaign", str(camp), "--runs", "4", "--seed", "5", "--scheduler", cluster.scheduler_address,
                    "--out", str(tmp_path / "s"), "--no-progress")
        assert r.returncode == 0, r.stderr
        assert len(cluster.scheduler.workers) == 1  # still the cluster it was
    c = dataclasses.replace(load_campaign(camp), seed=5)
    assert _table(tmp_path / "s" / "results.parquet")[3] == fly_run(c, 3)[0]


def test_resume_after_the_client_is_killed(tmp_path):
    camp = short_campaign(tmp_path, batch=1)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hexagen", "campaign", str(camp), "--runs", "40", "--seed", "2", "--workers", "1",
           "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "parts").glob("part-*.parquet"))) >= 3:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its local cluster, mid-campaign
        proc.communicate()
    done = len(list((out / "parts").glob("part-*.parquet")))
    assert 3 <= done < 40, f"{done} parts: the kill did not land mid-campaign"
    for part in (out / "parts").glob("part-*.parquet"):  # a killed writer leaves only a temporary name
        assert pq.read_table(part).num_rows == 1
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    flown = int(r.stdout.split("campaign: ")[1].split()[0])
    assert 0 < flown <= 40 - done
    rows = _table(out / "results.parquet")
    assert [x["run"] for x in rows] == list(range(40))  # complete, no duplicates
    c = dataclasses.replace(load_campaign(camp), seed=2)
    for i in (0, 39):
        assert fly_run(c, i)[0] == rows[i]


def _dies_on_run_3(campaign, runs):
    from hexagen.verify.campaign.montecarlo import fly_batch

    if 3 in runs:
        os._exit(13)  # the worker process dies, as on a segfault or the OOM killer
    return fly_batch(campaign, runs)


def test_dead_workers_fail_clearly_and_keep_finished_batches(tmp_path):
    import dask

    from hexagen.verify.campaign.runner import dask_client

    c = load_campaign(short_campaign(tmp_path, batch=2))
    job = Job(c, 8, tmp_path / "out")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), dask_client(workers=2) as client, \
            pytest.raises(RunnerError, match=r"workers died while flying runs \d+-\d+ of .*rerun the same command"):
        # runs 2-3 kill their worker; tasks queued on that worker die with it, so the first
        # batch reported may be another
        execute([job], client, progress=False, batch_fn=_dies_on_run_3)
    with pytest.raises(RunnerError, match="missing"):
        results(job)
    # what finished is kept: a rerun flies only the dead batch (and any never started)
    before = {p.name for p in (job.out / "parts").glob("part-*.parquet")}
    assert "part-000001.parquet" not in before
    execute([job], None, progress=False)
    assert [x["run"] for x in _table(write_results(job))] == list(range(8))


def test_a_rerun_with_another_seed_into_the_same_folder_is_refused(tmp_path):
    c = load_campaign(short_campaign(tmp_path))
    execute([Job(c, 2, tmp_path / "o")], None, progress=False)
    with pytest.raises(RunnerError, match=r"manifest\.json: holds a campaign with another seed"):
        execute([Job(dataclasses.replace(c, seed=99), 2, tmp_path / "o")], None, progress=False)


def _block(name: str) -> re.Pattern:
    return re.compile(rf"<!-- campaign {name} -->\n(.*?)\n<!-- end of campaign -->", re.DOTALL)


def _last_digit(figure: str) -> float:
    """One unit of a printed figure's last digit: 0.03763 -> 1e-5, 99.60 -> 0.01, 996 -> 1, 3.2e-05 -> 1e-06."""
    mantissa, _, exp = figure.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (-decimals + (int(exp) if exp else 0))


def _figures(text: str) -> list[str]:
    return re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)


@pytest.mark.parametrize("name", ["circle-gusts", "circle-gusts-tuned", "rotor-loss"])
def test_readme_campaign_figures_are_current(tmp_path, name):
    """docs/campaigns.md's figures of the airframe to fly (circle-gusts: s550-integral; circle-gusts-
    tuned: s550-tuned with EKF2's noise; 1000 uncertain vehicles in gusty wind with rotor drag) are
    what `hexagen campaign NAME --runs 1000 --seed 1` writes into report.md: its success line and
    percentile table, flown again here (in this process)."""
    from hexagen.verify.campaign.report import write_report

    readme = (ROOT / "docs" / "campaigns.md").read_text()
    assert f"hexagen campaign {name} --runs 1000 --seed 1" in readme
    block = _block(name).search(readme)
    assert block, f"docs/campaigns.md has no <!-- campaign {name} --> block"
    c = dataclasses.replace(load_campaign(name), seed=1)
    job = Job(c, 1000, tmp_path / "cg")
    execute([job], None, progress=False)
    write_results(job)
    report = write_report(job, results(job)).read_text()
    success = next(line for line in report.splitlines() if line.startswith("**Success rate"))
    table = report.split("## Percentiles", 1)[1].strip().split("\n\n", 1)[0]
    fresh = success + "\n\n" + table
    want, got = _figures(block.group(1)), _figures(fresh)
    assert len(want) == len(got), (block.group(1), fresh)
    # A campaign of a given seed is deterministic (the same draws, the same compiled C and plant): only
    # the last bits of libm's and NumPy's transcendental functions may differ between CPUs, which move
    # a figure printed to 4 significant digits by at most its own rounding, one unit of its last digit.
    # One vehicle changing its verdict moves the rate by 0.1 %: that is a change, and fails here.
    for a, b in zip(want, got, strict=True):
        assert abs(float(a) - float(b)) <= _last_digit(a) * (1 + 1e-9), f"README {a} vs fresh {b}\n{fresh}"


# -- the airframe's [noise] (Gauss-Markov, EKF2's) ---------------------------------------------

GM = """\
name = "gm"
scenario = "wind"
noise_model = "airframe"
duration = {duration}
settle_time = 1.0

[parameters.noise_scale]
dist = "constant"
value = {scale}
"""


def gm_campaign(tmp_path, duration=4.0, scale=0.5):
    path = tmp_path / "gm.toml"
    path.write_text(GM.format(duration=duration, scale=scale))
    return load_campaign(path)


def test_airframe_noise_campaign_feeds_gauss_markov_processes(tmp_path):
    """noise_model "airframe": each state's error is a first-order Gauss-Markov process of the
    airframe's τ and noise_scale times its σ. Against its closed forms (not the generator): the
    stationary σ, and the lag-1 autocorrelation exp(-h/τ) (0: white, for τ = 0). 2,000 s: the
    sample σ of a process of τ ≤ 2.1 s is then within ~3 % (476 correlation times), the 13-s yaw
    angle's within ~8 %; the lag-1 correlation within ~0.005."""
    from hexagen.model.airframe import NOISE_SLOTS
    from hexagen.verify.campaign.montecarlo import inputs

    c = gm_campaign(tmp_path, duration=2000.0, scale=0.5)
    af = c.airframe
    x = inputs(c, af, draw(c, 0))
    assert x.noise is not None and x.noise.shape == (x.ref.shape[0], 12)
    for j, (kind, axis) in enumerate(NOISE_SLOTS):
        sigma, tau = 0.5 * af.noise[f"{kind}_std"][axis], af.noise[f"{kind}_tau"][axis]
        v = x.noise[:, j]
        rho = float(np.corrcoef(v[:-1], v[1:])[0, 1])
        assert abs(rho - (math.exp(-af.h / tau) if tau > 0 else 0.0)) < 0.01, (kind, axis, rho)
        tol = 0.25 if tau > 5 else 0.1
        assert abs(float(np.std(v)) / sigma - 1) < tol, (kind, axis, float(np.std(v)), sigma)


def test_airframe_noise_campaign_judges_the_wind_share_and_the_noise_share(tmp_path):
    """The error splits into the noise-free twin's (the wind's share) and the rest (the noise's): with
    noise_scale 0 the noise's share is nothing and the wind's the whole error; with noise, a
    prediction made too small fails the run on the noise's share, and the twin is the same run
    without noise."""
    c0 = gm_campaign(tmp_path, scale=0.0)
    row0, _ = fly_run(c0, 0)
    assert row0["rms_xy_noise"] == 0.0 and row0["rms_z_noise"] == 0.0
    assert row0["rms_xy_wind"] == pytest.approx(row0["rms_xy"], rel=1e-12)
    c = gm_campaign(tmp_path, scale=1.0)
    row, _ = fly_run(c, 0)
    assert row["rms_xy_noise"] > 0 and row["rms_z_noise"] > 0
    assert row["rms_xy_wind"] == pytest.approx(row0["rms_xy_wind"], rel=1e-12)  # the same twin
    small = dataclasses.replace(c, noise_error=(row["rms_xy_noise"] / 2, row["rms_z_noise"] / 2))
    bad, _ = fly_run(small, 0)
    assert not bad["success"] and "noise's share rms_xy" in bad["failure"] and "noise's share rms_z" in bad["failure"]


def test_campaign_prose_is_the_campaign_files():
    """docs/campaigns.md's success limits of circle-gusts, the noise prediction of circle-gusts-tuned (the
    design's, from s550-tuned's [noise]) and the noise share's margin are the campaign files' and the
    code's."""
    from hexagen.verify.campaign.montecarlo import NOISE_SHARE_MARGIN

    text = " ".join((ROOT / "docs" / "campaigns.md").read_text().split())
    m = re.search(r"Success is horizontal RMS < (\d+) cm, vertical < (\d+) cm, tilt < (\d+)°, bounded", text)
    assert m, "docs/campaigns.md: circle-gusts' success sentence is gone"
    success = load_campaign("circle-gusts").success
    assert [float(x) for x in m.groups()] == [100 * success["rms_xy"], 100 * success["rms_z"], success["tilt_deg"]]
    m = re.search(r"for `s550-tuned` the design predicts (\d+) cm horizontally and ([\d.]+) cm vertically from the "
                  r"noise alone", text)
    assert m, "docs/campaigns.md: the noise prediction's sentence is gone"
    xy, z = load_campaign("circle-gusts-tuned").noise_error
    assert m.groups() == (f"{100 * xy:.0f}", f"{100 * z:.1f}")
    m = re.search(r"must stay within ([\d.]+) times the design's prediction at the run's `noise_scale`", text)
    assert m and float(m.group(1)) == NOISE_SHARE_MARGIN
    m = re.search(r"A run fails on the noise's share only past ([\d.]+) times the prediction", text)
    assert m and float(m.group(1)) == NOISE_SHARE_MARGIN
