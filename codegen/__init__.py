"""hexagen's design and emission stage: linearise, discretise, split, solve, render."""

__version__ = "0.1.0"
GENERATOR = "hexagen"
