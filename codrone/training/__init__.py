"""Datasets and training: NavNet, the depth stand-in and the A2C scheduler."""
