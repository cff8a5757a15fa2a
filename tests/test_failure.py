"""Design-time rotor-failure analysis (codegen/failure.py) against an independent algorithm and the
published facts: scipy's linear programming (HiGHS) for the attainable thrust, yaw torque and the
wrench set's boundary, and Du, Quan and Cai (arXiv:1307.0276) for what each spin pattern keeps."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

from hexagen.codegen.failure import acai, analyse, zonotope
from hexagen.model.allocation import allocation_matrix


def _lp_reach(M, af, dead, rows, target, free=None, sense=0.0):
    """linprog: rotor thrusts in the box (the dead one 0) with M[rows] f = target; with `free` (a row
    index) maximise (sense -1) or minimise (+1) that row instead of fixing it. The optimum or None."""
    n = M.shape[1]
    bounds = [(0.0, 0.0) if j == dead else (af.thrust_min, af.thrust_max) for j in range(n)]
    eq_rows = [r for r in rows if r != free]
    c = np.zeros(n) if free is None else sense * M[free]
    res = linprog(c, A_eq=M[eq_rows], b_eq=[target[rows.index(r)] for r in eq_rows], bounds=bounds,
                  method="highs")
    if res.status != 0:
        return None
    return float(M[free] @ res.x) if free is not None else res.x


def _inside(M, af, dead, rows, point) -> bool:
    return _lp_reach(M, af, dead, list(rows), list(point)) is not None


def test_the_alternating_hexacopter_keeps_hover_not_yaw_after_any_failure(designs):
    """Du et al.: the PNPNPN hexacopter (s550, the paper's) has ACAI 0 after any one rotor fails (the
    four axes are no longer all controllable) and can hover with yaw released."""
    rf = designs["s550"].rotor_failures
    assert rf["nominal"]["acai"] > 0 and rf["nominal"]["keeps"] == "all four axes"
    assert len(rf["failures"]) == 6
    for r in rf["failures"]:
        assert r["acai"] == 0.0, r
        assert r["acai_yaw_released"] > 0.0 and r["hover_margin"] > 1.0, r
        assert r["keeps"] == "thrust, roll and pitch (yaw released)"


@pytest.mark.parametrize("name", ["s550", "typhoon-h480"])
def test_thrust_and_yaw_at_hover_equal_the_linear_programs(airframes, designs, name):
    af, rf = airframes[name], designs[name].rotor_failures
    M = np.array(designs[name].allocation)
    w = af.mass * af.gravity
    for dead, r in [(None, rf["nominal"]), *enumerate(rf["failures"])]:
        level = _lp_reach(M, af, dead, [0, 1, 2], [0.0, 0.0, 0.0], free=0, sense=-1.0)
        trimmed = _lp_reach(M, af, dead, [0, 1, 2, 3], [0.0, 0.0, 0.0, 0.0], free=0, sense=-1.0)
        assert r["thrust_max_level_n"] == pytest.approx(level, rel=1e-9)
        assert r["thrust_max_trimmed_n"] == pytest.approx(trimmed, rel=1e-9)
        lo = _lp_reach(M, af, dead, [0, 1, 2, 3], [w, 0.0, 0.0, 0.0], free=3, sense=1.0)
        hi = _lp_reach(M, af, dead, [0, 1, 2, 3], [w, 0.0, 0.0, 0.0], free=3, sense=-1.0)
        assert r["yaw_torque_at_hover_nm"] == pytest.approx([lo, hi], abs=1e-9)


@pytest.mark.parametrize("name", ["s550", "typhoon-h480"])
def test_acai_is_the_distance_to_the_boundary(airframes, designs, name):
    """The ball of radius ACAI about hover lies in the attainable set (LP feasibility of 0.999 ACAI in
    random directions) and 1.001 ACAI along the nearest facet's normal does not; an ACAI of 0 has
    a direction in which no wrench can be added at all."""
    af = airframes[name]
    M = np.array(designs[name].allocation)
    w = af.mass * af.gravity
    rng = np.random.default_rng(3)
    for dead in (None, 0, 3):
        for rows in ((0, 1, 2, 3), (0, 1, 2)):
            c, g = zonotope(M.tolist(), af.thrust_min, af.thrust_max, dead, rows)
            hover = np.array([w, 0.0, 0.0, 0.0][:len(rows)])
            a, normal = acai(c, g, hover.tolist())
            if a > 1e-9 * w:
                for u in rng.normal(size=(40, len(rows))):
                    assert _inside(M, af, dead, rows, hover + 0.999 * a * u / np.linalg.norm(u))
                assert not _inside(M, af, dead, rows, hover + 1.001 * a * np.array(normal))
            else:
                assert not _inside(M, af, dead, rows, hover + 1e-6 * w * np.array(normal))


def test_another_spin_pattern_keeps_all_four_axes_after_some_failures(airframes):
    """Du et al.: the PPNNPN hexacopter keeps all four axes after some single failures (and not after
    others). Checked here on s550's geometry with that spin pattern, each verdict by the LP too."""
    af = airframes["s550"]
    by_angle = sorted(af.rotors, key=lambda r: r.angle_deg)
    spins = dict(zip([r.angle_deg for r in by_angle], ["cw", "cw", "ccw", "ccw", "cw", "ccw"], strict=True))
    af2 = dataclasses.replace(af, rotors=tuple(dataclasses.replace(r, spin=spins[r.angle_deg]) for r in af.rotors))
    M = allocation_matrix(af2)
    w = af2.mass * af2.gravity
    rf = analyse(M.tolist(), af2.thrust_min, af2.thrust_max, w, [r.channel for r in af2.rotors])
    keeps = [r["keeps"] for r in rf["failures"]]
    assert "all four axes" in keeps and any(k != "all four axes" for k in keeps), keeps
    for dead, r in enumerate(rf["failures"]):
        small = 1e-3 * w
        probes = [np.r_[w, 0, 0, 0] + small * s * e for e in np.eye(4) for s in (1, -1)]
        all_in = all(_inside(M, af2, dead, (0, 1, 2, 3), p) for p in probes)
        assert all_in == (r["keeps"] == "all four axes"), (dead, r)


def test_design_json_and_the_report_carry_it(designs):
    from hexagen.codegen.report import format_report

    d = designs["s550"]
    text = format_report(d)
    assert "Rotor failures" in text and "thrust, roll and pitch (yaw released)" in text
    assert '"rotor_failures"' in d.to_json()


def test_design_notes_figures_are_the_designs(designs):
    """docs/design.md's S550 figures are design.json's (a redesign that moves them fails here)."""
    import re
    from pathlib import Path

    text = " ".join((Path(__file__).resolve().parents[1] / "docs" / "design.md").read_text().split())
    m = re.search(r"leaves ACAI 0 and yaw released ([\d.]+), hover margin ([\d.]+)x \(([\d.]+)x intact\), the yaw "
                  r"torque at hover one-sided \(\[(-[\d.]+), 0\] N m", text)
    assert m, "the S550 sentence of docs/design.md's failure analysis"
    rf = designs["s550"].rotor_failures
    first = rf["failures"][0]
    assert float(m.group(1)) == round(first["acai_yaw_released"], 2)
    assert float(m.group(2)) == round(first["hover_margin"], 2)
    assert float(m.group(3)) == round(rf["nominal"]["hover_margin"], 2)
    assert float(m.group(4)) == round(first["yaw_torque_at_hover_nm"][0], 3)
