"""The Design value, its JSON form and the `hexagen design` report."""

import json
import subprocess
import sys
from dataclasses import asdict

import numpy as np
import pytest

from conftest import ROOT
from hexagen.codegen.design import display_path


def run_design(*args):
    return subprocess.run([sys.executable, "-m", "hexagen", "design", "--airframe",
                           "model/airframes/paper-sim.toml", *args], cwd=ROOT, capture_output=True,
                          text=True, check=False)


def test_json_is_the_design(designs):
    r = run_design("--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == json.loads(designs["paper-sim"].to_json())
    assert json.loads(r.stdout) == json.loads(json.dumps(asdict(designs["paper-sim"])))


def test_report_prints_every_quantity(designs):
    r = run_design()
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for title in ("z (altitude)", "psi (yaw)", "x-theta", "y-phi"):
        assert f"== subsystem {title}" in out
    for key in ("A =", "B =", "K (u = K e, DARE)", "P (Abar' P Abar - P + Q = 0)", "L = B' P Abar",
                "gamma_max", "K - gamma L", "eig(A + BK)", "eig(A + B(K - gamma L))", "residuals: DARE",
                "Riccati difference eq. converged", "Theorem 1"):
        assert out.count(key) >= 4, key
    z = designs["paper-sim"].subsystem("z")
    assert f"{z.K[0]:.9g}" in out and f"{z.gamma_max:.9g}" in out


def test_subsystem_design_values(designs):
    """Structure the rest of the pipeline relies on: sizes, sign convention u = K e."""
    for d in designs.values():
        assert [s.name for s in d.subsystems] == ["z", "psi", "theta", "phi"]
        for s in d.subsystems:
            n = len(s.states) + (s.integral is not None)  # the augmented state [e; ξ]
            assert np.array(s.A).shape == (n, n) and np.array(s.B).shape == (n, 1)
            assert len(s.K) == len(s.L) == len(s.state_names) == n
            # u = K e: a positive position error must command a restoring (negative) input
            # for z and psi, and x-theta pitches nose down (theta > 0 accelerates +x): K_x < 0
            assert s.K[0] < 0 if s.name in ("z", "psi", "theta") else s.K[0] > 0
            np.testing.assert_allclose(s.robust_gain, np.array(s.K) - s.gamma * np.array(s.L), rtol=1e-12)


def test_provenance_names_the_file_alone(tmp_path, monkeypatch):
    """The rule: the file name alone, the same from any folder, for a shipped file or a copy."""
    assert display_path("model/airframes/s550.toml") == "s550.toml"
    monkeypatch.chdir(tmp_path)
    assert display_path(str(ROOT / "model/airframes/s550.toml")) == "s550.toml"
    assert display_path(str(tmp_path / "custom.toml")) == "custom.toml"


def test_generation_from_absolute_path_has_no_absolute_path(tmp_path):
    src = tmp_path / "frame.toml"
    src.write_bytes((ROOT / "model/airframes/s550.toml").read_bytes())
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe", str(src), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    for p in out.rglob("*"):
        if p.is_file():
            assert str(tmp_path) not in p.read_text(), p


@pytest.mark.parametrize("method", ["euler", "zoh"])
def test_both_discretisations_design(airframes, method):
    from dataclasses import replace

    from hexagen.codegen.design import build_design

    d = build_design(replace(airframes["s550"], discretisation=method))
    assert all(s.rho_robust < 1 for s in d.subsystems)


def test_report_shows_the_integral_design(designs):
    r = subprocess.run([sys.executable, "-m", "hexagen", "design", "--airframe", "model/airframes/s550-integral.toml"],
                       cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    for out in ("z", "psi", "x", "y"):
        assert f"integral action on {out} (augmented state int_{out}" in r.stdout
    assert r.stdout.count("integrator gain K_i - gamma L_i") == 4
    z = designs["s550-integral"].subsystem("z")
    assert f"{z.gamma_max:.9g}" in r.stdout and "states ['z', 'vz', 'int_z']" in r.stdout
    assert "integral action" not in run_design().stdout  # the paper's law: none
