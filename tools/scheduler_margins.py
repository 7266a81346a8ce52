"""Along one scheduled flight, how far a learned actor was from asking for depth: at each
decision the chosen action's logit minus the best depth action's, beside what the state
showed (novelty, NavNet's p) and what the drone was near (from the ground truth).

    python tools/scheduler_margins.py --seed 7700 --difficulty mixed --speed 2 --trace bw1

Flies the shipped ``a2c`` (or ``--weights FILE``) with the steer CAA and the broad2 depth
stand-in, NavNet on onnxruntime, as tools/compare_schedulers.py does; prints a summary
and the last ``--tail`` decisions.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--difficulty", default="mixed")
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--trace", default="bw1")
    ap.add_argument("--time-limit", type=float, default=90.0)
    ap.add_argument("--weights", default=None, help="an actor file (default: the shipped a2c)")
    ap.add_argument("--depth-model", default="standin:edge/weights/standin_depth_broad2.onnx")
    ap.add_argument("--tail", type=int, default=20)
    args = ap.parse_args(argv)
    from codrone.sim.threads import single_threaded

    single_threaded()
    from codrone.sim.flight import SimFlight, near_class
    from codrone.sim.latency_files import make_latency
    from codrone.sim.pipeline import Pipeline
    from navcore.caa import ControlParams
    from navcore.scheduler import MlpScheduler, make_scheduler
    from sitl_bridge.world import generate_world

    actor = MlpScheduler(args.weights) if args.weights else make_scheduler("a2c")
    if not isinstance(actor, MlpScheduler):
        raise SystemExit("not a learned actor")
    depth_idx = [i for i, a in enumerate(actor.actions) if a.depth]
    latency = make_latency("jetson-nano", "gpu-workstation", args.trace, 40.0)
    pipeline = Pipeline(latency, actor.nav_colour, 0.25, depth_spec=args.depth_model,
                        nav_runtime="onnx", novelty=True)  # fmt: skip
    rows = []
    world = generate_world(args.seed, args.difficulty)
    with SimFlight(world, pipeline, ControlParams(v_max_m_s=args.speed), args.time_limit,
                   seed=args.seed, caa_mode="steer") as flight:  # fmt: skip
        while not flight.done:
            x = flight.features()
            logits = actor.logits(x)
            chosen = int(np.argmax(logits))
            margin = float(logits[chosen] - max(logits[i] for i in depth_idx))
            rows.append((flight.t, flight.truth.nearest_obstacle_m, near_class(flight.truth),
                         float(x[4]), float(x[1]), margin, actor.actions[chosen]))  # fmt: skip
            if flight.decide(actor.actions[chosen]) is None:
                break
        end, dist = flight.sim.end_reason, flight.truth.distance_m
    margins = np.array([r[5] for r in rows])
    near = np.array([r[5] for r in rows if r[2] == "novel"])
    print(f"{actor.name}, {args.difficulty} {args.seed}, {args.speed:g} m/s, {args.trace}: "
          f"{end} at {dist:.1f} m, {len(rows)} decisions, {int(np.sum(margins <= 0))} chose depth")
    print(f"margin of the chosen action over the best depth action (logits): median "
          f"{np.median(margins):.2f}, least {margins.min():.2f}; within 10 m of a novel "
          f"obstacle ({len(near)} decisions): median "
          f"{np.median(near) if len(near) else float('nan'):.2f}")  # fmt: skip
    print("t s | nearest m | class | novelty input | p input | margin | action")
    for t, d, cls, nov, p, m, a in rows[-args.tail:]:
        print(f"{t:6.2f} | {d:5.1f} | {cls} | {nov:+.2f} | {p:+.2f} | {m:.2f} | "
              f"{a.where}{'+depth' if a.depth else ''} q{a.quality}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
