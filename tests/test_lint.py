"""The Python sources are ruff-clean under the rules selected in pyproject.toml."""

import subprocess
import sys

import pytest

from conftest import ROOT


def test_ruff_clean():
    pytest.importorskip("ruff", reason="pip install ruff (the test extra installs it)")
    paths = ["__init__.py", "__main__.py", "model", "codegen", "verify", "tests"]
    r = subprocess.run([sys.executable, "-m", "ruff", "check", *paths], cwd=ROOT,
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
