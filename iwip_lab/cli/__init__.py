"""The ``iwip-lab`` command line: one module per command."""
