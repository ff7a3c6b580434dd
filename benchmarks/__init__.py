"""Benchmarks: `make bench` (python -m benchmarks.run) prints tables with medians and ratios."""
