"""The tool as a user gets it: build the wheel, install it into a fresh virtual environment,
and use the installed `hexagen` from a folder that is not the repository.

Offline and fast: the wheel is built with the test environment's setuptools
(``--no-build-isolation``), installed with ``--no-index --no-deps`` into a venv created
``--without-pip``, and that venv reaches the dependencies (numpy, casadi, ...) through one
``.pth`` line naming the test environment's site-packages. The test environment's own editable
hexagen is not visible there: a ``.pth`` line only appends a folder to ``sys.path`` (the
``.pth`` files inside it, which hook the editable finder, are not run), and the test checks
that ``hexagen`` is imported from the fresh venv.
"""

from __future__ import annotations

import filecmp
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import hexagen
from conftest import ROOT, require_tool

pytestmark = pytest.mark.verify

_SKIP = {".venv", "build", ".git", "__pycache__", ".pytest_cache", ".ruff_cache", "generated", "tests"}


def _run(cmd, cwd, env, check=True):
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    if check and r.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} exited {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}")
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv bin folder, environment, wheel path, a work folder outside the repository)."""
    base = tmp_path_factory.mktemp("install")
    # Build from a copy of the sources, so the build leaves nothing (build/, *.egg-info) in the checkout.
    src = base / "src"
    shutil.copytree(ROOT, src, ignore=lambda d, names: [n for n in names if n in _SKIP or n.endswith(".egg-info")])
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "HEXAGEN_BUILD"))}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["XDG_CACHE_HOME"] = str(base / "cache")  # the user cache folder the build cache must land in
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", dist, src], cwd=base, env=env)
    (wheel,) = dist.glob("hexagen-*.whl")
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=base, env=env)
    vpy = venv / "bin" / "python"
    site = Path(_run([vpy, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=base, env=env).stdout.strip())
    (site / "_hexagen_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", vpy, "install", "--no-index", "--no-deps", "-q", wheel],
         cwd=base, env=env)
    work = base / "home" / "my"
    work.mkdir(parents=True)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return venv / "bin", env, wheel, work, site


def test_wheel_holds_one_package_and_its_data(installed):
    _, _, wheel, _, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert top == {"hexagen", f"hexagen-{hexagen.__version__}.dist-info"}, top
    for data in ("hexagen/templates/hexa_controller.c.j2", "hexagen/model/airframes/s550.toml",
                 "hexagen/verify/flight/scenarios.toml", "hexagen/verify/flight/driver/hexa_loop.c",
                 "hexagen/verify/campaign/campaigns/circle-wind.toml",
                 "hexagen/verify/campaign/campaigns/gamma-study.toml", "hexagen/verify/target/startup.c",
                 "hexagen/verify/target/fuzz/hexa_fuzz.c", "hexagen/verify/px4/hexa_sitl_reference/CMakeLists.txt"):
        assert data in names
    assert not any(n.startswith(("hexagen/tests/", "hexagen/generated/")) for n in names)


def test_installed_imports_from_the_venv_and_no_top_level_packages(installed):
    bindir, env, _, work, site = installed
    r = _run([bindir / "python", "-c",
              "import importlib.util, hexagen; print(hexagen.__file__); "
              "print([m for m in ('model', 'codegen', 'verify') if importlib.util.find_spec(m)])"], work, env)
    path, tops = r.stdout.splitlines()
    assert Path(path).is_relative_to(site), path
    assert tops == "[]"
    assert not any((site / m).exists() for m in ("model", "codegen", "verify", "templates"))


def test_version_and_help(installed):
    bindir, env, _, work, _ = installed
    r = _run([bindir / "hexagen", "--version"], work, env)
    assert r.stdout.strip() == f"hexagen {hexagen.__version__}"
    r = _run([bindir / "hexagen", "verify", "--help"], work, env)
    assert "usage: hexagen verify" in r.stdout and "scenarios" in r.stdout


def test_generate_a_copy_of_s550_matches_generated(installed, tmp_path):
    """A copy of the shipped airframe, anywhere, generates exactly the committed generated/."""
    bindir, env, _, work, _ = installed
    frames = work / "frames"
    frames.mkdir(exist_ok=True)
    shutil.copy(ROOT / "model" / "airframes" / "s550.toml", frames / "s550.toml")
    _run([bindir / "hexagen", "generate", "--airframe", frames / "s550.toml", "--out", "build/hexa"], work, env)
    out = work / "build" / "hexa"
    cmp = filecmp.dircmp(out, ROOT / "generated")
    produced = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    committed = sorted(p.relative_to(ROOT / "generated").as_posix()
                       for p in (ROOT / "generated").rglob("*") if p.is_file())
    assert produced == committed, (cmp.left_only, cmp.right_only)
    for name in produced:
        assert (out / name).read_bytes() == (ROOT / "generated" / name).read_bytes(), name


def test_generate_a_user_airframe(installed):
    """A user's own file (a heavier frame under another name) generates, named by its file name."""
    bindir, env, _, work, _ = installed
    text = (ROOT / "model" / "airframes" / "s550.toml").read_text()
    assert 'name = "s550"' in text and "mass = " in text
    user = work / "frame.toml"
    user.write_text(text.replace('name = "s550"', 'name = "my-frame"'))
    _run([bindir / "hexagen", "design", "--airframe", "frame.toml"], work, env)
    _run([bindir / "hexagen", "generate", "--airframe", "frame.toml", "--out", "out"], work, env)
    c = (work / "out" / "hexa_common.h").read_text()
    assert '#define HEXA_AIRFRAME_NAME "my-frame"' in c and "file:   frame.toml\n" in c
    assert str(work) not in c
    assert (work / "out" / "hexa_controller.c").read_bytes() != (ROOT / "generated" / "hexa_controller.c").read_bytes()
    bad = _run([bindir / "hexagen", "generate", "--airframe", "nowhere.toml", "--out", "out2"], work, env, check=False)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_fly_the_shortest_scenario(installed):
    """One short flight with the installed tool; its build cache lands in the user cache folder."""
    require_tool("gcc", "apt-get install gcc")
    from hexagen.verify.flight.scenarios import load_scenarios

    bindir, env, _, work, site = installed
    shortest = min(load_scenarios().values(), key=lambda s: s.duration)
    r = _run([bindir / "hexagen", "fly", "--scenario", shortest.name], work, env)
    assert shortest.name in r.stdout
    cache = Path(env["XDG_CACHE_HOME"]) / "hexagen"
    assert cache.is_dir() and any(cache.iterdir())
    assert not any(p.suffix == ".so" for p in (site / "hexagen").rglob("*"))
