"""Citations stay inside the project: every "erratum N" names an item of docs/design.md's
numbered list, and nothing cites a file outside the repository."""

import re
import subprocess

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
