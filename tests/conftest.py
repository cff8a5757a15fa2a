"""Shared fixtures: the shipped airframes and their designs, built once per session."""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
AIRFRAMES = ROOT / "model" / "airframes"
AIRFRAME_NAMES = ("paper-sim", "s550", "typhoon-h480", "s550-integral")


@pytest.fixture(autouse=True, scope="session")
def _run_from_root():
    """Paths in generated files are relative to the project root, as `make` runs them."""
    old = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(old)


def figures_close(a: str, b: str, floor: float = 2e-4) -> bool:
    """Two printed figures (a table cell, a number with its unit) are the same figure: equal
    text around the number and the numbers within 2 % of each other (or `floor` near zero);
    text that holds no number must be equal. For README figures against a fresh run."""
    na, nb = re.sub(r"[^0-9.eE+-]", "", a), re.sub(r"[^0-9.eE+-]", "", b)
    try:
        x, y = float(na), float(nb)
    except ValueError:
        return a == b
    return abs(x - y) <= max(0.02 * max(abs(x), abs(y)), floor) and a.replace(na, "") == b.replace(nb, "")


def airframe_path(name: str) -> str:
    return f"model/airframes/{name}.toml"


def px4_tree():
    """The PX4-Autopilot tree the PX4 tests build and fly in (HEXAGEN_PX4_DIR). Without one they
    skip, on a user's machine as in a CI without PX4's snapshot: PX4's sources cannot be fetched
    there. Where CI has unpacked the snapshot it sets HEXAGEN_REQUIRE_PX4 too, and then a missing
    tree fails."""
    from pathlib import Path

    tree = os.environ.get("HEXAGEN_PX4_DIR")
    if tree:
        return Path(tree)
    if os.environ.get("HEXAGEN_REQUIRE_PX4"):
        pytest.fail("HEXAGEN_REQUIRE_PX4 is set but HEXAGEN_PX4_DIR names no PX4 tree")
    pytest.skip("HEXAGEN_PX4_DIR unset: no PX4 tree (PX4's sources cannot be fetched here)")


@pytest.fixture(scope="session")
def airframes():
    from hexagen.model.airframe import load_airframe

    return {n: load_airframe(airframe_path(n)) for n in AIRFRAME_NAMES}


class Lazy(Mapping):
    """A read-only mapping over fixed keys whose values are made on first use and kept: a test of one
    airframe (a mutant's killer, above all) builds that airframe's design, C and library alone."""

    def __init__(self, keys, make):
        self._keys, self._make, self._made = tuple(keys), make, {}

    def __getitem__(self, key):
        if key not in self._keys:
            raise KeyError(key)
        if key not in self._made:
            self._made[key] = self._make(key)
        return self._made[key]

    def __iter__(self):
        return iter(self._keys)

    def __len__(self):
        return len(self._keys)


@pytest.fixture(scope="session")
def designs(airframes):
    from hexagen.codegen.design import build_design

    return Lazy(airframes, lambda n: build_design(airframes[n]))


def unavailable(what: str, install: str):
    """The only way a test may skip: skip with the install line locally, fail in CI
    (HEXAGEN_REQUIRE_TOOLCHAINS set), where nothing may skip."""
    if os.environ.get("HEXAGEN_REQUIRE_TOOLCHAINS"):
        pytest.fail(f"{what} is required in CI (HEXAGEN_REQUIRE_TOOLCHAINS): {install}")
    pytest.skip(f"{what} not available: {install}")


def require_tool(tool: str, install: str) -> str:
    """Path of `tool`, or `unavailable` (skip locally, fail in CI)."""
    path = shutil.which(tool)
    if path is None:
        unavailable(tool, install)
    return path


