"""``codrone train scheduler``: A2C (stable-baselines3) on :class:`~codrone.scheduler.env.
SchedulerEnv`, vectorised over processes, then the actor exported to a tiny ``.npz`` that
:class:`navcore.scheduler.MlpScheduler` runs with numpy alone.

The network: SB3's ``MlpPolicy`` with separate actor and critic, each n → 64 → 64 (tanh),
n = 4 for the paper's state (``--state paper``: ``a2c-paper``) or 8 for the extended one
(``--state extended``: ``a2c``, :data:`navcore.scheduler.STATE_SIZES`; 60 wide, to stay
under 10⁴ FLOPs);
the actor's head has one logit per action (8 for CoDrone, 4 for AdaDrone), about 10⁴
FLOPs per decision (:func:`navcore.scheduler.mlp_flops`, Table II's figure).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from navcore.scheduler import HOLD_GROUPS, STATE_SIZES, held_indices, load_mlp, mlp_flops, save_mlp

DEFAULT_TRACES = ("bw1", "bw2", "bw3", "bw4")
# codrone.scheduler.env.REWARDS, spelled out: importing the environment would pull the
# simulator into every command line (tests/test_train_scheduler.py keeps the two equal).
REWARDS = ("qon", "qon+safety", "qon-rate", "safe-rate", "progress-rate")


def _expand(traces: tuple[str, ...]) -> list[str]:
    from codrone.scheduler.traces import expand_trace_names

    return expand_trace_names(list(traces))

NET_ARCH = [64, 64]
# 8 inputs at 64 wide would be 10 368 FLOPs, over Table II's 1 × 10⁴: 60 wide is 9 240.
NET_ARCHS = {"paper": NET_ARCH, "extended": [60, 60]}


def _make_env(rank: int, seed: int, kwargs: dict[str, Any]):
    def thunk():
        from codrone.sim.threads import single_threaded

        single_threaded()
        from codrone.scheduler.env import SchedulerEnv

        env = SchedulerEnv(**kwargs)
        env.reset(seed=seed + 1000 * rank)
        return env

    return thunk


def _novelty_stats(state: str, family: str) -> str | None:
    """The novelty statistics the extended state was scored with: file and content hash
    (a policy trained on one score reads another's differently)."""
    if state != "extended":
        return None
    import hashlib

    from navcore.novelty import default_stats

    path = default_stats("rgb" if family == "adadrone" else "gray")
    return f"{path.name} sha256:{hashlib.sha256(path.read_bytes()).hexdigest()[:12]}"


def export_actor(model, path: str | Path, meta: dict[str, Any]) -> Path:
    """The actor's Linear layers (SB3 stores out × in; the npz stores in × out)."""
    import torch.nn as nn

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)]
    layers.append(model.policy.action_net)
    arrays = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
              for m in layers]  # fmt: skip
    meta = {**meta, "flops": mlp_flops([w.shape for w, _ in arrays])}
    return save_mlp(path, arrays, meta)


def export_agreement(model, path: str | Path, n: int = 512) -> float:
    """Share of random states on which the numpy actor picks SB3's deterministic action."""
    from navcore.scheduler import MlpScheduler

    mlp = MlpScheduler(path)
    xs = np.random.default_rng(0).uniform(-1, 1, (n, mlp.inputs)).astype(np.float32)
    xs[:, list(mlp.held)] = 0.0  # as the environment fed them in training
    sb3, _ = model.predict(xs, deterministic=True)
    ours = np.array([int(np.argmax(mlp.logits(x))) for x in xs])
    return float(np.mean(ours == np.asarray(sb3)))


