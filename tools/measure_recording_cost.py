"""What the companion's recording costs per decision: the decision loop's side (queueing,
``CompanionRecorder.decision``) and the recording thread's (gray conversion, JPEG and
depth encoding, writing), on 200x200 SITL-sized frames at 10 decisions a second.

    PYTHONPATH=. .venv/bin/python tools/measure_recording_cost.py --decisions 300
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from companion.recording import CompanionRecorder, RecordingWriter


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--decisions", type=int, default=300)
    ap.add_argument("--hz", type=float, default=10.0)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (200, 200, 3), dtype=np.uint8)
    depth = rng.uniform(1, 30, (200, 200)).astype(np.float32)
    occ = rng.uniform(0, 1, 200).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        rec = CompanionRecorder(Path(tmp) / "loop.rrd")
        costs = []
        for i in range(args.decisions):
            frame = SimpleNamespace(t_capture_s=time.time(), rgb=rgb, depth_m=depth, seq=i)
            d = SimpleNamespace(s=0.1, p=0.2, occupancy=occ if i % 2 else None)
            cmd = SimpleNamespace(forward_m_s=1.5, yaw_rate_rad_s=0.1)
            t0 = time.perf_counter()
            rec.decision(frame, d, cmd, 80.0, {"source": "edge", "action": "edge+depth@q80"})
            costs.append(time.perf_counter() - t0)
            time.sleep(1.0 / args.hz)
        rec.close()
        c = np.array(costs) * 1e3
        print(f"decision loop side: mean {c.mean():.4f} ms, p99 {np.percentile(c, 99):.4f} ms, "
              f"max {c.max():.4f} ms over {len(c)} decisions; dropped {rec.background.dropped}")
        w = RecordingWriter(Path(tmp) / "thread.rrd", "thread")
        t0 = time.perf_counter()
        for i in range(args.decisions):
            w.decision_from_frame(i / args.hz, rgb, depth, 0.1, 0.2, occ if i % 2 else None,
                                  1.5, 0.1, 80.0, {"source": "edge"})  # fmt: skip
        w.close()
        per = (time.perf_counter() - t0) / args.decisions * 1e3
        print(f"recording thread side: {per:.2f} ms per decision (encode + write)")


if __name__ == "__main__":
    main()
