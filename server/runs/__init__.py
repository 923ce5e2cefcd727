"""The server's side of the run library: each session's recorder and the restore at start."""
