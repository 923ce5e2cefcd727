"""Sessions: one real-time run each, its changes, clients, timeline and live metrics, and the manager."""
