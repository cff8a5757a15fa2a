"""libFuzzer with ASan and UBSan over the whole input of the controller and mixer.

A bounded run (FUZZ_RUNS executions, fixed seed) must find nothing: every output finite
and inside its documented limits for every input, no memory or undefined-behaviour error.
"""

import os
import subprocess

import pytest

from conftest import AIRFRAME_NAMES, ROOT, require_tool, unavailable

FUZZ_RUNS = int(os.environ.get("HEXAGEN_FUZZ_RUNS", "400000"))


@pytest.mark.parametrize("name", AIRFRAME_NAMES)
def test_fuzz_controller_and_mixer(generated_dirs, tmp_path, name):
    clang = require_tool("clang", "apt-get install clang libclang-rt-14-dev")
    folder = generated_dirs[name]
    exe = tmp_path / "hexa_fuzz"
    build = subprocess.run(
        [clang, "-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
         f"-I{folder}", str(ROOT / "verify/target/fuzz/hexa_fuzz.c"), str(folder / "hexa_controller.c"),
         str(folder / "hexa_envelope.c"), str(folder / "hexa_mixer.c"), str(folder / "hexa_px4.c"), "-lm", "-o",
         str(exe)],
        capture_output=True, text=True)
    if build.returncode != 0 and "libclang_rt.fuzzer" in build.stderr + build.stdout:
        unavailable("libFuzzer runtime", "apt-get install libclang-rt-14-dev")
    assert build.returncode == 0, build.stderr
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    r = subprocess.run([str(exe), f"-runs={FUZZ_RUNS}", "-seed=1", "-max_len=160", str(corpus)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    assert f"Done {FUZZ_RUNS} runs" in r.stderr
