"""Headless work off the loop: the bounded process pool, compare, the tuner and heavy formatting."""
