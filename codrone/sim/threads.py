"""One thread per flight process: the lab flies one flight per core.

torch's intra-op pool and OpenBLAS's (numpy's matrix products) both default to every
core. On a box where each core already runs a flight, their threads only spin against
each other: the novelty score's small matmul took 3-14 ms a frame with OpenBLAS's two
threads against 0.25 ms with one (tools and figures: docs/scheduler.md).
"""

from __future__ import annotations


def single_threaded() -> None:
    """Cap torch's and the BLAS libraries' thread pools at one thread, for this process."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)
