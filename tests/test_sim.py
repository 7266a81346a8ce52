"""SimCore: simulated time, ground truth, end conditions, camera cadence, streaming."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codrone.bench.sim import bench_sim, format_bench
from sitl_bridge.camera import CameraConfig
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import generate_world, straight_world, wall_world

# Tests that do not look at images keep the camera almost silent: renders are the cost.
QUIET = SimConfig(camera=CameraConfig(rate_hz=0.01))


def _take_off(sim: SimCore, altitude_m: float = 2.0) -> None:
    sim.vehicle.set_position(0.0, 0.0, -altitude_m)
    for _ in range(int(6.0 / sim.dt_s)):
        sim.step()
    assert sim.vehicle.state.altitude_m == pytest.approx(altitude_m, abs=0.05)


def test_hover_in_place_advances_time_by_dt_without_collision():
    with SimCore(straight_world(), QUIET) as sim:
        assert sim.vehicle.state.yaw_rad == pytest.approx(0.0)
        _take_off(sim)
        t0 = sim.t_s
        for k in range(1, 51):
            r = sim.step()
            assert r.truth.t_s == pytest.approx(t0 + k * sim.dt_s)
            assert not r.truth.collision
        assert sim.end_reason is None and not sim.done
        assert abs(r.truth.distance_m) < 0.05 and abs(r.truth.lateral_offset_m) < 0.05


def test_flying_forward_measures_distance_along_the_road():
    with SimCore(straight_world(), QUIET) as sim:
        _take_off(sim)
        start_n = sim.vehicle.state.position_ned[0]
        sim.vehicle.set_velocity_body(3.0, 0.0, 0.0, 0.0)
        for _ in range(500):
            truth = sim.step().truth
        flown = sim.vehicle.state.position_ned[0] - start_n
        assert flown > 10.0
        assert truth.distance_m == pytest.approx(truth.position_ned[0], abs=0.01)
        assert truth.velocity_ned[0] == pytest.approx(3.0, abs=0.05)
        assert sim.end_reason is None


def test_flying_into_a_wall_ends_with_collision_and_freezes_the_vehicle():
    with SimCore(wall_world(15.0), QUIET) as sim:
        _take_off(sim)
        sim.vehicle.set_velocity_body(3.0, 0.0, 0.0, 0.0)
        for _ in range(1000):
            if sim.step().truth.end_reason:
                break
        assert sim.end_reason == "collision" and sim.done
        hit = sim.vehicle.state.position_ned.copy()
        assert 14.0 < hit[0] < 15.0
        for _ in range(100):
            truth = sim.step().truth
        assert truth.end_reason == "collision"
        assert np.allclose(sim.vehicle.state.position_ned, hit)  # no falling, no drifting


def test_a_bump_stops_the_vehicle_at_the_wall_and_it_flies_on():
    cfg = SimConfig(camera=CameraConfig(rate_hz=0.01), bump_on_collision=True)
    with SimCore(wall_world(15.0), cfg) as sim:
        _take_off(sim)
        sim.vehicle.set_velocity_body(3.0, 0.0, 0.0, 0.0)
        for _ in range(1000):
            if sim.step().truth.end_reason:
                break
        assert sim.end_reason == "collision"
        for _ in range(100):  # still pressing against the wall: held there, not through
            truth = sim.step().truth
        assert 14.0 < truth.position_ned[0] < 15.0
        assert truth.position_ned[2] == pytest.approx(-2.0, abs=0.05)  # motors on: no fall
        sim.vehicle.set_velocity_body(-2.0, 0.0, 0.0, 0.0)
        for _ in range(200):
            truth = sim.step().truth
        assert truth.position_ned[0] < 12.0 and not truth.collision  # backed off
        assert truth.end_reason == "collision"  # the episode's end stays recorded


def test_lateral_flight_off_the_road_ends_with_deviation():
    with SimCore(straight_world(), QUIET) as sim:
        _take_off(sim)
        sim.vehicle.set_velocity_body(0.0, 3.0, 0.0, 0.0)  # to the right
        for _ in range(1000):
            truth = sim.step().truth
            if truth.end_reason:
                break
        assert truth.end_reason == "deviation"
        assert truth.lateral_offset_m > sim.road.half_width_m + sim.config.deviation_margin_m
        sim.end_episode("stopped")  # the first reason sticks
        assert sim.step().truth.end_reason == "deviation"


def test_time_limit_ends_the_episode():
    cfg = SimConfig(camera=CameraConfig(rate_hz=0.01), time_limit_s=0.5)
    with SimCore(straight_world(), cfg) as sim:
        reasons = [sim.step().truth.end_reason for _ in range(60)]
        assert reasons[48] is None and reasons[49] == "time_limit" and reasons[-1] == "time_limit"


def test_end_episode_sets_a_sticky_reason():
    with SimCore(straight_world(), QUIET) as sim:
        sim.end_episode("stopped")
        assert sim.step().truth.end_reason == "stopped" and sim.done


def test_camera_fires_every_10_steps_at_100_hz_and_10_hz():
    with SimCore(straight_world()) as sim:
        fired = [k for k in range(1, 61) if sim.step().frame is not None]
        assert fired == [10, 20, 30, 40, 50, 60]
        frame = sim.render()
        assert frame.rgb.shape == (200, 200, 3) and frame.depth_m.shape == (200, 200)


def test_start_view_sees_the_road_ahead():
    with SimCore(straight_world(), QUIET) as sim:
        _take_off(sim)
        f = sim.render()
        asphalt = f.rgb[150:, 90:110].reshape(-1, 3).astype(int)
        grey = np.abs(asphalt - asphalt.mean(axis=1, keepdims=True)).max(axis=1) < 12
        assert grey.mean() > 0.8  # dark grey road straight ahead, under the horizon
        assert f.depth_m[199, 100] == pytest.approx(2.0 / math.tan(math.radians(45)), rel=0.05)


def test_two_cores_in_one_process_do_not_interfere():
    a = SimCore(wall_world(8.0), QUIET)
    b = SimCore(straight_world(), QUIET)
    try:
        assert a.client_id != b.client_id
        for sim in (a, b):
            _take_off(sim)
            sim.vehicle.set_velocity_body(3.0, 0.0, 0.0, 0.0)
        for _ in range(600):
            a.step()
            b.step()
        assert a.end_reason == "collision"
        assert b.end_reason is None and b.last_truth.distance_m > 12.0
        assert a.body_count() != b.body_count() or a.world != b.world
    finally:
        a.close()
        b.close()


def test_streaming_keeps_the_body_count_bounded_over_200_m():
    world = generate_world(3, "medium")
    with SimCore(world, QUIET) as sim:
        counts = []
        for s in np.arange(0.0, 200.0, 2.0):
            x, y, heading = sim.road.point_at(float(s))
            st = sim.vehicle.state
            st.position_ned[:] = (x, -y, -2.0)  # teleport along the centreline
            st.yaw_rad = -heading
            for _ in range(3):
                sim.step()
            counts.append(sim.body_count())
        assert sim.last_truth.distance_m == pytest.approx(198.0, abs=0.5)
        # Whole world would be hundreds of bodies; the window holds a steady few dozen.
        assert max(counts) < 90
        assert max(counts[50:]) - min(counts[50:]) < 25
        assert sim.scene.item_count > 4 * max(counts)


def test_bench_runs_and_formats():
    result = bench_sim(sim_seconds=1.0, seed=0, camera_hz=10.0)
    assert result["frames"] == 10 and result["sim_s"] == pytest.approx(1.0)
    assert result["realtime_factor"] > 0.0
    assert "real-time factor" in format_bench(result)
