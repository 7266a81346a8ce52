"""Decision log: one JSON object per line, flushed as it is written.

A crash or a power cut loses at most the line being written; a reader can follow the file
while the drone flies (``tail -f``). Fields are documented in ``DecisionRecord``.

The log must never stop a flight. A write that fails (the disk is full, the card went
read-only) is reported once, with the path and the reason; the records that follow are
counted (``failed``) and not written, and every ``retry_s`` the file is opened again, so
that writing resumes when space returns (after a newline, in case a record was torn).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DecisionRecord:
    t_s: float  # wall-clock time of the decision (time.time())
    frame_seq: int
    frame_t_s: float  # wall-clock capture time of the frame the decision used
    s: float  # steering, [-1, 1]
    p: float  # collision probability, [0, 1]
    forward_m_s: float  # commanded body forward speed
    yaw_rate_deg_s: float  # commanded yaw rate
    latency_ms: float | None  # frame capture → first setpoint carrying this decision
    policy: str
    source: str = "onboard"  # "onboard" or "edge": whose (s, p) was flown
    offload_reason: str | None = None  # why the edge's answer was not used (timeout, …)
    window_risk: float | None = None  # CAA's occupancy window maximum, when depth helped
    caa_branch: str | None = None  # CAA's branch: follow, gap, slow, closing, stop
    action: str | None = None  # the scheduler's ⟨l, o, c⟩: onboard, edge@q80, edge+depth@q95
    bandwidth_mbit_s: float | None = None  # the scheduler's w_t reading, Mbit/s


class DecisionLog:
    def __init__(self, path: str | Path | None, retry_s: float = 10.0) -> None:
        """Raises OSError if ``path`` cannot be opened (the caller reports it at start-up)."""
        self.path = Path(path) if path else None
        self._fh: IO[str] | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = self.path.open("a", encoding="utf-8")
        self.count = 0
        self.dropped = 0  # records that came after close: counted and reported, not lost quietly
        self.failed = 0  # records that could not be written (disk full, read-only, ...)
        self.retry_s = retry_s
        self._closed = False
        self._failing_since: float | None = None  # monotonic s of the first failed write
        self._retry_at = 0.0

    def write(self, record: DecisionRecord) -> None:
        self.count += 1
        if self._closed or self.path is None:
            if self.path is not None:
                self.dropped += 1
                log.error(
                    "decision record for frame %d came after %s was closed: not written "
                    "(%d so far)", record.frame_seq, self.path, self.dropped,
                )  # fmt: skip
            return
        row = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(record).items()
        }
        line = json.dumps(row, separators=(",", ":")) + "\n"
        if self._fh is None and not self._reopen():
            self.failed += 1
            return
        assert self._fh is not None
        try:
            self._fh.write(line)
            self._fh.flush()
        except OSError as exc:
            self.failed += 1
            self._fail(exc)
            return
        if self._failing_since is not None:
            log.warning(
                "decision log %s is writable again; %d records could not be written",
                self.path, self.failed,
            )  # fmt: skip
            self._failing_since = None

    def _fail(self, exc: OSError) -> None:
        """Drop the broken file object; report the first failure only."""
        fh, self._fh = self._fh, None
        if fh is not None:
            with contextlib.suppress(OSError):
                fh.close()  # its unwritten buffer goes with it: it would fail again
        now = time.monotonic()
        self._retry_at = now + self.retry_s
        if self._failing_since is None:
            self._failing_since = now
            log.error(
                "decision log %s cannot be written (%s): the flight goes on; records are "
                "counted and not written, retried every %.0f s",
                self.path, exc.strerror or exc, self.retry_s,
            )  # fmt: skip

    def _reopen(self) -> bool:
        if time.monotonic() < self._retry_at or self.path is None:
            return False
        try:
            torn = False  # a record torn by the failure must not swallow the next one
            if self.path.is_file() and self.path.stat().st_size > 0:
                with self.path.open("rb") as end:
                    end.seek(-1, 2)
                    torn = end.read(1) != b"\n"
            fh = self.path.open("a", encoding="utf-8")
            if torn:
                fh.write("\n")
        except OSError as exc:
            self._fail(exc)
            return False
        self._fh = fh
        return True

    def close(self) -> None:
        self._closed = True
        fh, self._fh = self._fh, None
        if fh is not None:
            try:
                fh.close()
            except OSError as exc:  # the last lines could not be flushed: say so once
                self._fail(exc)
        if self.failed:
            log.warning("decision log %s: %d of %d records could not be written",
                      self.path, self.failed, self.count)  # fmt: skip


def read_decision_log(path: str | Path) -> list[dict]:
    """Read a log back, skipping a torn last line (the one a crash may leave)."""
    rows = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows
