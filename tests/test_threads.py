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
