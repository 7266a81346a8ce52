"""The shared HSDPA traces held for the scheduler's training, and the rest held out."""

import pytest

from codrone.scheduler.env import SchedulerEnv
from codrone.scheduler.traces import expand_trace_names, hsdpa_split
from codrone.training.train_scheduler import _expand


def _folder(tmp_path, names):
    for n in names:
        (tmp_path / n).write_text("0.0\t1.0\n1.0\t1.0\n")
    return tmp_path


def test_the_split_leaves_out_the_bw_sources_and_alternates(tmp_path):
    names = ["a", "b", "c", "d", "e", "norway_bus_2", "norway_tram_48", "LICENSE-traces"]
    split = hsdpa_split(_folder(tmp_path, names))
    assert split == {"train": ["hsdpa:a", "hsdpa:c", "hsdpa:e"],
                     "heldout": ["hsdpa:b", "hsdpa:d"]}  # fmt: skip


def test_names_expand_in_order_without_duplicates(tmp_path):
    root = _folder(tmp_path, ["a", "b", "c"])
    assert expand_trace_names(["bw1", "hsdpa-train", "hsdpa:a", "bw1"], root) == [
        "bw1", "hsdpa:a", "hsdpa:c"]  # fmt: skip
    assert expand_trace_names(["hsdpa-heldout"], root) == ["hsdpa:b"]


def test_an_empty_trace_folder_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        hsdpa_split(tmp_path)


def test_the_shared_training_traces_fly_in_the_environment():
    try:
        train = _expand(("hsdpa-train",))
    except FileNotFoundError:
        pytest.skip("no ../shared/traces/hsdpa here")
    held = set(hsdpa_split()["heldout"])
    assert train and not held & set(train)
    e = SchedulerEnv(episode_s=1.0, seeds=[100], traces=tuple(train[:2]))
    try:
        _, info = e.reset(seed=0)
        assert info["trace"] in train[:2]
        _, reward, *_ = e.step(2)  # an edge action: the link is in the loop
        assert reward >= 0.0
    finally:
        e.close()
