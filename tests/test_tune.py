"""`hexagen tune` (verify/campaign/tune.py): the budget's parsing, the choice inside the budget,
the shipped tuned airframe reproduced by the command, and a budget that cannot be met."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT
from hexagen.codegen.design import build_design
from hexagen.model.airframe import load_airframe
from hexagen.verify.campaign import tune as T

SHIPPED = ROOT / "model" / "airframes" / "s550-tuned.toml"


def _shipped_budget() -> str:
    return SHIPPED.read_text().split("--budget ", 1)[1].split("`", 1)[0]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """What `hexagen tune` computes for the shipped file: (airframe, budget, Tuned, text, flown)."""
    af = load_airframe("s550-integral")
    budget = T.parse_budget(_shipped_budget())
    try:  # a tuning that refuses is the tests' failure, not a fixture error
        t, text, flown = T.tune_and_fly(af, budget, _shipped_budget(), "s550-tuned", tmp_path_factory.mktemp("tune"))
    except T.TuneError as exc:
        return exc
    return af, budget, t, text, flown


def _ok(tuned):
    assert not isinstance(tuned, Exception), f"hexagen tune refused the shipped budget: {tuned}"
    return tuned


def test_budget_parses_and_refuses_in_one_line():
    assert T.parse_budget("thrust=0.63N,torque=0.42/0.22/0.0079") == {
        "thrust": 0.63, "torque x": 0.42, "torque y": 0.22, "torque z": 0.0079}
    assert T.parse_budget("torque=0.1Nm") == {"torque x": 0.1, "torque y": 0.1, "torque z": 0.1}
    for bad, why in (("thrust=-1N", "must be > 0"), ("speed=3", "unknown key"), ("thrust=abc", "not a number"),
                     ("torque=1/2", "one value or three"), ("", "empty")):
        with pytest.raises(T.TuneError, match=why) as e:
            T.parse_budget(bad)
        assert "\n" not in str(e.value)


def test_shipped_budget_is_the_rule_on_the_sih_record():
    """The shipped budget: thrust 1.5 x the stock cascade's σ, each torque 2 x the stock's or 2 % of
    that axis's torque limit, whichever is larger, the stock figures from the recorded SIH boot
    (docs/px4-sitl-s550-integral.json), two significant digits."""
    rec = next(r for r in json.loads((ROOT / "docs" / "px4-sitl-s550-integral.json").read_text())
               if r["controller"] == "stock")
    limit = build_design(load_airframe("s550-integral")).torque_limit_nm
    want = {"thrust": 1.5 * rec["thrust_std_n"],
            **{f"torque {a}": max(2 * rec["torque_std_nm"][i], 0.02 * limit[i]) for i, a in enumerate("xyz")}}
    got = T.parse_budget(_shipped_budget())
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == float(f"{v:.2g}"), (k, got[k], v)


def test_choice_is_the_least_tracking_error_inside_the_budget(tuned):
    """Per subsystem the least tracking error inside the budget it was chosen in (the budget, or where
    the compiled loop overshot it, the tightened one), and the compiled loop inside the budget."""
    _af, budget, t, _text, flown = _ok(tuned)
    cands = t.candidates
    for name, what in T.DRIVES.items():
        k = t.chosen[name]
        assert k.effort <= t.target[what] <= budget[what]
        assert flown[what] <= budget[what]
        inside = [c for c in cands[name] if c.effort <= t.target[what]]
        assert k.tracking == min(c.tracking for c in inside)
        assert k.gamma <= T.GAMMA_MARGIN * (k.gamma_max or math.inf)
        assert k in t.fronts[name] or k.current  # on the trade-off front


def test_shipped_tuned_airframe_is_what_tune_writes(tuned):
    """`hexagen tune --airframe s550-integral --budget ... --out model/airframes/s550-tuned.toml`
    reproduces the shipped file byte for byte, and its design meets the budget."""
    _af, budget, _t, text, _flown = _ok(tuned)
    assert text == SHIPPED.read_text()
    w = build_design(load_airframe(SHIPPED)).noise_prediction["wrench"]
    assert w["thrust_std_n"] <= budget["thrust"]
    for i, a in enumerate("xyz"):
        assert w["torque_std_nm"][i] <= budget[f"torque {a}"]


def test_a_budget_that_cannot_be_met_is_one_line_exit_2(tmp_path):
    out = tmp_path / "t.toml"
    r = subprocess.run([sys.executable, "-m", "hexagen", "tune", "--airframe", "s550-integral",
                        "--budget", "thrust=0.05N", "--out", str(out)], capture_output=True, text=True,
                       cwd=Path(ROOT))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "thrust 0.05 N cannot be met" in lines[0] and "least predicted" in lines[0]
    assert not out.exists()


def test_design_notes_quote_the_tuned_file():
    """docs/design.md quotes the tuned file's own comments (which the command reproduces)."""
    import re

    notes = " ".join((ROOT / "docs" / "design.md").read_text().split())
    quotes = re.findall(r'"(predicted [a-z ]+ sigma [\d.]+ -> [\d.]+)"', notes)
    assert len(quotes) == 2
    for q in quotes:
        assert q in SHIPPED.read_text(), q
