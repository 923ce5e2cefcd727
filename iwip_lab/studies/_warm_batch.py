"""Imported by a sweep's process pool's fork server: loads the batch kernel once (see ``_warm.py``)."""

from __future__ import annotations

from iwip_lab.studies.sweep import warm_batch

warm_batch()
