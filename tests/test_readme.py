"""The README and the guides in docs/ stay true: the C example compiles against the generated
headers, the commands and file lists name what exists, the README stays a front door."""

import re
import subprocess

from conftest import ROOT, require_tool

README = (ROOT / "README.md").read_text()
C_API = (ROOT / "docs" / "c-api.md").read_text()
PUBLISHED = README + "".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))
"""The README and every guide of docs/: where the file lists and commands are checked."""


def test_c_example_compiles(tmp_path):
    gcc = require_tool("gcc", "apt-get install gcc")
    blocks = re.findall(r"```c\n(.*?)```", C_API, flags=re.DOTALL)
    example = next(b for b in blocks if "run_100hz" in b)
    src = tmp_path / "example.c"
    src.write_text(example)
    r = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(ROOT / "generated"),
                        "-c", str(src), "-o", str(tmp_path / "example.o")], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 0, r.stderr


def test_readme_names_the_two_commands_and_real_files():
    assert "make generate" in README and "make test" in README
    for path in re.findall(r"`((?:model|verify|templates|generated|tests|docs)/[\w./-]+)`", PUBLISHED):
        assert (ROOT / path.rstrip("/")).exists(), path


def test_readme_is_a_front_door():
    """At most about 200 lines, and every guide it links to exists; each guide links back."""
    assert len(README.splitlines()) <= 200
    links = re.findall(r"\]\((docs/[\w.-]+\.md)\)", README)
    assert {"docs/airframes.md", "docs/c-api.md", "docs/px4.md", "docs/verification.md", "docs/campaigns.md",
            "docs/design.md"} <= set(links)
    for link in links:
        assert (ROOT / link).is_file(), link
    for guide in ("airframes", "c-api", "px4", "verification", "campaigns"):
        assert "](../README.md" in (ROOT / "docs" / f"{guide}.md").read_text(), guide


def test_readme_documents_every_public_function():
    headers = "".join((ROOT / "generated" / h).read_text() for h in ("hexa_controller.h", "hexa_envelope.h",
                                                                           "hexa_mixer.h", "hexa_px4.h"))
    for fn in re.findall(r"^(?:hexa_status_t|void|uint32_t) (hexa_\w+)\(", headers, flags=re.MULTILINE):
        assert fn in C_API, fn


def _block(begin: str) -> str:
    from hexagen.verify.target.report import END

    start = README.index(begin)
    return README[start:README.index(END, start) + len(END)]


def test_readme_target_figures_are_what_hexagen_report_prints():
    """Code size and instructions per step on the Cortex-M4F (QEMU -icount) are deterministic:
    the README's sentence must be `hexagen report`'s."""
    require_tool("arm-none-eabi-gcc", "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "apt-get install qemu-system-arm")
    from hexagen.model.airframe import load_airframe
    from hexagen.verify.target.report import TARGET_BEGIN, target_figures

    assert _block(TARGET_BEGIN) == target_figures(load_airframe("s550"))
