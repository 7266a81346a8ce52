"""tools/frustum_culling.py: which bounding spheres lie wholly outside the camera's view."""

import numpy as np

from tests.tool_module import load_tool

frustum = load_tool("frustum_culling")

EYE, FWD = np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.0, 0.0])


def test_behind_and_beside_the_view_are_outside_and_the_edge_stays():
    outside = frustum._outside
    assert outside(np.array([-10.0, 0.0, 1.0]), 1.0, EYE, FWD)  # behind
    assert outside(np.array([5.0, 20.0, 1.0]), 1.0, EYE, FWD)  # far to the left
    assert not outside(np.array([10.0, 0.0, 1.0]), 1.0, EYE, FWD)  # ahead
    assert not outside(np.array([10.0, 11.0, 1.0]), 1.0, EYE, FWD)  # on the 45° edge
    assert not outside(np.array([-0.5, 0.0, 1.0]), 1.0, EYE, FWD)  # around the camera