def train_scheduler(
    family: str = "codrone",
    steps: int = 10_000,
    envs: int = 2,
    seed: int = 0,
    reward: str = "qon-rate",
    episode_s: float = 60.0,
    out: str | Path = "out/scheduler/scheduler_a2c.npz",
    plot: str | Path | None = None,
    progress: bool = True,
    vec: str = "subproc",
    state: str = "paper",
    difficulties: tuple[str, ...] = ("medium",),
    speeds: tuple[float, ...] = (2.0,),
    nav_runtime: str = "torch",
    depth_model: str = "standin",
    caa: str = "paper",
    traces: tuple[str, ...] = DEFAULT_TRACES,
    held: tuple[str, ...] = (),
    collision_penalty: float = 50.0,
) -> dict[str, Any]:
    """Train, export, plot; returns a summary (also written beside ``out`` as JSON).
    ``nav_runtime``: what NavNet runs on in the training flights (onnx: the shipped
    export the evaluator flies, ~4-7x cheaper a decision; codrone.sim.navnet_runtime);
    ``depth_model``: the depth network of depth-assisted decisions (edge.depth.registry);
    ``caa``: the CAA of the training flights (paper or steer); ``traces``: the links,
    one drawn per episode (``hsdpa-train``: the shared traces held for training,
    codrone.scheduler.traces.hsdpa_split); ``held``: inputs an ablation trains (and its
    actor flies) without, held at 0 (navcore.scheduler.HOLD_GROUPS); ``collision_penalty``:
    what a collision (or a deviation) costs, in rewards of one decision."""
    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    kwargs = {"family": family, "reward": reward, "episode_s": episode_s, "state": state,
              "difficulty": tuple(difficulties), "speed_m_s": tuple(speeds),
              "nav_runtime": nav_runtime, "depth_model": depth_model, "caa": caa,
              "traces": tuple(_expand(traces)), "held": tuple(held),
              "collision_penalty": float(collision_penalty)}  # fmt: skip
    thunks = [_make_env(i, seed, kwargs) for i in range(envs)]
    venv = (SubprocVecEnv(thunks, start_method="forkserver") if vec == "subproc"
            else DummyVecEnv(thunks))  # fmt: skip
    venv = VecMonitor(venv)
    venv.seed(seed)
    model = A2C("MlpPolicy", venv, seed=seed, ent_coef=0.01, verbose=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": NET_ARCHS[state],
                                            "vf": NET_ARCHS[state]}})  # fmt: skip
    curve: list[dict[str, float]] = []

    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep:
                    curve.append({"step": int(self.num_timesteps), "return": float(ep["r"]),
                                  "length": int(ep["l"]),
                                  "distance_m": float(info.get("distance_m", np.nan)),
                                  "end": str(info.get("end_reason", ""))})  # fmt: skip
            return True

    t0 = time.time()
    model.learn(total_timesteps=steps, callback=Curve(), progress_bar=progress)
    wall = time.time() - t0
    venv.close()
    name = "adadrone" if family == "adadrone" else "a2c" if state == "extended" else "a2c-paper"
    command = (f"codrone train scheduler --family {family} --steps {steps} --envs {envs} "
               f"--seed {seed} --reward {reward} --episode-s {episode_s:g} --state {state} "
               f"--difficulty {' '.join(difficulties)} "
               f"--speed {' '.join(f'{v:g}' for v in speeds)}"
               + (f" --nav-runtime {nav_runtime}" if nav_runtime != "torch" else "")
               + (f" --depth-model {depth_model}" if depth_model != "standin" else "")
               + (f" --caa {caa}" if caa != "paper" else "")
               + (f" --trace {' '.join(traces)}" if tuple(traces) != DEFAULT_TRACES
                  else "")
               + (f" --hold {' '.join(held)}" if held else "")
               + (f" --collision-penalty {collision_penalty:g}" if collision_penalty != 50
                  else ""))  # fmt: skip
    meta = {"name": name, "action_set": family, "state": state, "reward": reward, "steps": steps,
            "difficulties": list(difficulties), "speeds": list(speeds),
            "nav_runtime": nav_runtime, "depth_model": depth_model, "caa": caa,
            "traces": list(traces), "seed": seed, "held": list(held),
            "collision_penalty": float(collision_penalty),
            "episode_s": episode_s, "novelty_stats": _novelty_stats(state, family),
            "command": command}  # fmt: skip
    path = export_actor(model, out, meta)
    summary = {**meta, "weights": str(path), "wall_s": wall, "episodes": len(curve),
               "export_agreement": export_agreement(model, path),
               "steps_per_s": steps / wall, "curve": curve}  # fmt: skip
    Path(path).with_suffix(".json").write_text(json.dumps(summary, indent=1) + "\n")
    if plot is None:
        plot = Path(path).with_suffix(".png")
    plot_curve(curve, plot, f"A2C {name}, reward {reward}")
    return summary


def return_per_decision(curve: list[dict[str, float]]) -> tuple[float, float]:
    """Mean episode return per decision over the first and the last fifth of the episodes
    (how far the learning curve rose; NaN for a curve of fewer than 5 episodes)."""
    k = len(curve) // 5
    if k == 0:
        return float("nan"), float("nan")
    per = [c["return"] / max(c["length"], 1) for c in curve]
    return float(np.mean(per[:k])), float(np.mean(per[-k:]))


