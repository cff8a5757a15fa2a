"""The γ / Q study: the spectral radius against γ, the Q-scaled redesign, a Q-scale point flown,
and the README's study table, which a fresh run of its command must reproduce."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import ROOT, figures_close
from hexagen.codegen.design import build_design
from hexagen.model.airframe import load_airframe
from hexagen.verify.campaign.montecarlo import load_campaign, scaled_design
from hexagen.verify.campaign.study import gamma_grid, rho_of, run_study

README = (ROOT / "docs" / "campaigns.md").read_text()  # the guide that holds the study's table
README_STUDY = dict(file="gamma-study", subs=["z"], points=5, q_scales=[], runs=4, seed=1)
"""The arguments of the README's command `hexagen study gamma-study --gamma z --points 5 --runs 4 --seed 1`."""


def test_spectral_radius_against_gamma(designs):
    for d in designs.values():
        for sub in d.subsystems:
            assert rho_of(sub, 0.0) == pytest.approx(sub.rho_lqr, rel=1e-12)
            assert rho_of(sub, sub.gamma) == pytest.approx(sub.rho_robust, rel=1e-12)
            if sub.gamma_max is not None:
                assert rho_of(sub, sub.gamma_max * (1 - 1e-6)) < 1 <= rho_of(sub, sub.gamma_max * (1 + 1e-6))
            grid = gamma_grid(sub.gamma, sub.gamma_max, 5)
            assert grid[0] == 0 and len(grid) == 5 and (sub.gamma_max is None or max(grid) < sub.gamma_max)


def test_q_scaled_design_keeps_gamma_fraction(airframes):
    af = airframes["s550"]
    base = build_design(af)
    _, same = scaled_design(af, 1.0)
    for s, t in zip(base.subsystems, same.subsystems, strict=True):
        assert t.gamma == pytest.approx(s.gamma, rel=1e-9)
        np.testing.assert_allclose(t.K, s.K, rtol=1e-9)
    _, d4 = scaled_design(af, 4.0)
    for s, t in zip(base.subsystems, d4.subsystems, strict=True):
        np.testing.assert_allclose(t.Q, 4 * np.array(s.Q), rtol=1e-15)
        assert not np.allclose(t.K, s.K)  # a heavier Q is a stiffer LQR gain
        assert t.gamma / t.gamma_max == pytest.approx(s.gamma / s.gamma_max, rel=1e-9)


def test_q_scale_point_flies_its_redesign(tmp_path):
    from test_campaign import short_campaign

    c = load_campaign(short_campaign(tmp_path))
    report = run_study(c, [], 2, [4.0], 1, tmp_path / "study", None, progress=False)
    text = report.read_text()
    assert "## q_scale" in text and "| 4 |" in text and "| 1 (design) |" in text
    rows = [line for line in text.splitlines() if line.startswith("| 4 |") or line.startswith("| 1 (design)")]
    assert rows[0] != rows[1].replace("1 (design)", "4")  # the redesign flies other figures


def _table(text: str, heading: str) -> list[list[str]]:
    block = text.split(heading, 1)[1]
    lines = [line for line in block.strip().splitlines() if line.startswith("|")]
    rows = []
    for line in lines:
        if line.startswith("|---"):
            continue
        if rows and not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_readme_study_table_is_current(tmp_path):
    c = dataclasses.replace(load_campaign(README_STUDY["file"]), seed=README_STUDY["seed"])
    report = run_study(c, README_STUDY["subs"], README_STUDY["points"], README_STUDY["q_scales"],
                       README_STUDY["runs"], tmp_path / "study", None, progress=False)
    fresh = _table(report.read_text(), "## gamma_z")
    assert "hexagen study gamma-study --gamma z --points 5 --runs 4 --seed 1" in README
    readme = _table(README, "<!-- study gamma_z -->")
    assert len(readme) == len(fresh) and readme[0] == fresh[0]
    for r, f in zip(readme[1:], fresh[1:], strict=True):
        # the table prints 3 significant digits: drift beyond 2 % (or 2e-4 near zero) is a change
        assert all(figures_close(a, b) for a, b in zip(r, f, strict=True)), f"README {r} vs fresh {f}"


def test_airframe_of_the_study_is_the_paper_flight_tuning():
    c = load_campaign("gamma-study")
    af = c.airframe
    assert af.stem == "s550" and af.sha256 == load_airframe("s550").sha256
    assert af.tunings["z"].gamma == 38.9  # the paper's flight tuning, the γ the README discusses


