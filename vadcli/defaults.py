"""Defaults shared by the optimiser, the commands and the CLI (one place to change them)."""

ALPHA = 1000.0
"""Style weight against the base cost (mean |u| <= 1); chosen on held-out generations (docs/benchmarks.md)."""
BASE_ITERATIONS = 100
STYLE_ITERATIONS = 300
RESTARTS = 3
"""Starts per trajectory, optimised in the same batch; the best feasible one is kept."""
