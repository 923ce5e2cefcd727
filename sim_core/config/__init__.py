"""A run's configuration: the schema of every key, validated values, presets, readings and feasibility."""
