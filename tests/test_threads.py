"""The lab's flight processes run one thread each (codrone.sim.threads)."""

from __future__ import annotations

import torch
from threadpoolctl import threadpool_info

from codrone.sim.threads import single_threaded


def test_single_threaded_caps_torch_and_every_blas_pool():
    import numpy as np

    np.ones((4, 4)) @ np.ones((4, 4))  # the BLAS library is loaded
    single_threaded()
    pools = threadpool_info()
    assert torch.get_num_threads() == 1
    assert pools and all(p["num_threads"] == 1 for p in pools), pools


BROAD2_ONNX = "standin:edge/weights/standin_depth_broad2.onnx"


def _intra_op_threads(backend) -> int:
    return backend.session.get_session_options().intra_op_num_threads


def test_a_simulated_flights_depth_network_runs_on_one_thread():
    # ONNX Runtime's default pool (a spinning thread per core) took the core of the flight
    # beside it: the grid's depth-reading flights took 1.6x the wall two at a time.
    from codrone.sim.assisted import navnet_with_depth
    from codrone.sim.latency_files import make_latency
    from codrone.sim.pipeline import Pipeline

    pipeline = Pipeline(make_latency(trace="none"), depth_spec=BROAD2_ONNX)
    assert _intra_op_threads(pipeline.depth_backend()) == 1
    assert _intra_op_threads(navnet_with_depth(BROAD2_ONNX).depth) == 1


def test_the_depth_registry_passes_threads_to_onnx_runtime():
    from edge.depth.registry import make_backend

    assert _intra_op_threads(make_backend(BROAD2_ONNX, threads=1)) == 1
    assert _intra_op_threads(make_backend(BROAD2_ONNX)) == 0  # the library's default
