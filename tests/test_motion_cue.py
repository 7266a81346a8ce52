"""tools/motion_cue.py: the labels, the one-step change, and a short expert flight."""

import numpy as np

from tests.tool_module import load_tool

motion_cue = load_tool("motion_cue")


def test_a_frame_is_labelled_by_what_is_in_front_within_range():
    label = motion_cue.frame_label
    assert label([], 0.0, 0.0, 0.0) == 0
    assert label([(10.0, 1.0, False)], 0.0, 0.0, 0.0) == 1  # a still obstacle ahead
    assert label([(10.0, 1.0, False), (5.0, -2.0, True)], 0.0, 0.0, 0.0) == 2  # and a mover
    assert label([(-5.0, 0.0, True)], 0.0, 0.0, 0.0) == 0  # behind
    assert label([(20.0, 0.0, True)], 0.0, 0.0, 0.0) == 0  # too far
    assert label([(3.0, 8.0, True)], 0.0, 0.0, 0.0) == 0  # too far to the side
    assert label([(0.0, 10.0, True)], 0.0, 0.0, np.pi / 2) == 2  # heading +y


def test_step_change_is_each_positions_change_between_consecutive_maps():
    maps = np.zeros((3, 128, 7, 7), np.float32)
    maps[1, :, 2, 3] = 1.0  # one position lights up in frame 1, then goes dark again
    change = motion_cue.step_change(maps)
    assert change.shape == (2, 49)
    lit = 2 * 7 + 3
    assert np.isclose(change[0, lit], np.sqrt(128)) and np.isclose(change[1, lit], np.sqrt(128))
    assert np.count_nonzero(change) == 2


def test_the_expert_flies_a_dynamic_world_and_labels_every_frame():
    gray, labels = motion_cue.fly(100, "dynamic", max_frames=6)
    assert gray.ndim == 3 and len(gray) == len(labels) == 6
    assert set(np.unique(labels)) <= {0, 1, 2}
