"""Training NavNet: the simulator-made dataset, the DroNet-style loss, metrics, benchmarks."""
