"""Files in and out: the log as CSV, MATLAB .mat export, and the user's data folder."""
