"""Benchmark and report scripts: they print numbers and write docs/."""
