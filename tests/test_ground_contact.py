"""tools/ground_contact.py: contact depths of held-up and grounded obstacles, and the summary."""

import numpy as np

from tests.tool_module import load_tool

ground_contact = load_tool("ground_contact")


def _scene():
    """A 20x10 frame: ground below row 10 at depth 30 - row; a box standing on the ground at
    5 m (rows 5-12, columns 1-3) and a board held up at 4 m (rows 2-6, columns 6-8)."""
    true = np.tile((30.0 - np.arange(20.0))[:, None], (1, 10))
    labels = np.full((20, 10), -1)
    true[5:13, 1:4], labels[5:13, 1:4] = 5.0, 0
    true[2:7, 6:9], labels[2:7, 6:9] = 4.0, 1
    return true, labels


def test_the_contact_depth_is_the_ground_under_the_lowest_pixel():
    true, labels = _scene()
    cols = {(i, j): (d, d_c) for i, j, _, d, d_c in ground_contact.contact_columns(true, labels)}
    assert set(cols) == {(0, 1), (0, 2), (0, 3), (1, 6), (1, 7), (1, 8)}
    assert cols[(0, 2)] == (5.0, 30.0 - 13)  # the ground row right under the box
    assert cols[(1, 7)] == (4.0, 30.0 - 7)  # under the board: far ground, held up
    assert not list(ground_contact.contact_columns(true, labels, range_m=3.0))
    labels[13, 1:4] = 1  # another obstacle under the box: no contact seen
    assert {i for i, *_ in ground_contact.contact_columns(true, labels)} == {1}


def test_summary_counts_held_up_columns_read_at_their_contact():
    ratios = {"board": [(5.0, 5.8), (1.1, 5.8), (4.0, 3.0)], "box": [(1.0, 1.0), (1.2, 1.1)]}
    out = ground_contact.summarise(ratios)
    assert out["board"]["held_up_columns"] == 3
    assert np.isclose(out["board"]["held_up_read_at_contact"], 2 / 3)
    assert out["box"]["held_up_columns"] == 0 and out["box"]["held_up_read_at_contact"] is None
    assert np.isclose(out["box"]["median_est_over_true"], np.sqrt(1.2))