def require_module(name: str, install: str):
    """The imported module `name`, or `unavailable` (skip locally, fail in CI)."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        unavailable(f"Python module {name}", install)


@pytest.fixture(scope="session")
def generated_dirs(designs, tmp_path_factory):
    """Each shipped airframe rendered into its own folder (s550 is also golden-checked)."""
    from hexagen.codegen.render import generate

    def make(name):
        folder = tmp_path_factory.mktemp(f"gen-{name}")
        generate(designs[name], folder / "out")
        return folder / "out"

    return Lazy(designs, make)


EQUIV_NAMES = (*AIRFRAME_NAMES, "s550-permuted", "s550-zoh-integral")
"""The shipped airframes, tests/airframes/s550-permuted.toml (rotors on permuted channels) and
s550-zoh-integral.toml (integral action discretised by zero-order hold: every state term weighs)."""


@pytest.fixture(scope="session")
def equiv(airframes, designs, generated_dirs, tmp_path_factory):
    """(airframes, designs, generated folders) of EQUIV_NAMES."""
    from hexagen.codegen.design import build_design
    from hexagen.codegen.render import generate
    from hexagen.model.airframe import load_airframe

    def folder(n):
        out = tmp_path_factory.mktemp(f"gen-{n}") / "out"
        generate(ds[n], out)
        return out

    afs = Lazy(EQUIV_NAMES, lambda n: airframes[n] if n in airframes else load_airframe(f"tests/airframes/{n}.toml"))
    ds = Lazy(EQUIV_NAMES, lambda n: designs[n] if n in designs else build_design(afs[n]))
    dirs = Lazy(EQUIV_NAMES, lambda n: generated_dirs[n] if n in generated_dirs else folder(n))
    return afs, ds, dirs


@pytest.fixture(scope="session")
def built(equiv):
    """The generated C of EQUIV_NAMES, compiled for the host and loaded (ctypes)."""
    from hexagen.verify.flight.cbind import Generated

    return Lazy(equiv[2], lambda n: Generated(equiv[2][n]))


@pytest.fixture(scope="session")
def laws(equiv):
    """The float64 reference's constants (hexagen.verify.oracle.reference.law) of EQUIV_NAMES."""
    from dataclasses import asdict

    from hexagen.verify.oracle import reference as R

    afs, ds, _ = equiv
    return Lazy(EQUIV_NAMES, lambda n: R.law(afs[n], asdict(ds[n])))


# -- running the suite on every core (pytest-xdist, `make test`) ---------------------------------

def _harness_files():
    from hexagen.verify.mutation import HARNESS_FILES

    return tuple(Path(f).name for f in HARNESS_FILES)


PX4_FILES = _harness_files()
"""The files whose tests build in and boot the one PX4 tree (HEXAGEN_PX4_DIR), or a stand-in on its
ports: under xdist they run on one worker, one after the other (two SITL boots at once would share
the ground station's port and the build folder), as in the mutation gate's serial lane."""

GROUPED_FILES = {"test_tune.py": "tune"}
"""Files whose module-scoped fixtures cost tens of seconds: one worker computes them once."""


def pytest_collection_modifyitems(config, items):
    """Under `make test` (pytest -n N --dist loadgroup): the PX4 tests are one group on one worker,
    put first, so that the longest unit of work starts at once and the other workers share the rest
    beside it; `GROUPED_FILES` one group each. Without xdist the marks do nothing and the order is
    pytest's own."""
    for item in items:
        name = item.path.name
        if name in PX4_FILES:
            item.add_marker(pytest.mark.xdist_group("px4"))
        elif name in GROUPED_FILES:
            item.add_marker(pytest.mark.xdist_group(GROUPED_FILES[name]))
    if getattr(config.option, "numprocesses", None):
        items.sort(key=lambda it: it.path.name not in PX4_FILES)  # (a stable sort: each file's order kept)


# BESIDE_SIH_NICE (verify/mutation.py, which says why): the niceness of a worker's process once it runs
# a test beside the SIH boots (`make test` with a PX4 tree). Raising one's own niceness needs no
# privilege; PX4's worker is not niced before its group has run (under loadgroup the PX4 group, sorted
# first, is the first unit of the worker that takes it).
_niced = False


@pytest.fixture(autouse=True)
def _yield_the_cpu_to_sih(request):
    global _niced
    if (not _niced and os.environ.get("HEXAGEN_PX4_DIR") and os.environ.get("PYTEST_XDIST_WORKER")
            and request.node.path.name not in PX4_FILES):
        from hexagen.verify.mutation import BESIDE_SIH_NICE

        os.nice(BESIDE_SIH_NICE)
        _niced = True
    yield
