"""Airframe loading: the shipped files load; broken files are rejected with one line naming
the file, the field and the rule, exit code 2 and no traceback."""

import re
import subprocess
import sys

import pytest

from conftest import AIRFRAMES, ROOT
from hexagen.model.airframe import AirframeError, load_airframe

BASE = (AIRFRAMES / "s550.toml").read_text()


def edit(old: str, new: str):
    def apply(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return apply


def drop_rotor(text: str) -> str:
    i = text.rindex("[[rotor]]")
    return text[:i]


def all_same_spin(text: str) -> str:
    return text.replace('spin = "ccw"', 'spin = "cw"')


# (id, transformation of s550.toml, field named, rule text)
BROKEN = [
    ("missing-key", edit("mass = 1.7118", "#"), "vehicle.mass", "missing required key"),
    ("unknown-key", edit("mass = 1.7118", "mass = 1.7118\nmas = 2"), "vehicle.mas", "unknown key"),
    ("unknown-section", edit("[vehicle]", "[extra]\na = 1\n[vehicle]"), "extra", "unknown key"),
    ("typo-tuning", edit("gamma = 38.9", "gama = 38.9"), "controller.z.gama", "unknown key"),
    ("wrong-type", edit("mass = 1.7118", 'mass = "heavy"'), "vehicle.mass", "must be a number"),
    ("bool-number", edit("mass = 1.7118", "mass = true"), "vehicle.mass", "must be a number"),
    ("nan", edit("mass = 1.7118", "mass = nan"), "vehicle.mass", "must be finite"),
    ("inf", edit("arm_length = 0.2675", "arm_length = inf"), "vehicle.arm_length", "must be finite"),
    ("mass-zero", edit("mass = 1.7118", "mass = 0.0"), "vehicle.mass", "must be > 0"),
    ("mass-negative", edit("mass = 1.7118", "mass = -1.0"), "vehicle.mass", "must be > 0"),
    ("inertia-len", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [0.0185, 0.0185]"),
     "vehicle.inertia", "list of 3"),
    ("inertia-triangle", edit("inertia = [0.0185, 0.0185, 0.0352]", "inertia = [0.01, 0.01, 0.05]"),
     "vehicle.inertia", "triangle inequality"),
    ("too-weak", edit("thrust_max = 9.0", "thrust_max = 2.0"), "motor.thrust_max", "cannot lift"),
    ("thrust-order", edit("thrust_min = 0.0", "thrust_min = 9.5"), "motor.thrust_min", "< motor.thrust_max"),
    ("thr-mdl-fac", edit("thrust_model_factor = 0.3", "thrust_model_factor = 1.5"),
     "motor.thrust_model_factor", "in [0, 1]"),
    ("five-rotors", drop_rotor, "rotor", "exactly 6"),
    ("same-spin", all_same_spin, "rotor", "rank 3 < 4"),
    ("colinear-rotors", lambda t: re.sub(r"angle_deg = [0-9.]+", "angle_deg = 0.0", t), "rotor", "rank"),
    ("bad-spin", edit('spin = "cw"', 'spin = "clockwise"'), "rotor[1].spin", 'must be "cw" or "ccw"'),
    ("dup-channel", edit("channel = 2", "channel = 1"), "rotor.channel", "each output channel 1..6 once"),
    ("channel-range", edit("channel = 2", "channel = 7"), "rotor[2].channel", "integer in 1..6"),
    ("Q-not-symmetric", edit("Q = [57.31, 16.35]", "Q = [[57.31, 1.0], [0.0, 16.35]]"),
     "controller.z.Q", "symmetric"),
    ("Q-indefinite", edit("Q = [57.31, 16.35]", "Q = [57.31, -16.35]"), "controller.z.Q",
     "positive semi-definite"),
    ("Q-size", edit("Q = [57.31, 16.35]", "Q = [57.31, 16.35, 1.0]"), "controller.z.Q", "list of 2"),
    ("R-zero", edit("R = 0.1413", "R = 0.0"), "controller.z.R", "must be > 0"),
    ("R-negative", edit("R = 1.0314", "R = -1.0314"), "controller.psi.R", "must be > 0"),
    ("h-zero", edit("h = 0.01 ", "h = 0.0 "), "controller.h", "must be > 0"),
    ("h-negative", edit("h = 0.01 ", "h = -0.01 "), "controller.h", "must be > 0"),
    ("gamma-negative", edit("gamma = 2.79", "gamma = -2.79"), "controller.theta.gamma", "must be >= 0"),
    ("gamma-too-big", edit("gamma = 11.93", "gamma = 45.3"), "controller.psi.gamma",
     "must be < gamma_max = 45.29"),
    ("unstabilisable", edit("Q = [57.31, 16.35]", "Q = [0.0, 16.35]"), "controller.z.Q",
     "does not stabilise"),
    ("discretisation", edit('discretisation = "euler"', 'discretisation = "tustin"'),
     "controller.discretisation", 'must be "euler" or "zoh"'),
    ("tilt", edit("max_tilt_deg = 35.0", "max_tilt_deg = 90.0"), "controller.max_tilt_deg", "(0, 90)"),
    ("toml-syntax", edit("mass = 1.7118", "mass = = 1.7118"), "(syntax)", "invalid TOML"),
    ("not-a-table", edit("[controller.z]", "[controller.zz]\n[controller.z]"), "controller.zz",
     "unknown key"),
]


@pytest.mark.parametrize("name", ["paper-sim", "s550", "typhoon-h480"])
def test_shipped_airframes_load(name):
    af = load_airframe(AIRFRAMES / f"{name}.toml")
    assert len(af.rotors) == 6 and af.name == name


def _check(path, field, rule):
    from hexagen.codegen.design import build_design

    with pytest.raises(AirframeError) as info:
        build_design(load_airframe(path))
    msg = str(info.value)
    assert msg.startswith(f"{path}: {field}: "), msg
    assert rule in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("case", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_airframe_is_rejected(tmp_path, case):
    name, transform, field, rule = case
    path = tmp_path / f"{name}.toml"
    path.write_text(transform(BASE))
    _check(path, field, rule)


def test_missing_file(tmp_path):
    _check(tmp_path / "nope.toml", "(file)", "no such file")


def test_suite_is_large_enough():
    assert len(BROKEN) >= 20


@pytest.mark.parametrize("command", ["design", "generate"])
def test_cli_reports_one_line_and_exit_2(tmp_path, command):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("mass = 1.7118", "mass = -3.0"))
    out = tmp_path / "out"
    args = ["--airframe", str(bad)] + (["--out", str(out)] if command == "generate" else [])
    r = subprocess.run([sys.executable, "-m", "hexagen", command, *args], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    assert r.stderr == f"error: {bad}: vehicle.mass: must be > 0, got -3\n"
    assert "Traceback" not in r.stderr
    assert not out.exists()
