"""smoother package."""
