"""Flight recordings (Rerun .rrd): a short scheduled flight recorded through
``codrone eval flights --record``, read back through Rerun's Python API; ``codrone view``
in headless Chromium; the flags refused cleanly without the viewer extra."""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from codrone.cli import main
from tests.browser import chromium_path, colourful, colours, screenshot

ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "figures" / "viewer.png"
# What a reader looks for in the viewer: each must name at least one recorded entity.
WANTED = ("camera", "depth", "occupancy", "scheduler", "vlm", "path")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, list[dict]]:
    """One scheduled flight of 6 sim s (offload with depth on a real trace), recorded; its
    .rrd and its decision log (the timeline). Seed 16 at 4 m/s ends a few metres before a
    wall, so the occupancy grid has something to show (README's screenshot)."""
    pytest.importorskip("rerun")
    out = tmp_path_factory.mktemp("record")
    code = main(["eval", "flights", "--scheduler", "offload", "--trace", "bw2", "--seeds", "16",
                 "--difficulty", "mixed", "--speed", "4", "--time-limit", "6", "--workers", "1",
                 "--record", str(out / "rrd"), "--timeline", str(out / "timeline.jsonl")])
    assert code == 0
    files = sorted((out / "rrd").glob("*.rrd"))
    assert [f.name for f in files] == ["offload-bw2-off-v4-s16.rrd"]
    timeline = [json.loads(line) for line in (out / "timeline.jsonl").read_text().splitlines()]
    return files[0], timeline


def _rows_per_entity(path: Path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        name = str(chunk.entity_path).lstrip("/")
        rows[name] = rows.get(name, 0) + chunk.num_rows
    return rows


def _bar_charts(path: Path, entity: str) -> list[dict]:
    """Each BarChart logged at ``entity``, in time order: its values and abscissa/widths."""
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(path).stream().collect().stream():
        if str(chunk.entity_path).lstrip("/") != entity:
            continue
        batch = chunk.to_record_batch()
        cols = {name.split(":")[-1]: batch.column(name).to_pylist() for name in batch.schema.names}
        none = [None] * chunk.num_rows
        rows = zip(cols["flight_time"], cols["values"], cols.get("abscissa", none),
                   cols.get("widths", none), strict=True)  # fmt: skip
        for t, values, abscissa, widths in rows:
            out.append({"t": t, "values": values[0]["buffer"], "abscissa": abscissa,
                        "widths": widths})  # fmt: skip
    return sorted(out, key=lambda r: r["t"])


def test_the_occupancy_grid_shows_an_obstacle_and_caas_window(recorded):
    from navcore.caa import CaaParams

    path, _ = recorded
    grids = _bar_charts(path, "edge/occupancy")
    windows = _bar_charts(path, "edge/occupancy_window")
    assert len(grids) == len(windows) > 0
    assert max(grids[-1]["values"]) >= CaaParams().t_low  # the wall ahead, at the end
    for grid, window in zip(grids, windows, strict=True):
        assert window["t"] == grid["t"]
        assert window["values"] == [1.0]  # one band, the grid's full height
        (centre,), (width,) = window["abscissa"][0]["buffer"], window["widths"]
        assert 1 <= width <= CaaParams().drone_width_cols + 1  # ŵ columns, rounded out
        lo, hi = centre - (width - 1) / 2, centre + (width - 1) / 2  # first and last column
        assert lo >= 0 and hi < len(grid["values"])


def test_the_recording_holds_every_entity_and_one_frame_per_decision(recorded):
    path, timeline = recorded
    rows = _rows_per_entity(path)
    for word in WANTED:
        assert any(word in name for name in rows), (word, sorted(rows))
    flown = [d for d in timeline if d["action"] != "vlm-session"]
    assert len(flown) >= 40  # 6 s at up to 10 Hz
    for entity in ("camera/gray", "edge/depth", "nav/s", "nav/v", "latency/e2e_ms",
                   "scheduler/action", "world/drone"):
        assert rows[entity] == len(flown), entity
    # offload sends every frame with depth unless the edge times out: occupancy, the RGB
    # frame and CAA's window on each decision that had a depth map, and on no other.
    with_depth = sum(d["depth_used"] for d in flown)
    assert with_depth > 0
    assert rows["edge/occupancy"] == rows["edge/occupancy_window"] == with_depth
    assert rows["camera/rgb"] == with_depth
    assert rows["world/path"] == rows["flight/end"] == 1


def _viewer_processes(web_port: int, wait_s: float = 5.0) -> list[int]:
    """Pids whose command line serves the web viewer on ``web_port``, after up to
    ``wait_s`` for them to go."""
    needle = f"--web-viewer-port\0{web_port}\0".encode()
    deadline = time.monotonic() + wait_s
    while True:
        found = []
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                with contextlib.suppress(OSError):
                    if needle in (entry / "cmdline").read_bytes():
                        found.append(int(entry.name))
        if not found or time.monotonic() > deadline:
            return found
        time.sleep(0.1)


def test_codrone_view_draws_the_recording_in_headless_chromium(recorded, tmp_path):
    if chromium_path() is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run installs it)")
    path, _ = recorded
    from codrone.record.view import free_tcp_port

    web, grpc = free_tcp_port(), free_tcp_port()
    proc = subprocess.Popen([sys.executable, "-m", "codrone.cli", "view", str(path), "--port",
                             str(web), "--grpc-port", str(grpc), "--no-open"],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # printed once the viewer answers (bounded: 30 s)
        match = re.search(r"(http://127\.0\.0\.1:\d+/\?url=\S+)", line)
        assert match, line
        assert f"127.0.0.1%3A{grpc}%2Fproxy" in match.group(1)
        png = screenshot(match.group(1), timeout_s=200.0)
    finally:
        proc.terminate()
        proc.wait(15)
    assert _viewer_processes(web) == [], "the viewer outlived codrone view"
    (tmp_path / "viewer.png").write_bytes(png)
    if os.environ.get("CODRONE_WRITE_FIGURES"):  # README's screenshot comes from here
        FIGURE.write_bytes(png)
    assert colourful(png), f"the page looks blank: {colours(png)} colours"


def test_without_the_viewer_extra_record_and_view_are_refused_in_one_line(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now fails
    rrd = tmp_path / "f.rrd"
    rrd.write_bytes(b"")
    assert main(["view", str(rrd), "--no-open"]) == 2
    assert main(["eval", "flights", "--policy", "simple", "--seeds", "1", "--time-limit", "1",
                 "--workers", "1", "--record", str(tmp_path / "rec")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2
    assert all("viewer extra" in line and "rerun-sdk" in line for line in lines)
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize(("name", "content", "says"), [
    ("missing.rrd", None, "no such recording"),
    ("flight.json", b"{}", "not a Rerun recording"),
])  # fmt: skip
def test_view_refuses_what_is_not_a_recording(tmp_path, capsys, name, content, says):
    pytest.importorskip("rerun")
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    assert main(["view", str(path), "--no-open"]) == 2
    assert says in capsys.readouterr().err
