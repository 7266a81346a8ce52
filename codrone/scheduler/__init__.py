"""The scheduler's lab: the gymnasium environment, the bandwidth traces and the figures."""