def test_cli_study_end_to_end(tmp_path):
    """`hexagen study FILE --gamma z --points 3 --runs 2 --seed 4 --q-scale 2 --workers 0`, as a user
    types it: exit 0; the report's heading has the runs and the seed; gamma_z's table its three
    points and the design's, q_scale's the design and 2; a bad --gamma is one line and exit 2."""
    from test_campaign import hexagen, short_campaign

    camp = short_campaign(tmp_path)
    out = tmp_path / "out"
    r = hexagen("study", str(camp), "--gamma", "z", "--points", "3", "--runs", "2", "--seed", "4", "--q-scale", "2",
                "--workers", "0", "--no-progress", "--out", str(out))
    assert r.returncode == 0, r.stderr
    text = (out / "study.md").read_text()
    assert text.splitlines()[0] == "# Study short: 2 runs per point, seed 4"
    gz = _table(text.split("## q_scale")[0], "## gamma_z")
    assert [row[0] for row in gz[1:]][1] == "38.9 (design)" and len(gz) - 1 == 4, gz
    qs = _table(text, "## q_scale")
    assert [row[0] for row in qs[1:]] == ["1 (design)", "2"]
    bad = hexagen("study", str(camp), "--gamma", "w", "--workers", "0", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--gamma" in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_study_prose_figures_are_the_table():
    """The figures docs/campaigns.md's γ study quotes from its table (which test_readme_study_table_is_current
    flies again), at the prose's precision: the design's γ_z and its fraction of γ_max, the median
    vertical error at γ = 0, at the design's γ and the best, the thrust noise and its ratio, the
    saturated share beyond 0.4 γ_max, the spectral radius's range."""
    import re

    rows = {r[0]: r for r in _table(README, "<!-- study gamma_z -->")[1:]}
    design = next(r for k, r in rows.items() if k.endswith("(design)"))
    lqr = rows["0"]
    prose = " ".join(README.split("<!-- study gamma_z -->", 1)[1].split())

    def find(pattern):
        m = re.search(pattern, prose)
        assert m, f"docs/campaigns.md: no match for {pattern!r}"
        return m.groups()

    gamma, frac = find(r"the paper's γ_z = ([\d.]+) is ([\d.]+) γ_max")
    assert (gamma + " (design)", frac) == (design[0], design[1])
    z0, zd, zbest, at = find(r"with γ = 0 \(the plain LQR\) the median vertical error is ([\d.]+) cm, with the "
                             r"paper's γ ([\d.]+) cm, and the best, ([\d.]+) cm, is near ([\d.]+) γ_max")
    best = min(rows.values(), key=lambda r: float(r[6]))
    for x, r in ((z0, lqr), (zd, design), (zbest, best)):  # (the table's 3 digits, the prose's 2: within 2 %)
        assert figures_close(x, f"{100 * float(r[6]):g}"), (x, r)
    assert float(at) == float(best[1])
    nd, n0, times = find(r"The price is the thrust noise: ([\d.]+) N at the paper's γ against ([\d.]+) N for the "
                         r"LQR, ([\d.]+) times as much")
    assert figures_close(nd, design[9]) and figures_close(n0, lqr[9])
    assert figures_close(times, f"{float(design[9]) / float(lqr[9]):g}")
    beyond, sat_lo, sat_hi = find(r"Beyond ([\d.]+) γ_max the noise drives the rotors into their limits "
                                  r"\((\d+)-(\d+) % of the periods saturated\)")
    sat = [float(r[8]) for r in rows.values() if float(r[1]) >= float(beyond)]
    assert (int(sat_lo), int(sat_hi)) == (round(min(sat)), round(max(sat)))
    rho_lo, rho_hi = find(r"The spectral radius barely moves \(([\d.]+)-([\d.]+)\)")
    rho = [r[2] for r in rows.values()]
    assert (rho_lo, rho_hi) == (min(rho), max(rho))
    fast0, frac0, end = find(r"γ moves the fast mode, from ([\d.]+) at γ = 0 through 0 near ([\d.]+) γ_max "
                             r"to (-?\d+) at γ_max")
    import json

    import numpy as np

    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.px4.sitl import _by

    z = build_design(load_airframe("s550")).subsystem("z")
    A, B, K, L = (np.array(m, dtype=float).reshape(2, -1) for m in (z.A, z.B, z.K, z.L))

    def fast(f):
        return float(np.sort(np.linalg.eigvals(A + B @ (K.T - f * z.gamma_max * L.T)).real)[0])

    assert fast0 == f"{fast(0.0):.2f}" and abs(fast(float(frac0))) < 0.05 and round(fast(1 - 1e-9)) == int(end)
    (sih,) = find(r"flew about (\w+) times the thrust noise of PX4's stock controllers")
    rec = _by(json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text()))
    assert {"four": 4}[sih] == round(rec[("hexagen", False)].thrust_std_n / rec[("stock", False)].thrust_std_n)
