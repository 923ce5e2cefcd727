"""Benchmarks of the lab, run with ``./lab bench NAME``; not part of the wheel."""
