"""Imported by the process pool's fork server (:func:`iwip_lab.studies.sweep.run_batch`).

Loads the compiled kernel once in the fork server, so every worker forked from it starts
with the machine code in memory instead of loading numba's cache itself.
"""

from __future__ import annotations

from iwip_lab.studies.sweep import warm_kernel

warm_kernel()