def plot_curve(curve: list[dict[str, float]], png: str | Path, title: str) -> Path:
    """Episode return (per decision, so episodes of any length compare) and distance
    against training steps, with a running mean over 10 episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    if curve:
        x = np.array([c["step"] for c in curve])
        per = np.array([c["return"] / max(c["length"], 1) for c in curve])
        dist = np.array([c["distance_m"] for c in curve])
        for ax, y, label in ((axes[0], per, "return per decision"), (axes[1], dist, "distance, m")):
            ax.plot(x, y, ".", alpha=0.4)
            k = min(10, len(y))
            ax.plot(x[k - 1:], np.convolve(y, np.ones(k) / k, "valid"), "-")  # fmt: skip
            ax.set_xlabel("training steps (decisions)")
            ax.set_ylabel(label)
    fig.suptitle(title)
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return Path(png)


def extend_actor(paper: str | Path, out: str | Path) -> Path:
    """An extended-state actor that decides exactly as the paper-state actor ``paper``
    does: its first layer gets zero weights on the four extended inputs. The ``a2c``
    weights are this until an extended actor trained on them flies farther."""
    layers, meta = load_mlp(Path(paper))
    if meta.get("state", "paper") != "paper":
        raise ValueError(f"{paper}: not a paper-state actor")
    w0, b0 = layers[0]
    extra = np.zeros((STATE_SIZES["extended"] - w0.shape[0], w0.shape[1]), np.float32)
    layers[0] = (np.vstack([w0, extra]), b0)
    meta = {**meta, "name": "a2c", "state": "extended", "extended_from": Path(paper).name,
            "command": f"extend_actor({Path(paper).name!r}): zero weights on the extended "
                       "inputs (decides as the paper-state actor)",
            "flops": mlp_flops([w.shape for w, _ in layers])}  # fmt: skip
    meta.pop("format", None)
    meta.pop("activation", None)
    return save_mlp(out, layers, meta)


def add_train_scheduler_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--family", choices=("codrone", "adadrone"), default="codrone",
                   help="codrone: <l, o, c>, gray NavNet; adadrone: <l, c>, RGB")  # fmt: skip
    p.add_argument("--steps", type=int, default=10_000, help="decisions to train on")
    p.add_argument("--envs", type=int, default=2, help="environment processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reward", choices=REWARDS,
                   default="qon-rate",
                   help="safe-rate: qon-rate on the CAA's commanded direction at a "
                        "speed-scaled clearance, times speed; progress-rate: speed along "
                        "the road over V_max (docs/scheduler.md)")  # fmt: skip
    p.add_argument("--episode-s", type=float, default=60.0, help="flight length, sim s")
    p.add_argument("--difficulty", nargs="+", default=["medium"],
                   help="world kinds (levels or mixes), one drawn per episode")
    p.add_argument("--speed", nargs="+", type=float, default=[2.0],
                   help="V_max values, m/s, one drawn per episode")  # fmt: skip
    p.add_argument("--state", choices=sorted(STATE_SIZES), default="paper",
                   help="paper: <θ, p, ap, w> (a2c-paper); extended: + novelty, depth risk "
                        "and age, speed (a2c)")  # fmt: skip
    p.add_argument("--nav-runtime", choices=("torch", "onnx"), default="torch",
                   help="what NavNet runs on in the training flights (onnx: the export the "
                        "evaluator flies, several times cheaper)")  # fmt: skip
    p.add_argument("--depth-model", default="standin",
                   help="depth network of depth-assisted decisions: standin, standin:FILE, "
                        "or gt (the simulator's true depth: the oracle)")
    p.add_argument("--caa", choices=("paper", "steer"), default="paper",
                   help="the CAA of the training flights (the one the actor will fly with)")
    p.add_argument("--trace", nargs="+", default=list(DEFAULT_TRACES),
                   help="links, one drawn per episode: bw1..bw4, hsdpa:NAME, a file, or "
                        "hsdpa-train (the shared HSDPA traces held for training)")  # fmt: skip
    p.add_argument("--hold", nargs="+", default=[], choices=sorted(HOLD_GROUPS),
                   help="an ablation: extended-state inputs trained and flown without "
                        "(held at 0); depth = the depth reply's risk and age")  # fmt: skip
    p.add_argument("--collision-penalty", type=float, default=50.0,
                   help="what a collision costs, in rewards of one decision (not for qon)")
    p.add_argument("--out", default=None, help="weights (.npz; default out/scheduler/)")
    p.add_argument("--plot", default=None, help="learning-curve PNG (default beside --out)")


def run_train_scheduler_cli(args: argparse.Namespace) -> int:
    from sitl_bridge.world import WORLD_DIFFICULTIES  # here: the parser imports no simulator

    bad = sorted(set(args.difficulty) - set(WORLD_DIFFICULTIES))
    if bad:
        raise SystemExit(f"--difficulty must be among {WORLD_DIFFICULTIES}, got {bad}")
    try:
        held_indices(args.hold, STATE_SIZES[args.state])
    except ValueError as exc:
        raise SystemExit(f"--hold: {exc}") from None
    if not math.isfinite(args.collision_penalty) or args.collision_penalty < 0:
        raise SystemExit(f"--collision-penalty must be a finite cost >= 0, "
                         f"got {args.collision_penalty}")  # fmt: skip
    out = args.out or f"out/scheduler/scheduler_{args.family}_{args.reward}_s{args.seed}.npz"
    s = train_scheduler(args.family, args.steps, args.envs, args.seed, args.reward,
                        args.episode_s, out, args.plot, state=args.state,
                        difficulties=tuple(args.difficulty), speeds=tuple(args.speed),
                        nav_runtime=args.nav_runtime, depth_model=args.depth_model,
                        caa=args.caa, traces=tuple(args.trace),
                        held=tuple(args.hold),
                        collision_penalty=args.collision_penalty)  # fmt: skip
    ends: dict[str, int] = {}
    for c in s["curve"]:
        ends[c["end"]] = ends.get(c["end"], 0) + 1
    first, last = return_per_decision(s["curve"])
    print(f"trained {s['steps']} steps in {s['wall_s']:.0f} s ({s['steps_per_s']:.1f}/s), "
          f"{s['episodes']} episodes {ends}, return per decision {first:.3f} → {last:.3f} "
          f"(first / last fifth); weights {s['weights']}")  # fmt: skip
    return 0
