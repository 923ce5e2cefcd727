"""The simulation engine: the packed layout, the compiled kernel, a run, forking and the log's memory."""
