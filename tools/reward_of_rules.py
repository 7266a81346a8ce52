"""What the scheduler's training reward pays each rule: fly fixed schedulers and trained
actors through :class:`codrone.scheduler.env.SchedulerEnv` on the same draws (world,
trace, offset, speed) and print return per episode and per decision beside the metres
flown and how each episode ended.

If a rule that flies farther (``local`` on ``mixed``) earns less return than one that
flies less far, the reward, not the learner, is why an actor never asks for depth.

    python tools/reward_of_rules.py --difficulty mixed --speed 2 --episodes 12 \
        --rules onboard local navcore/weights/scheduler_a2c.npz
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from codrone.scheduler.env import REWARDS, SchedulerEnv
from navcore.scheduler import MlpScheduler, canonical, make_scheduler


def _rule(spec: str):
    """An actor's .npz, or any scheduler name :func:`make_scheduler` knows."""
    return MlpScheduler(spec) if spec.endswith(".npz") else make_scheduler(spec)


def make_env(difficulty: str, speed_m_s: float, reward: str, episode_s: float,
             collision_penalty: float) -> SchedulerEnv:  # fmt: skip
    """The shipped ``a2c``'s training setting (extended state, ONNX NavNet, broad2 depth
    stand-in, steer CAA) on one world kind and speed."""
    return SchedulerEnv(difficulty=difficulty, speed_m_s=speed_m_s, reward=reward,
                        episode_s=episode_s, state="extended", nav_runtime="onnx",
                        depth_model="standin:edge/weights/standin_depth_broad2.onnx",
                        caa="steer", collision_penalty=collision_penalty)  # fmt: skip


def fly(env: SchedulerEnv, rule, episodes: int, seed: int) -> list[dict]:
    """One row per episode: return, decisions, depth share, distance, end. Episode ``k``
    resets with ``seed + k``, so every rule meets the same draws."""
    rows, rng = [], np.random.default_rng(seed)
    index = {a: i for i, a in enumerate(env.actions)}
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        ret, n, depth, done = 0.0, 0, 0, False
        while not done:
            action = canonical(rule.choose(obs, rng))
            obs, r, term, trunc, step = env.step(index[action])
            ret, n, depth = ret + r, n + 1, depth + int(action.depth)
            done = term or trunc
        rows.append({"episode": ep, "world_seed": info["world_seed"], "trace": info["trace"],
                     "return": ret, "decisions": n, "depth_share": depth / max(n, 1),
                     "distance_m": step.get("distance_m"),
                     "end": step.get("end_reason")})  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rules", nargs="+", default=["onboard", "local"],
                    help="scheduler names (a2c, local, …) or actor .npz files")  # fmt: skip
    ap.add_argument("--difficulty", default="mixed")
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--episode-s", type=float, default=30.0)
    ap.add_argument("--reward", default="safe-rate", choices=REWARDS)
    ap.add_argument("--collision-penalty", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    env = make_env(args.difficulty, args.speed, args.reward, args.episode_s, args.collision_penalty)
    out = {"settings": {k: v for k, v in vars(args).items() if k != "json"}, "rules": {}}
    print(f"{'rule':28s} {'return/ep':>9s} {'ret/dec':>8s} {'dec/ep':>7s} {'depth':>6s} "
          f"{'metres':>7s}  ends")  # fmt: skip
    for spec in args.rules:
        rows = fly(env, _rule(spec), args.episodes, args.seed)
        ret = np.array([r["return"] for r in rows])
        dec = np.array([r["decisions"] for r in rows])
        ends: dict[str, int] = {}
        for r in rows:
            ends[r["end"]] = ends.get(r["end"], 0) + 1
        print(f"{Path(spec).stem:28s} {ret.mean():9.1f} {ret.sum() / dec.sum():8.3f} "
              f"{dec.mean():7.0f} {np.mean([r['depth_share'] for r in rows]):6.2f} "
              f"{np.mean([r['distance_m'] for r in rows]):7.1f}  {ends}")  # fmt: skip
        out["rules"][spec] = rows
        if args.json:  # after each rule, so a run cut short keeps what it flew
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(out, indent=1) + "\n")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
