"""IWIP Lab's user package: the ``iwip-lab`` command (``cli/``, one module per command) and the
paper's studies (``studies/``: reproduce, claims, readings matrix, sweep, figures)."""
