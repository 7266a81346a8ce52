"""SimCore's render_on_demand: a deferred frame, read late, has the pixels the frame
rendered at its capture has; a frame nobody reads is never rendered."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_bridge.camera import ForwardCamera
from sitl_bridge.sim import DeferredFrame, SimConfig, SimCore
from sitl_bridge.world import generate_world

# mixed seed 101 (a tuning world): a person patrols at x ~ 27 m and a cart at ~ 55 m, so
# the moving obstacles are streamed, and move, between a capture and its late read.
WORLD = (101, "mixed")


def _fly(sim: SimCore, steps: int, k0: int = 0):
    """The same commands for every core: forward 2 m/s, yaw swinging (the view turns)."""
    for k in range(k0, k0 + steps):
        sim.vehicle.set_velocity_body(2.0, 0.0, 0.0, 0.3 * np.sin(k / 150.0))
        yield sim.step()


def _take_off(sim: SimCore) -> None:
    sim.vehicle.set_position(0.0, 0.0, -2.0)
    for _ in range(400):
        sim.step()


def test_deferred_frames_read_late_match_frames_rendered_at_capture():
    world = generate_world(*WORLD)
    assert any(o.motion is not None and o.motion.mode == "patrol" for o in world.obstacles)
    with SimCore(world) as eager, SimCore(world, SimConfig(render_on_demand=True)) as lazy:
        _take_off(eager)
        _take_off(lazy)
        expected = {}
        held: list[DeferredFrame] = []
        late: list[tuple[DeferredFrame, float]] = []  # (frame, scene time when read)
        pending: DeferredFrame | None = None
        for e, r in zip(_fly(eager, 1500), _fly(lazy, 1500), strict=True):
            assert r.truth == e.truth  # the same physics, step by step
            if r.frame is None:
                continue
            expected[e.frame.seq] = e.frame
            assert isinstance(r.frame, DeferredFrame)
            if r.frame.seq % 7 == 0:
                held.append(r.frame)  # kept: rendered at the next stream change at latest
            if pending is not None:  # read 0.1 s late: moving obstacles have moved on
                late.append((pending, lazy.scene._t_s))
                assert pending.rgb is not None
            pending = r.frame if r.frame.seq % 3 == 0 else None
        checked = [f for f, _ in late] + held
        assert len(checked) > 60
        assert any(t != f.t_capture_s for f, t in late)
        for f in checked:
            want = expected[f.seq]
            assert f.t_capture_s == want.t_capture_s
            assert np.array_equal(f.rgb, want.rgb) and np.array_equal(f.depth_m, want.depth_m)


def test_frames_nobody_reads_are_not_rendered(monkeypatch):
    calls = []
    render = ForwardCamera.render
    monkeypatch.setattr(ForwardCamera, "render",
                        lambda self, *a, **k: calls.append(1) or render(self, *a, **k))  # fmt: skip
    with SimCore(generate_world(*WORLD), SimConfig(render_on_demand=True)) as sim:
        _take_off(sim)
        seqs = [r.frame.seq for r in _fly(sim, 300) if r.frame is not None]
        assert len(seqs) == 30 and seqs == list(range(seqs[0], seqs[0] + 30))
        assert not calls  # captured, none read (and none held over a change of bodies)
        frame = None
        for r in _fly(sim, 10, 300):
            frame = r.frame or frame
        assert isinstance(frame, DeferredFrame) and not frame.rendered and not calls
        assert frame.depth_m.shape == (200, 200) and frame.rendered and len(calls) == 1
        assert frame.rgb.shape == (200, 200, 3) and len(calls) == 1  # rendered once
        unread = None
        for r in _fly(sim, 10, 310):
            unread = r.frame or unread
    assert frame.rgb.shape == (200, 200, 3)  # a rendered frame outlives its core
    with pytest.raises(RuntimeError, match="closed"):
        _ = unread.rgb
