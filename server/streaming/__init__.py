"""Streaming a session's samples to its clients: frames, views, queues and stalled readers."""
