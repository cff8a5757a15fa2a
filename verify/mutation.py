"""The mutation gate: seeded faults must each be caught by the tests meant to catch them.

Every fault of `mutations.toml` is applied to its own temporary copy of the project (the
source tree, never the working copy), and the fault's test selection is run there with the
copy first on the import path. A fault is killed when its selection fails. Before the faults,
the union of all selections runs on an unmodified copy: it must pass, or a "kill" would mean
nothing. Prints one table (fault, killed by) and returns non-zero if the baseline fails or any
fault survives. Runs the faults in parallel (one per core); the faults flown in PX4's SIH, and
those whose tests drive the SIH harness (`_serial`), one after the other beside them.

Given the JUnit XML of this checkout's own test-suite run (`--suite-junit`, pytest's
`--junitxml`, written after every file of the project was last changed), a selection every
test of which passed there is taken as its baseline and not run again: CI runs the whole suite
just before the gate, and re-running its PX4 flights unmodified costs minutes of its 90.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import hexagen
from hexagen import resource

ROOT = Path(hexagen.__file__).resolve().parent
CATALOGUE = resource("verify", "mutations.toml")
_IGNORE = shutil.ignore_patterns(".venv", "build", ".git", "__pycache__", "*.egg-info", ".pytest_cache")


@dataclass(frozen=True)
class Fault:
    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    px4: bool = False  # flown in PX4's SIH: needs HEXAGEN_PX4_DIR, runs alone (one PX4 tree)
    killer: str = ""  # the test that must fail (its id, or the end of it)


def load_catalogue(path: Path = CATALOGUE) -> list[Fault]:
    """The faults; each names the test that must kill it: `killer`, or, where `tests` is one test id,
    that test (a fault killed only by some other test is not killed)."""
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    faults = []
    for f in data["fault"]:
        tests = tuple(f["tests"])
        killer = f.get("killer") or (tests[0] if len(tests) == 1 and "::" in tests[0] else "")
        if not killer:
            raise ValueError(f"{path}: fault {f['name']!r}: killer: required where tests is not one test id")
        faults.append(Fault(f["name"], f["file"], f["old"], f["new"], tests, bool(f.get("px4", False)), killer))
    return faults


def check_applies(fault: Fault, root: Path = ROOT) -> str | None:
    """None if `fault.old` occurs exactly once in its file, else why not."""
    path = root / fault.file
    if not path.is_file():
        return f"{fault.file}: no such file"
    n = path.read_text(encoding="utf-8").count(fault.old)
    return None if n == 1 else f"{fault.file}: the fault's text occurs {n} times (must be once)"


def _copy(tmp: Path) -> Path:
    """A copy of the project importable as `hexagen` from tmp/path (returned: the copy's root)."""
    src = tmp / "hexagen"
    shutil.copytree(ROOT, src, ignore=_IGNORE, symlinks=True)
    return src


BESIDE_SIH_NICE = 10
"""The niceness of the host work beside the SIH boots: the parallel lane's test runs while the serial
lane flies SIH, and `make test`'s workers once they run a non-PX4 test (tests/conftest.py). In CI at
f49d7c8 a direct-route boot lost its sensors, its arming-check replies and its Takeoff ("No valid data
from Baro 0", "No response from 0", "Failsafe: blind land") with SIH at 1.95x while the other worker
ran host tests; the same boot passes on an idle machine. The likely cause (not proven): PX4's lockstep
holds SIH's clock, not every module's work, so a PX4 starved of the CPU runs on in simulated time with
stale inputs."""


def _run(tests: tuple[str, ...], fault: Fault | None, nice: int = 0) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hexagen-mutant-") as tmp:
        src = _copy(Path(tmp))
        if fault is not None:
            path = src / fault.file
            path.write_text(path.read_text(encoding="utf-8").replace(fault.old, fault.new, 1), encoding="utf-8")
        env = dict(os.environ, PYTHONPATH=str(Path(tmp)) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.setdefault("HEXAGEN_BUILD_DIR", str(Path(tempfile.gettempdir()) / "hexagen-mutation-cache"))
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                           cwd=src, env=env, capture_output=True, text=True,
                           preexec_fn=(lambda: os.nice(nice)) if nice else None)
        # what killed it: the first failing test id
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", r.stdout, flags=re.M)
        why = failed[0] if failed else (r.stdout.strip().splitlines() or ["(no output)"])[-1]
        rc = r.returncode
        if fault is not None and rc == 1:
            # killed only by the test meant for it, as a failure (an ERROR, e.g. a build that broke, is none)
            meant = re.findall(r"^FAILED (\S+)", r.stdout, flags=re.M)
            if not any(_is_killer(m.split(" ")[0], fault.killer) for m in meant):
                rc, why = 6, f"not by {fault.killer} (first: {why})"
        return rc, why, time.perf_counter() - t0


def suite_results(junit: Path, root: Path = ROOT) -> dict[tuple[str, str], bool]:
    """(classname, name) -> passed, of each test case in a pytest JUnit XML; refused (ValueError)
    where the file is older than some file of the project (not this checkout's run)."""
    import xml.etree.ElementTree as ET

    junit = Path(junit)
    newest = max((p.stat().st_mtime, p) for p in _project_files(root))
    if junit.stat().st_mtime < newest[0]:
        raise ValueError(f"older than {newest[1].relative_to(root)}: not this checkout's suite run")
    cases = {}
    for tc in ET.parse(junit).getroot().iter("testcase"):
        failed = any(c.tag in ("failure", "error", "skipped") for c in tc)  # not a skip: JUnit's tags
        key = (tc.get("classname", ""), tc.get("name", ""))
        cases[key] = cases.get(key, True) and not failed  # a teardown error is a second entry
    return cases


def _project_files(root: Path):
    ignored = {".venv", "build", ".git", "__pycache__", ".pytest_cache"}
    for p in root.rglob("*"):
        rel = p.relative_to(root).parts
        if p.is_file() and not any(part in ignored or part.endswith(".egg-info") for part in rel):
            yield p


def passed_in_suite(selection: str, cases: dict[tuple[str, str], bool]) -> bool:
    """Every test `selection` (a file or a node id, with or without its parameters) names passed in
    the suite run, and there was at least one."""
    path, _, rest = selection.partition("::")
    module = path.removesuffix(".py").replace("/", ".")
    parts = rest.split("::") if rest else []
    classname = ".".join([module, *parts[:-1]])
    if not parts:
        hits = [ok for (c, _), ok in cases.items() if c == module or c.startswith(module + ".")]
    else:
        name = parts[-1]
        hits = [ok for (c, n), ok in cases.items() if c == classname and (n == name or n.startswith(name + "["))]
    return bool(hits) and all(hits)


def area(f: Fault) -> str:
    """A fault's area: its name up to the first colon (``controller``, ``px4 module``, ...)."""
    return f.name.split(":", 1)[0].strip()


def area_table(spent: dict[str, list[float]]) -> str:
    """Per area: how many faults ran and the seconds they took (summed over the faults, which run
    in parallel: the share of the gate's CPU, not its wall time), largest first."""
    rows = sorted(spent.items(), key=lambda kv: -sum(kv[1]))
    width = max([len(a) for a in spent] + [4])
    lines = [f"{'area':<{width}}  faults  seconds (summed)"]
    lines += [f"{a:<{width}}  {len(ts):>6}  {sum(ts):>8.0f}" for a, ts in rows]
    return "\n".join(lines)


def _is_killer(test_id: str, killer: str) -> bool:
    """`killer` names `test_id`: the same id, its end, or its function (any parameter)."""
    return test_id.endswith(killer) or test_id.split("[")[0].endswith(killer)


def _selections(faults: list[Fault]) -> tuple[str, ...]:
    """The faults' test selections, each once, in order: what a baseline runs."""
    return tuple(dict.fromkeys(t for f in faults for t in f.tests))


HARNESS_FILES = ("tests/test_px4_sitl.py", "tests/test_px4_failsafe.py", "tests/test_px4_events.py")
"""The test files of the SIH harness: where they boot PX4 (or a stand-in of it) they take its
ports (the ground station's 14550) and its tree, so no two of them run at once."""


def _serial(f: Fault) -> bool:
    """Run in the serial lane: a fault flown in PX4's SIH, or one whose tests are the SIH harness's
    (e.g. the simulated-time session on a stand-in PX4, which binds the ground station's port)."""
    return f.px4 or any(t.split("::")[0] in HARNESS_FILES for t in f.tests)


def main(jobs: int | None = None, only: str | None = None, suite_junit: Path | None = None) -> int:
    """The gate over the whole catalogue, or over the faults whose name contains `only` (a developer's
    check of the faults being written; CI runs them all). `suite_junit`: this checkout's suite run,
    whose passed selections stand as their baseline."""
    if not (ROOT / "tests").is_dir():
        print("error: the mutation gate needs the source checkout (its tests are not in the wheel)", file=sys.stderr)
        return 2
    faults = load_catalogue()
    if only:
        faults = [f for f in faults if only in f.name]
        if not faults:
            print(f"error: {CATALOGUE}: no fault's name contains {only!r}", file=sys.stderr)
            return 2
    bad = [(f.name, why) for f in faults if (why := check_applies(f))]
    if bad:
        for name, why in bad:
            print(f"error: fault {name!r}: {why}", file=sys.stderr)
        return 2
    union = _selections(faults)
    passed: set[str] = set()
    if suite_junit is not None:
        try:
            cases = suite_results(suite_junit)
        except (OSError, ValueError, SyntaxError) as e:  # (xml.etree's ParseError is a SyntaxError)
            print(f"error: --suite-junit: {suite_junit}: {e}", file=sys.stderr)
            return 2
        passed = {s for s in union if passed_in_suite(s, cases)}
    jobs = jobs or os.cpu_count() or 2
    t_start = time.perf_counter()
    print(f"mutation gate: {len(faults)} faults ({sum(f.px4 for f in faults)} flown in PX4's SIH), {jobs} in parallel "
          f"and a serial lane beside them ({sum(map(_serial, faults))}: the SIH harness's, one at a time); "
          f"baseline = {len(union)} selections", flush=True)
    width = max(len(f.name) for f in faults)
    print(f"{'fault':<{width}}  {'result':<8}  killed by (the first failing test: the fault's killer)", flush=True)
    survived = 0

    spent: dict[str, list[float]] = {}  # area -> each fault's seconds
    lock = threading.Lock()  # the two lanes report from their own threads

    def report(f: Fault, rc: int, why: str, dt: float) -> None:
        nonlocal survived
        killed = rc == 1  # tests failed; 2-5 (interrupted, internal, usage error, none collected) are no kill
        result = "killed" if killed else ("SURVIVED" if rc == 0 else f"ERROR {rc}")
        with lock:
            survived += not killed
            spent.setdefault(area(f), []).append(dt)
            print(f"{f.name:<{width}}  {result:<8}  {why if rc else '-'} ({dt:.0f} s)", flush=True)

    have_tree = bool(os.environ.get("HEXAGEN_PX4_DIR"))
    local = [f for f in faults if not _serial(f)]
    serial = [f for f in faults if _serial(f) and (have_tree or not f.px4)]
    not_flown = [f for f in faults if f.px4 and not have_tree]

    def baseline_of(selections: tuple[str, ...]) -> tuple[str, ...]:
        """The selections still to run unmodified (none passed in the suite run)."""
        return tuple(s for s in selections if s not in passed)

    if passed:
        print(f"baseline: {len(passed)} of {len(union)} selections passed in the suite run ({suite_junit}): "
              f"not run again", flush=True)

    def serial_lane() -> bool:
        """The serial lane's baseline (unmodified copy), then its faults one after the other (one PX4
        tree: each PX4 fault installs, builds and flies its mutant). True if its baseline passed."""
        todo = baseline_of(_selections(serial))
        rc, why, dt = _run(todo, None) if todo else (0, "", 0.0)
        with lock:
            print(f"serial lane's baseline (unmodified copy, {len(todo)} selections): "
                  f"{'passed' if rc == 0 else 'FAILED: ' + why} ({dt:.0f} s)", flush=True)
        for f in serial:
            report(f, *_run(f.tests, f))
        # the tree keeps the last mutant's module: every PX4 test installs the module it flies first
        return rc == 0

    ok_base = True
    # the serial lane in its own thread beside the parallel one: a SIH flight leaves a core partly idle
    # (PX4's lockstep paces it), which the other faults fill; every SIH judgement is in simulated time
    with ThreadPoolExecutor(max_workers=1) as lanes, ThreadPoolExecutor(max_workers=jobs) as pool:
        lane = lanes.submit(serial_lane) if serial else None
        if local:  # (with --only, there may be none: an empty selection would be the whole suite)
            todo = baseline_of(_selections(local))
            nice = BESIDE_SIH_NICE if any(f.px4 for f in serial) else 0  # the SIH flights first to the CPU
            base = pool.submit(_run, todo, None, nice) if todo else None
            futures = {pool.submit(_run, f.tests, f, nice): f for f in local}
            for fut in as_completed(futures):
                report(futures[fut], *fut.result())
            base_rc, base_why, base_t = base.result() if base else (0, "", 0.0)
            ok_base = base_rc == 0
            with lock:
                print(f"baseline (unmodified copy, {len(todo)} selections): "
                      f"{'passed' if ok_base else 'FAILED: ' + base_why} ({base_t:.0f} s)", flush=True)
        if lane is not None:
            ok_base = lane.result() and ok_base
    not_run = len(not_flown)
    for f in not_flown:
        print(f"{f.name:<{width}}  {'not run':<8}  no PX4 tree (HEXAGEN_PX4_DIR unset)", flush=True)
    print(area_table(spent))
    ran = len(faults) - not_run
    print(f"{ran - survived} of {ran} faults killed, {survived} not killed"
          + (f", {not_run} PX4 faults not run (no PX4 tree)" if not_run else "")
          + f" ({time.perf_counter() - t_start:.0f} s in all)")
    if not_run and os.environ.get("HEXAGEN_REQUIRE_PX4"):  # CI with PX4's snapshot: every fault must run
        print(f"error: HEXAGEN_REQUIRE_PX4 is set but {not_run} PX4 faults did not run (HEXAGEN_PX4_DIR unset)",
              file=sys.stderr)
        return 1
    return 0 if ok_base and survived == 0 else 1
