"""Training the stand-in depth network on simulator frames (dataset, training, metrics)."""
