"""Maintainer tools that are neither tests nor benchmarks: the README screenshot."""
