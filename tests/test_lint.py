"""The Python sources are ruff-clean under the rules selected in pyproject.toml."""

import subprocess
import sys

from conftest import ROOT, require_module


def test_ruff_clean():
    require_module("ruff", "pip install ruff (the test extra installs it)")
    paths = ["__init__.py", "__main__.py", "model", "codegen", "verify", "tests"]
    r = subprocess.run([sys.executable, "-m", "ruff", "check", *paths], cwd=ROOT,
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_skip_goes_through_conftest():
    """Only conftest's helpers may skip (they fail under HEXAGEN_REQUIRE_TOOLCHAINS): no
    bare pytest.skip / importorskip / skipif in the tests, no silent "skipped" in the bench."""
    import re

    bad = []
    for p in sorted((ROOT / "tests").glob("*.py")) + sorted((ROOT / "verify").glob("*.py")):
        if p.name in ("conftest.py", "test_lint.py"):
            continue
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if re.search(r"importorskip|pytest\.skip|mark\.skip|\bskipped\b", line) \
                    and not re.search(r"# not a skip: \S", line):  # (a JUnit tag, a test's own test data)
                bad.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bad, "\n".join(bad)
