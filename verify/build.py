"""Compile C sources into a shared library in a content-addressed cache folder."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path


def _cache_dir() -> Path:
    """Where compiled loops and fresh generations are kept: $HEXAGEN_BUILD_DIR, else the user's
    cache folder ($XDG_CACHE_HOME/hexagen or ~/.cache/hexagen); never inside the package."""
    if os.environ.get("HEXAGEN_BUILD_DIR"):
        return Path(os.environ["HEXAGEN_BUILD_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "hexagen"


CACHE = _cache_dir()

PX4_FLAGS = [
    "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wfloat-equal", "-Wshadow",
    "-Wcast-align", "-Wpointer-arith", "-Wstrict-prototypes", "-Wbad-function-cast",
    "-Wnested-externs", "-fno-common",
]
"""PX4's C warning flags, to which the gates add -Wconversion -pedantic."""

STRICT_FLAGS = [*PX4_FLAGS, "-Wconversion", "-pedantic"]


class BuildError(RuntimeError):
    pass


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BuildError("no C compiler found: apt-get install gcc")
    return cc


def shared_library(sources: list[Path], include: list[Path], name: str,
                   flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Build (or reuse) lib<name>-<hash>.so from `sources`; the hash covers sources and flags."""
    cc = compiler()
    h = hashlib.sha256()
    for p in sorted(sources) + sorted(q for d in include for q in Path(d).glob("*.h")):
        h.update(str(p.name).encode())
        h.update(Path(p).read_bytes())
    h.update(" ".join((cc, *flags)).encode())
    CACHE.mkdir(parents=True, exist_ok=True)
    lib = CACHE / f"lib{name}-{h.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    tmp = lib.with_suffix(f".tmp{os.getpid()}")
    cmd = [cc, "-shared", "-fPIC", *flags, *[f"-I{d}" for d in include],
           *[str(s) for s in sources], "-o", str(tmp), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{r.stderr}")
    os.replace(tmp, lib)
    return lib
