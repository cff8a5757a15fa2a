"""The mutation gate's catalogue stays applicable to the code as it is (the gate itself is
`make mutation`, a CI step: it runs each fault's test selection on a temporary copy)."""

from hexagen.verify.mutation import ROOT, check_applies, load_catalogue


def test_catalogue_applies_to_the_current_code():
    faults = load_catalogue()
    assert len(faults) >= 25
    assert len({f.name for f in faults}) == len(faults)
    for f in faults:
        assert check_applies(f) is None, (f.name, check_applies(f))
        assert f.old != f.new and f.tests


def test_catalogue_covers_every_stage():
    prefixes = {f.file.split("/")[0] for f in load_catalogue()}
    assert {"templates", "model", "codegen", "verify"} <= prefixes
    files = {f.file for f in load_catalogue()}
    assert {"templates/hexa_controller.c.j2", "templates/hexa_mixer.c.j2", "verify/oracle/reference.py",
            "model/truth_plant.py", "model/design_model.py"} <= files


def test_docs_count_the_catalogue():
    """docs/verification.md's fault counts are the catalogue's."""
    import re

    from conftest import ROOT

    text = (ROOT / "docs" / "verification.md").read_text()
    faults = load_catalogue()
    total = int(re.search(r"`make mutation`: (\d+) seeded faults", text).group(1))
    px4 = int(re.search(r"(\d+) of them are in the\s+PX4 module", text).group(1))
    assert (total, px4) == (len(faults), sum(f.px4 for f in faults))


def test_px4_faults_not_run_fail_the_gate_where_px4_is_required(monkeypatch, capsys):
    """Without a PX4 tree the gate reports its SIH faults as not run: exit 0 on a user's machine, but
    1 where HEXAGEN_REQUIRE_PX4 is set (CI with PX4's snapshot), so a PX4 fault cannot silently skip."""
    from hexagen.verify.mutation import main

    name = next(f.name for f in load_catalogue() if f.px4)
    monkeypatch.delenv("HEXAGEN_PX4_DIR", raising=False)
    monkeypatch.delenv("HEXAGEN_REQUIRE_PX4", raising=False)
    assert main(only=name) == 0
    assert "not run" in capsys.readouterr().out
    monkeypatch.setenv("HEXAGEN_REQUIRE_PX4", "1")
    assert main(only=name) == 1
    assert "did not run" in capsys.readouterr().err


def test_a_suite_run_stands_as_baseline_only_for_what_passed_in_it(tmp_path):
    """--suite-junit: pytest's own JUnit XML of a small suite (a pass, a parametrised test with one
    failing case, a skip, a class): only a selection all of whose tests passed is established; a
    file older than a project file is refused (not this checkout's run)."""
    import os
    import subprocess
    import sys

    import pytest

    from hexagen.verify.mutation import passed_in_suite, suite_results

    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_a.py").write_text(
        "import pytest\n"
        "def test_ok(): pass\n"
        "@pytest.mark.parametrize('n', [1, 2])\n"
        "def test_p(n): assert n == 1\n"
        "def test_s(): pytest.skip('no tool')\n"  # not a skip: the small suite's data
        "class TestC:\n"
        "    def test_d(self): pass\n")
    (tmp_path / "tests" / "test_b.py").write_text("def test_one(): pass\n")
    junit = tmp_path / "suite.xml"
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={junit}", "tests"],
                   cwd=tmp_path, capture_output=True, check=False)
    cases = suite_results(junit, root=tmp_path)
    verdicts = {s: passed_in_suite(s, cases) for s in (
        "tests/test_a.py::test_ok", "tests/test_a.py::test_p[1]", "tests/test_a.py::test_p", "tests/test_a.py::test_s",
        "tests/test_a.py::TestC::test_d", "tests/test_a.py::test_gone", "tests/test_a.py", "tests/test_b.py")}
    assert verdicts == {"tests/test_a.py::test_ok": True, "tests/test_a.py::test_p[1]": True,
                        "tests/test_a.py::test_p": False, "tests/test_a.py::test_s": False,
                        "tests/test_a.py::TestC::test_d": True, "tests/test_a.py::test_gone": False,
                        "tests/test_a.py": False, "tests/test_b.py": True}
    later = junit.stat().st_mtime + 10
    os.utime(tmp_path / "tests" / "test_b.py", (later, later))
    with pytest.raises(ValueError, match=r"test_b\.py"):
        suite_results(junit, root=tmp_path)


def test_gate_prints_its_time_per_area():
    """The gate's closing table: each area (a fault's name up to its colon) with its faults and the
    seconds they took, largest first."""
    from hexagen.verify.mutation import Fault, area, area_table

    f = Fault("px4 module: something", "x", "a", "b", ("t",))
    assert area(f) == "px4 module"
    table = area_table({"px4 module": [40.0, 50.0], "controller": [3.0, 4.0, 5.0]}).splitlines()
    assert table[1].split() == ["px4", "module", "2", "90"] and table[2].split() == ["controller", "3", "12"]


def test_cli_mutation_end_to_end(tmp_path):
    """`hexagen mutation --only TEXT --jobs 1` as a developer types it: the named fault run and killed,
    exit 0; `--suite-junit` naming no file: one line, exit 2."""
    from test_campaign import hexagen

    r = hexagen("mutation", "--only", "gate: a selection with a failing case", "--jobs", "1")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 of 1 faults killed, 0 not killed" in r.stdout
    bad = hexagen("mutation", "--only", "gate: a selection with a failing case", "--suite-junit",
                  str(tmp_path / "none.xml"))
    assert bad.returncode == 2 and bad.stderr.startswith("error: --suite-junit") and bad.stderr.count("\n") == 1


def test_faults_whose_tests_drive_the_sih_harness_run_in_the_serial_lane():
    """Every test file that boots PX4 or a stand-in of it (SIHSession, the SIH flights of
    verify/px4) or binds the ground station's port (EventListener) is one of the gate's serial lane
    (HARNESS_FILES, found here from the test files' sources): two of them at once would share the
    port 14550 and the PX4 tree, and a fault 'killed' by that clash would be no kill."""
    import re

    from hexagen.verify.mutation import HARNESS_FILES, Fault, _serial

    drives = re.compile(r"SIHSession\(|EventListener\(|px4_tree\(\)|fly_sih\(|fly_failures\(")
    found = {f"tests/{p.name}" for p in (ROOT / "tests").glob("test_*.py") if drives.search(p.read_text())}
    assert found <= set(HARNESS_FILES), sorted(found - set(HARNESS_FILES))
    assert _serial(Fault("x: y", "f", "a", "b", ("tests/test_px4_sitl.py::test_session_waits_in_simulated_time",)))
    assert not _serial(Fault("x: y", "f", "a", "b", ("tests/test_mixer.py",)))
    assert _serial(Fault("x: y", "f", "a", "b", ("tests/test_mixer.py",), px4=True))
