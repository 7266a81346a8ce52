"""codrone bench depth: scoring inside obstacle pixels by class, and the CLI's JSON."""

import json
from types import SimpleNamespace

import numpy as np

from codrone.bench.depth import _score, _Tally, bench_depth, format_bench_depth
from codrone.cli import main
from sitl_bridge.obstacles import Motion, Obstacle


def _scene():
    """200×200: ground at 30 m, a novel obstacle at 5 m over columns 50-59 in the band, a
    seen one at 20 m (beyond the recall range) and a moving one at 4 m."""
    true = np.full((200, 200), 30.0, np.float32)
    labels = np.full((200, 200), -1)
    for i, (cols, d) in enumerate(((slice(50, 60), 5.0), (slice(100, 120), 20.0),
                                   (slice(150, 155), 4.0))):  # fmt: skip
        true[80:120, cols], labels[80:120, cols] = d, i
    world = SimpleNamespace(obstacles=[
        Obstacle("thin_pole", 0, 0, 0, (0.1, 0.1, 3), True),
        Obstacle("barrier", 0, 0, 0, (0.5, 2, 1), True),
        Obstacle("person", 0, 0, 0, (0.45, 0.45, 2), True, Motion("patrol", ((0, 0), (1, 0)))),
    ])  # fmt: skip
    return true, labels, world


def test_exact_depth_scores_perfectly_and_blind_depth_misses_the_novel_obstacle():
    true, labels, world = _scene()
    exact, blind = _Tally(), _Tally()
    _score(exact, true.copy(), true, labels, world)
    _score(blind, np.full_like(true, 30.0), true, labels, world)
    for cls in ("novel", "moving", "seen", "background"):
        assert exact.summary(cls)["abs_rel"] == 0.0 and exact.summary(cls)["delta1"] == 1.0
    assert exact.summary("novel")["occupancy_recall"] == 1.0
    assert exact.summary("novel")["columns"] == 10 and exact.summary("moving")["columns"] == 5
    assert exact.summary("seen")["columns"] == 0  # 20 m: outside the recall range
    assert exact.summary("background")["false_occupancy"] == 0.0
    assert blind.summary("novel")["occupancy_recall"] == 0.0
    assert blind.summary("novel")["abs_rel"] == 5.0  # |30 - 5| / 5
    assert blind.summary("kind:thin_pole")["occupancy_recall"] == 0.0
    phantom = _Tally()
    _score(phantom, np.full_like(true, 3.0), true, labels, world)
    assert phantom.summary("background")["false_occupancy"] == 1.0


def test_bench_pools_mixes_and_puts_models_side_by_side():
    result = bench_depth(["mixed"], [2100], ["truth=gt", "old=standin"], frames_per_world=3)
    assert result["frames"] == 3 and set(result["models"]) == {"truth", "old"}
    truth = result["models"]["truth"]["by_class"]
    assert truth["background"]["abs_rel"] == 0.0 and truth["background"]["pixels"] > 10000
    assert result["models"]["old"]["by_class"]["background"]["abs_rel"] > 0.0
    assert result["models"]["old"]["ms_per_frame"] > 0.0
    text = format_bench_depth(result)
    assert "truth" in text and "old" in text and "novel" in text


def test_cli_writes_the_json_layout(tmp_path, capsys):
    out = tmp_path / "depth.json"
    argv = ["bench", "depth", "--difficulty", "novel", "--seeds", "2101",
            "--frames-per-world", "2", "--models", "gt", "new=standin",
            "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    data = json.loads(out.read_text())
    assert data["reported_model"] == "new"
    assert set(data["by_class"]) >= {"seen", "novel", "moving", "background"}
    assert set(data["by_class"]["novel"]) >= {"abs_rel", "delta1", "occupancy_recall"}
    assert set(data["by_width"]) == {"wide", "narrow"} and data["width_split_px"] == 2.0
    assert set(data["by_width"]["narrow"]["by_class"]) == {"seen", "novel", "moving", "verge"}
    assert isinstance(data["by_kind"], dict)
    assert "AbsRel" in capsys.readouterr().out


def test_apparent_width_is_the_thinner_run_so_a_long_wire_is_narrow():
    from codrone.bench.depth import apparent_width_px

    labels = np.full((40, 60), -1)
    labels[10, 5:55] = 0  # a wire: 50 px long, 1 px thick
    labels[20:30, 10:13] = 1  # a post 3 px across
    labels[20:22, 40:50] = 2  # a board 2 px high
    w = apparent_width_px(labels)
    assert w[10, 30] == 1 and w[25, 11] == 3 and w[21, 45] == 2
    assert w[0, 0] == 40  # the background's own runs: the caller keeps obstacles only


def test_scores_split_by_apparent_width():
    true, labels, world = _scene()
    true[80:120, 70], labels[80:120, 70] = 6.0, 0  # a 1-px sliver of the novel obstacle
    blind = _Tally()
    _score(blind, np.full_like(true, 30.0), true, labels, world)
    assert blind.summary("narrow:novel")["columns"] == 1
    assert blind.summary("wide:novel")["columns"] == 10
    assert blind.summary("narrow:kind:thin_pole")["pixels"] == 40
    assert blind.summary("narrow:novel")["abs_rel"] == 4.0  # |30 - 6| / 6
    assert blind.summary("wide:moving")["columns"] == 5
    assert blind.summary("narrow:moving")["columns"] == 0
