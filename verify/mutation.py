"""The mutation gate: seeded faults must each be caught by the tests meant to catch them.

Every fault of `mutations.toml` is applied to its own temporary copy of the project (the
source tree, never the working copy), and the fault's test selection is run there with the
copy first on the import path. A fault is killed when its selection fails. Before the faults,
the union of all selections runs on an unmodified copy: it must pass, or a "kill" would mean
nothing. Prints one table (fault, killed by) and returns non-zero if the baseline fails or any
fault survives. Runs the faults in parallel (one per core).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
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


def load_catalogue(path: Path = CATALOGUE) -> list[Fault]:
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    return [Fault(f["name"], f["file"], f["old"], f["new"], tuple(f["tests"])) for f in data["fault"]]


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


def _run(tests: tuple[str, ...], fault: Fault | None) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hexagen-mutant-") as tmp:
        src = _copy(Path(tmp))
        if fault is not None:
            path = src / fault.file
            path.write_text(path.read_text(encoding="utf-8").replace(fault.old, fault.new, 1), encoding="utf-8")
        env = dict(os.environ, PYTHONPATH=str(Path(tmp)) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.setdefault("HEXAGEN_BUILD_DIR", str(Path(tempfile.gettempdir()) / "hexagen-mutation-cache"))
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                           cwd=src, env=env, capture_output=True, text=True)
        # what killed it: the first failing test id
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", r.stdout, flags=re.M)
        why = failed[0] if failed else (r.stdout.strip().splitlines() or ["(no output)"])[-1]
        return r.returncode, why, time.perf_counter() - t0


def main(jobs: int | None = None) -> int:
    if not (ROOT / "tests").is_dir():
        print("error: the mutation gate needs the source checkout (its tests are not in the wheel)", file=sys.stderr)
        return 2
    faults = load_catalogue()
    bad = [(f.name, why) for f in faults if (why := check_applies(f))]
    if bad:
        for name, why in bad:
            print(f"error: fault {name!r}: {why}", file=sys.stderr)
        return 2
    jobs = jobs or os.cpu_count() or 2
    t_start = time.perf_counter()
    union = tuple(dict.fromkeys(t for f in faults for t in f.tests))
    print(f"mutation gate: {len(faults)} faults, {jobs} in parallel; baseline = {len(union)} selections", flush=True)
    width = max(len(f.name) for f in faults)
    print(f"{'fault':<{width}}  {'result':<8}  killed by (first failing test)", flush=True)
    survived = 0

    def report(f: Fault, rc: int, why: str, dt: float) -> None:
        nonlocal survived
        killed = rc == 1  # tests failed; 2-5 (interrupted, internal, usage error, none collected) are no kill
        survived += not killed
        result = "killed" if killed else ("SURVIVED" if rc == 0 else f"ERROR {rc}")
        print(f"{f.name:<{width}}  {result:<8}  {why if rc else '-'} ({dt:.0f} s)", flush=True)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        base = pool.submit(_run, union, None)
        futures = {pool.submit(_run, f.tests, f): f for f in faults}
        for fut in as_completed(futures):
            report(futures[fut], *fut.result())
        base_rc, base_why, base_t = base.result()
    ok_base = base_rc == 0
    print(f"baseline (unmodified copy, every selection): {'passed' if ok_base else 'FAILED: ' + base_why} "
          f"({base_t:.0f} s)")
    print(f"{len(faults) - survived} of {len(faults)} faults killed, {survived} not killed "
          f"({time.perf_counter() - t_start:.0f} s in all)")
    return 0 if ok_base and survived == 0 else 1
