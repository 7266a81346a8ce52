"""One thread per flight process: the lab flies one flight per core.

torch's intra-op pool and OpenBLAS's (numpy's matrix products) both default to every
core. On a box where each core already runs a flight, their threads only spin against
each other: the novelty score's small matmul took 3-14 ms a frame with OpenBLAS's two
threads against 0.25 ms with one (tools and figures: docs/scheduler.md).

ONNX Runtime's intra-op pool does the same, and worse: its threads spin after each run,
taking the core the other flight needs. The depth network of a simulated flight runs on
``DEPTH_THREADS`` (one): the grid's offload and local flights, two at a time, took 1.6x
the wall with ONNX Runtime's default pool, with the same records (``codrone bench flight
--parallel``).
"""

from __future__ import annotations

# ONNX Runtime / torch threads of a simulated flight's depth network (0: the library's
# default, every core; what ``codrone bench flight --parallel`` times as "before").
DEPTH_THREADS = 1


def single_threaded() -> None:
    """Cap torch's and the BLAS libraries' thread pools at one thread, for this process."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)
