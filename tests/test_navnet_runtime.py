"""NavNet on onnxruntime in the simulated-time lab: the shipped export is the shipped
network, and every policy that carries NavNet can fly on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from codrone.sim.navnet_runtime import check_runtime, make_navnet
from codrone.sim.policies import make_sim_policy
from navcore.frame import CameraFrame
from navcore.navnet import COLOURS, default_onnx, default_weights, load_navnet


@pytest.mark.parametrize("colour", sorted(COLOURS))
def test_the_shipped_onnx_file_is_the_shipped_weights(colour):
    # Guards against re-training the .pt without re-exporting the .onnx beside it.
    from companion.navnet_onnx import max_output_difference

    model, _ = load_navnet(default_weights(colour), COLOURS[colour])
    diff = max_output_difference(model, default_onnx(colour), n=4, seed=1)
    assert diff["s"] < 1e-5 and diff["p"] < 1e-5
    both = max_output_difference(model, default_onnx(colour, features=True), n=4, seed=1)
    assert both["s"] < 1e-5 and both["p"] < 1e-5 and both["f"] < 1e-5


def test_the_features_export_gives_the_novelty_input_in_the_same_pass():
    rgb = np.random.default_rng(5).integers(0, 256, (200, 200, 3), dtype=np.uint8)
    s_t, p_t, f_t = make_navnet("gray", "torch").predict_features(rgb)
    one = make_navnet("gray", "onnx", features=True)
    s_o, p_o, f_o = one.predict_features(rgb)
    assert s_o == pytest.approx(s_t, abs=1e-5) and p_o == pytest.approx(p_t, abs=1e-5)
    assert f_o.shape == (128,) and np.abs(f_o - f_t).max() < 1e-5
    s_m, p_m, h_o = one.predict_map(rgb)  # what the novelty score reads, same pass
    h_t = make_navnet("gray", "torch").predict_map(rgb)[2]
    assert (s_m, p_m) == (s_o, p_o) and h_o.shape == (128, 7, 7)
    assert np.abs(h_o - h_t).max() < 1e-5 and np.abs(h_o.mean(axis=(1, 2)) - f_o).max() < 1e-6
    plain = make_navnet("gray", "onnx")  # the export every stored flight flew: s, p only
    assert not plain.has_features
    with pytest.raises(ValueError, match="no features output"):
        plain.predict_features(rgb)
    with pytest.raises(ValueError, match="no feature-map output"):
        plain.predict_map(rgb)


@pytest.mark.parametrize("name", ["navnet", "navnet-rgb", "navnet+depth", "navnet+gtdepth"])
def test_policies_decide_alike_on_both_runtimes(name):
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    depth = np.full((240, 320), 20.0, dtype=np.float32)
    frame = CameraFrame(0, 0.0, rgb, depth_m=depth)
    torch.manual_seed(0)
    a = make_sim_policy(name, "torch").decide(frame)
    b = make_sim_policy(name, "onnx").decide(frame)
    assert make_sim_policy(name, "onnx").name == make_sim_policy(name, "torch").name
    assert b.s == pytest.approx(a.s, abs=1e-5) and b.p == pytest.approx(a.p, abs=1e-5)
    assert (a.occupancy is None) == (b.occupancy is None)


def test_policies_without_navnet_ignore_the_runtime():
    assert make_sim_policy("sim-simple", "onnx").name == "sim-simple"


def test_an_unknown_runtime_is_refused_by_name():
    with pytest.raises(ValueError, match="tensorrt"):
        check_runtime("tensorrt")
    with pytest.raises(ValueError, match="runtime"):
        make_navnet("gray", "tensorrt")
