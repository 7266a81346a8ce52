"""The demo's recording (``codrone demo --record``): the companion records what it saw
and decided (``companion --record``, on the flight's clock: wall seconds since its first
recorded frame); after the flight the demo adds what only the lab knows (the road and
the obstacles, the path flown from the bridge's result, the VLM sessions from their call
log, the end reason) and merges both into one file with the wheel's ``rerun rrd merge``."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

from companion.recording import RecordingWriter
from sitl_bridge.world import WorldSpec

COMPANION_PART = "companion.rrd"  # what the companion writes; merged, then removed
RECORDING_ID = "companion"  # the companion names its recording by the file's stem


def add_lab_side(
    out_path: Path, world: WorldSpec, result: dict[str, Any], decisions: list[dict[str, Any]],
    calls: list[dict[str, Any]], live_url: str | None = None,
) -> Path:  # fmt: skip
    """Write the lab's side of the recording to ``out_path`` (same recording id as the
    companion's, so the two merge into one flight); also to ``live_url``'s viewer."""
    writer = RecordingWriter(out_path, RECORDING_ID, live_url=live_url)
    try:
        writer.world(world.centreline, world.road_width_m, [
            ((o.x, o.y, o.size[2] / 2.0), o.size, o.yaw, o.kind) for o in world.obstacles])
        t0 = next((float(d["frame_t_s"]) for d in decisions if d.get("frame_t_s")), None)
        t_end = float(decisions[-1]["t_s"]) - t0 if decisions and t0 is not None else 0.0
        # The session log's t_s is the companion's monotonic clock, the demo's too.
        mono_to_wall = time.time() - time.monotonic()
        writer.vlm(0.0, "sessions", f"VLM module: {'on' if calls else 'off or unused'}")
        for r in calls:
            t = r.get("t_s")
            if not isinstance(t, (int, float)) or t0 is None:
                continue
            at = max(0.0, float(t) + mono_to_wall - t0)
            event = str(r.get("event", ""))
            entity = "sessions" if event.startswith("session") else "calls"
            level = "WARN" if "reject" in event or "fallback" in event else "INFO"
            text = json.dumps({k: v for k, v in r.items() if k != "t_s"})[:2000]
            writer.vlm(at, entity, text, level)
        trajectory = result.get("trajectory_t_north_east", [])
        path = [(float(n), -float(e), float(result.get("altitude_m", 2.0)))
                for _, n, e in trajectory]  # fmt: skip
        writer.end(t_end, str(result.get("end_reason", "unknown")), path)
    finally:
        writer.close()
    return out_path


def merge(parts: list[Path], out_path: Path) -> None:
    """One .rrd of ``parts`` (``rerun rrd merge``); raises RuntimeError on failure."""
    from codrone.record.view import rerun_command

    done = subprocess.run(rerun_command(["rrd", "merge", *map(str, parts), "-o", str(out_path)]),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    if done.returncode != 0 or not out_path.exists():
        raise RuntimeError(f"rerun rrd merge failed: {done.stderr.strip()[-300:]}")


def finish(out: Path, world: WorldSpec, result: dict[str, Any], decisions: list[dict[str, Any]],
           calls: list[dict[str, Any]], record_path: Path, live_url: str | None = None,
           ) -> Path:  # fmt: skip
    """The demo's one recording at ``record_path``: the companion's part and the lab's
    (the lab's streamed to ``live_url`` too, where the demo has a live viewer)."""
    lab = add_lab_side(out / "world.rrd", world, result, decisions, calls, live_url)
    part = out / COMPANION_PART
    merge([part, lab] if part.exists() else [lab], record_path)
    lab.unlink(missing_ok=True)
    part.unlink(missing_ok=True)
    return record_path
