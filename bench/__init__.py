"""Benchmarks and sweeps (scripts, not timed tests)."""
