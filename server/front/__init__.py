"""The multi-process front (to be replaced by nginx over several lab processes)."""
