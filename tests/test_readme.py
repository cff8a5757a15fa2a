"""The README stays true: its C example compiles against the generated headers, its commands
and file lists name what exists."""

import re
import subprocess

from conftest import ROOT, require_tool

README = (ROOT / "README.md").read_text()


def test_c_example_compiles(tmp_path):
    gcc = require_tool("gcc", "apt-get install gcc")
    blocks = re.findall(r"```c\n(.*?)```", README, flags=re.DOTALL)
    example = next(b for b in blocks if "run_100hz" in b)
    src = tmp_path / "example.c"
    src.write_text(example)
    r = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(ROOT / "generated"),
                        "-c", str(src), "-o", str(tmp_path / "example.o")], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 0, r.stderr


def test_readme_names_the_two_commands_and_real_files():
    assert "make generate" in README and "make test" in README
    for path in re.findall(r"`((?:model|verify|templates|generated|tests)/[\w./-]+)`", README):
        assert (ROOT / path.rstrip("/")).exists(), path


def test_readme_documents_every_public_function():
    headers = "".join((ROOT / "generated" / h).read_text() for h in ("hexa_controller.h", "hexa_mixer.h", "hexa_px4.h"))
    for fn in re.findall(r"^(?:hexa_status_t|void|uint32_t) (hexa_\w+)\(", headers, flags=re.MULTILINE):
        assert fn in README, fn
