"""MATLAB ``.mat`` export: lives in ``sim_core/matio.py`` (the server's run export uses it too)."""

from __future__ import annotations

from sim_core.matio import MAX_NAME, RESERVED, matlab_name, save_columns, save_log, save_table

__all__ = ["MAX_NAME", "RESERVED", "matlab_name", "save_columns", "save_log", "save_table"]
