"""Pictures of the difficulty mixes for docs/sitl-world.md.

One camera frame (the simulator's own 200x200 render) per obstacle kind the mixes add,
each placed 7 m ahead of a drone at 2 m on a straight road, and one ``flight.png`` per mix
(:func:`codrone.flight_plot.plot_flight`) of the privileged expert's first ``--seconds``
of flight. Run::

    PYTHONPATH=. .venv/bin/python -m codrone.sim.world_pictures --out docs/img/worlds --seed 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from codrone.flight_plot import plot_flight
from codrone.sim.expert import ExpertPolicy
from codrone.sim.flight import fly
from navcore.caa import ControlParams
from sitl_bridge.sim import SimConfig, SimCore
from sitl_bridge.world import MIXES, Motion, Obstacle, generate_world, straight_world

_AHEAD_M = 7.0
# (name, obstacle at x = _AHEAD_M on a 7 m straight road; lateral y is + left)
_KINDS: tuple[tuple[str, Obstacle], ...] = (
    ("trailer", Obstacle("trailer", _AHEAD_M + 2.0, 0.5, 0.0, (4.0, 2.3, 2.15), True)),
    ("wire", Obstacle("wire", _AHEAD_M, 1.2, 0.0, (0.08, 4.6, 2.1), True)),
    ("thin_pole", Obstacle("thin_pole", _AHEAD_M, 0.3, 0.0, (0.08, 0.08, 3.0), True)),
    ("striped_barrier",
     Obstacle("striped_barrier", _AHEAD_M, 0.5, 0.0, (0.1, 2.5, 2.25), True)),
    ("road_block", Obstacle("road_block", _AHEAD_M, 0.5, 0.0, (1.5, 2.0, 2.4), True)),
    ("branch", Obstacle("branch", _AHEAD_M, 3.5 + 0.9 - 1.45, 0.0, (0.8, 2.9, 2.6), True)),
    ("person", Obstacle("person", _AHEAD_M, 0.3, 1.2, (0.45, 0.45, 2.0), True)),
    ("cart", Obstacle("cart", _AHEAD_M, -0.5, 1.57, (1.2, 0.8, 2.1), True)),
    ("van", Obstacle("van", _AHEAD_M + 3.0, 1.2, 3.14, (4.5, 2.0, 2.6), True)),
    ("panel", Obstacle("panel", _AHEAD_M, -1.0, 0.0, (0.3, 4.5, 3.0), True,
                       Motion("rise", (), 2.0, 0.0, 100.0))),
    ("verge_bush", Obstacle("bush", _AHEAD_M, -3.5 - 0.95, 0.0, (1.8, 1.8, 2.6), False)),
)  # fmt: skip


def kind_frames(out: Path) -> list[Path]:
    """Render one frame per added kind into ``out``; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, obstacle in _KINDS:
        with SimCore(straight_world(obstacles=(obstacle,)), SimConfig()) as sim:
            sim.vehicle.state.position_ned[:] = (0.0, 0.0, -2.0)
            sim.vehicle.set_position(0.0, 0.0, -2.0)
            for _ in range(5):  # a risen panel counts as set off at once (trigger 100 m)
                sim.step()
            if obstacle.motion is not None:
                sim.triggers = {0: -100.0}
                sim.step()
            frame = sim.render()
        path = out / f"kind_{name}.png"
        cv2.imwrite(str(path), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        written.append(path)
    return written


class _Recording(ExpertPolicy):
    """The expert, keeping the (t, north, east) it was shown, every 0.5 s."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.trajectory: list[tuple[float, float, float]] = []

    def observe(self, truth) -> None:  # sitl_bridge.sim.GroundTruth
        super().observe(truth)
        if not self.trajectory or truth.t_s - self.trajectory[-1][0] >= 0.5:
            n, e, _ = truth.position_ned
            self.trajectory.append((truth.t_s, n, e))


def mix_flights(out: Path, seed: int, seconds: float, v_max: float = 2.0) -> list[Path]:
    """One flight.png per mix: the expert's path over the mix's world of ``seed``."""
    written = []
    for mix in MIXES:
        world = generate_world(seed, mix)
        policy = _Recording(world, v_max_m_s=v_max)
        rec = fly(world, policy, ControlParams(v_max_m_s=v_max), time_limit_s=seconds)
        path = out / f"flight_{mix}.png"
        plot_flight(
            world,
            policy.trajectory,
            path,
            title=f"{mix}, seed {seed}, expert at {v_max:g} m/s: {rec.end_reason} "
            f"after {rec.distance_m:.0f} m",
        )
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/worlds")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--no-flights", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    for p in kind_frames(out):
        print(p)
    if not args.no_flights:
        for p in mix_flights(out, args.seed, args.seconds):
            print(p)


if __name__ == "__main__":
    main()
