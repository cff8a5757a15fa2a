"""Compile gates: PX4's warning flags on gcc and clang, Cortex-M4F with no double-precision
helpers, cppcheck. Missing tools skip with the install line (CI installs all and fails)."""

import re
import subprocess
import sys

import pytest

from conftest import AIRFRAME_NAMES, AIRFRAMES, require_tool
from hexagen.verify.build import STRICT_FLAGS

SOURCES = ("hexa_controller.c", "hexa_envelope.c", "hexa_mixer.c", "hexa_px4.c")
ARM_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os"]
LIBM_FLOAT = {"sinf", "cosf", "sqrtf", "floorf", "fabsf", "fmodf", "tanf", "atan2f", "asinf"}


def run(cmd, cwd):
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}\n{r.stdout}{r.stderr}"
    assert r.stderr == "", r.stderr  # not even a note
    return r.stdout


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_host_compilers_px4_flags(generated_dirs, tmp_path, name, cc):
    exe = require_tool(cc, "apt-get install gcc clang")
    for src in SOURCES:
        for opt in ("-O0", "-O2"):
            run([exe, *STRICT_FLAGS, opt, "-c", src, "-o", str(tmp_path / f"{src}{opt}.o")],
                generated_dirs[name])


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_headers_compile_as_cpp(generated_dirs, tmp_path, name):
    """extern "C" guards: the headers are usable from PX4's C++ modules."""
    exe = require_tool("g++", "apt-get install g++")
    src = tmp_path / "use.cpp"
    src.write_text('#include "hexa_controller.h"\n#include "hexa_mixer.h"\n'
                   "int main() { hexa_controller_config_t c; return hexa_controller_config_init(&c); }\n")
    # a subset of PX4's C++ warning flags (cmake/px4_add_common_flags.cmake)
    px4_cxx = ["-std=c++14", "-Wall", "-Wextra", "-Werror", "-Wcast-align", "-Wfloat-equal", "-Wlogical-op",
               "-Wmissing-declarations", "-Wpointer-arith", "-Wshadow", "-Wuninitialized", "-Wold-style-cast",
               "-Wdouble-promotion", "-fno-exceptions", "-fno-rtti"]
    run([exe, *px4_cxx, "-I", str(generated_dirs[name]), "-c", str(src), "-o", str(tmp_path / "use.o")], tmp_path)


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_cortex_m4f_single_precision_only(generated_dirs, tmp_path, name):
    gcc = require_tool("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    nm = require_tool("arm-none-eabi-nm", "apt-get install binutils-arm-none-eabi")
    objs = []
    for src in SOURCES:
        obj = tmp_path / f"{src}.o"
        run([gcc, *STRICT_FLAGS, *ARM_FLAGS, "-c", src, "-o", str(obj)], generated_dirs[name])
        objs.append(str(obj))
    symbols = run([nm, *objs], tmp_path)
    assert not re.search(r"__aeabi_[a-z]*d|__aeabi_d|__.*df[23]", symbols), symbols
    defined = set(run([nm, "--defined-only", "-j", *objs], tmp_path).split())  # one file's call into another
    undefined = set(run([nm, "-u", *objs], tmp_path).split()) - {"U"} - {o + ":" for o in objs} - defined
    assert undefined <= LIBM_FLOAT, undefined
    # The FPU is used: hardware single-precision instructions, no soft-float calls.
    dis = run([gcc.replace("gcc", "objdump"), "-d", objs[0]], tmp_path)
    assert "vmul.f32" in dis and "vmul.f64" not in dis


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_cppcheck_clean(generated_dirs, name):
    exe = require_tool("cppcheck", "apt-get install cppcheck")
    out = subprocess.run([exe, "--enable=warning,style,performance,portability", "--std=c99",
                          "--error-exitcode=1", "--quiet", "--inline-suppr", "."],
                         cwd=generated_dirs[name], capture_output=True, text=True)
    assert out.returncode == 0 and out.stderr == "", out.stderr


def test_version_guard_refuses_mixed_headers(generated_dirs, tmp_path):
    """hexa_mixer.h of one airframe with hexa_common.h of another does not compile."""
    exe = require_tool("gcc", "apt-get install gcc")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "hexa_common.h").write_bytes((generated_dirs["s550"] / "hexa_common.h").read_bytes())
    (mixed / "hexa_mixer.h").write_bytes((generated_dirs["typhoon-h480"] / "hexa_mixer.h").read_bytes())
    (mixed / "t.c").write_text('#include "hexa_mixer.h"\n')
    r = subprocess.run([exe, "-std=c99", "-c", "t.c", "-o", "t.o"], cwd=mixed, capture_output=True, text=True)
    assert r.returncode != 0 and "generated for another airframe" in r.stderr


def _cmake_build(tmp_path, source_dir):
    cmake = require_tool("cmake", "apt-get install cmake")
    build = tmp_path / "build"
    run([cmake, "-S", str(source_dir), "-B", str(build), "-DCMAKE_C_FLAGS=" + " ".join(STRICT_FLAGS)], tmp_path)
    r = subprocess.run([cmake, "--build", str(build)], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return build


def test_plain_cmake_builds_the_library(generated_dirs, tmp_path):
    build = _cmake_build(tmp_path, generated_dirs["s550"])
    assert (build / "libhexa_control.a").exists()


def test_px4_cmake_variant(generated_dirs, tmp_path):
    """px4/CMakeLists.txt inside a stand-in PX4 tree whose px4_add_library is PX4's signature
    (target, sources...) reduced to add_library."""
    tree = tmp_path / "px4"
    tree.mkdir()
    (tree / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(px4_stub C)\n"
        "function(px4_add_library target)\n  add_library(${target} STATIC ${ARGN})\nendfunction()\n"
        f"add_subdirectory({(generated_dirs['s550'] / 'px4').as_posix()} hexa_control)\n")
    build = _cmake_build(tmp_path, tree)
    assert (build / "hexa_control" / "libhexa_control.a").exists()


def test_position_error_limit_without_integral_action_compiles(tmp_path):
    """A position error limit on the paper's law (no integrator to hold) is valid C under the
    strict flags too: nothing of the hold rule is emitted where nothing reads it."""
    exe = require_tool("gcc", "apt-get install gcc")
    af = tmp_path / "s550-limited.toml"
    af.write_text((AIRFRAMES / "s550.toml").read_text().replace(
        "max_tilt_deg = 35.0", "max_tilt_deg = 35.0\nposition_error_limit = 2.0", 1))
    out = tmp_path / "gen"
    r = subprocess.run([sys.executable, "-m", "hexagen", "generate", "--airframe", str(af), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    text = (out / "hexa_controller.c").read_text()
    assert "HEXA_POSITION_ERROR_LIMIT_M" in text and "position_held" not in text
    for opt in ("-O0", "-O2"):
        run([exe, *STRICT_FLAGS, opt, "-c", "hexa_controller.c", "-o", str(tmp_path / f"c{opt}.o")], out)
