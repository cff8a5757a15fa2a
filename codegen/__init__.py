"""hexagen's design and emission stage: linearise, discretise, split, solve, render."""

from hexagen import __version__

GENERATOR = "hexagen"

__all__ = ["GENERATOR", "__version__"]
