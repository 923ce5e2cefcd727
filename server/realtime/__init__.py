"""The real-time loop: simulation time in fixed steps, the wall clock only pacing it."""
