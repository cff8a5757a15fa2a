"""hexagen: a hexacopter's physics and a robust discrete-time control law, turned into verified C.

The repository's top-level folders install as one import package (pyproject.toml maps them):
``hexagen.model`` (model/), ``hexagen.codegen`` (codegen/), ``hexagen.verify`` (verify/), with
templates/ as package data. Files the tool ships are found with :func:`resource`, never
relative to a checkout.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__version__ = "0.1.0"


def resource(*parts: str) -> Path:
    """Path of a file shipped inside the hexagen package, e.g. ``resource("templates")``."""
    root = resources.files(__name__)
    path = Path(str(root.joinpath(*parts)))
    if not path.exists():
        raise FileNotFoundError(f"hexagen package data missing: {'/'.join(parts)} (broken install?)")
    return path
