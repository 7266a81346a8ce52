"""The ``codrone`` command line: SITL, companion, demo and benchmarks behind one entry point."""

__version__ = "0.1.0"
