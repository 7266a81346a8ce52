"""Train the stand-in depth network (a stand-in for Depth Anything V2) and measure it.

Loss: L1 on log depth, with the rows at flight altitude (what DEGAGE reads) weighted
``band_weight`` times and the pixels that stand off the ground plane (:func:`off_ground`:
obstacles, verges, the cliff) ``obstacle_weight`` times: without it the few obstacle
pixels lose to the many road and sky ones and the network learns the empty road. Those
within ``near_m`` weigh ``near_weight`` times more again (what CAA acts on), and
``grad_weight`` adds an L1 term on the log depth's horizontal and vertical differences,
so an edge the target has is paid for where it is, not smoothed over.
Augmentation: horizontal flip (image and depth) and a ±15 %
brightness / contrast jitter. Adam with a cosine-decayed learning rate. Held-out metrics
(:func:`depth_metrics`) at the camera's 200×200 on worlds never trained on.

Reproduce the shipped weights (≈ 14 min on 2 CPU cores; edge/weights/README.md)::

    .venv/bin/python -m codrone.training.train_depth --epochs 5 --frames-per-world 60 \\
        --test-frames-per-world 30 --out out/depth/standin_depth.pt

and the broad-corpus stand-in (``--corpus broad``: codrone.training.depth_corpus)::

    .venv/bin/python -m codrone.training.train_depth --corpus broad --corpus-worlds 100 \\
        --frames-per-world 50 --epochs 3 --cache out/depth_broad/corpus.npz \\
        --out out/depth_broad/standin_depth.pt

its successor (the corpus's variety 2, 160 px input, five levels, off-ground pixels
weighted 5×; edge/weights/README.md has the whole commands, this and the next)::

    .venv/bin/python -m codrone.training.train_depth --corpus broad2 --corpus-worlds 200 \\
        --frames-per-world 50 --input-size 160 --widths 16,32,48,64,96 \\
        --obstacle-weight 5 --epochs 3 --cache out/depth_broad2/corpus.npz \\
        --out out/depth_broad2/standin_depth.pt

and the third (variety 3, fine-tuned from the second with the near and edge terms)::

    .venv/bin/python -m codrone.training.train_depth --corpus broad3 --corpus-offset 200 \
        --corpus-worlds 160 --frames-per-world 50 --init edge/weights/standin_depth_broad2.pt \
        --obstacle-weight 5 --near-weight 2 --grad-weight 0.5 --lr 1e-3 --epochs 3 \
        --cache out/depth_broad3/corpus.npz --out out/depth_broad3/standin_depth.pt
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from codrone.training.depth_corpus import CORPUS_SEEDS, CorpusConfig, record_corpus
from codrone.training.depth_dataset import (
    TEST_SEEDS,
    TRAIN_SEEDS,
    DepthDatasetConfig,
    record_worlds,
)
from edge.depth.standin import (
    DESCRIPTION,
    INPUT_SIZE,
    StandinDepthBackend,
    StandinDepthNet,
    load_standin,
    save_standin,
)
from navcore.degage import DegageParams, degage

CORPORA = {"broad": CorpusConfig, "broad2": CorpusConfig.dense, "broad3": CorpusConfig.broad3,
           "broad4": CorpusConfig.broad4, "broad5": CorpusConfig.broad5}
METRIC_CAP_M = 50.0  # pixels farther than this (sky, horizon) are left out of the metrics


def _band_weights(size: int, band_weight: float) -> torch.Tensor:
    w = torch.ones(size, 1)
    half = max(1, round(12 * size / 200))  # a little wider than DEGAGE's ±8 of 200
    w[size // 2 - half : size // 2 + half + 1] = band_weight
    return w / w.mean()


def off_ground(depth: torch.Tensor, min_altitude_m: float = 1.6) -> torch.Tensor:
    """Pixels of (N, H, W) z-depth (m, a zero-pitch 90° camera) nearer than the flat
    ground could be: above the horizon anything within ``METRIC_CAP_M``; below it, nearer
    than 0.8× the ground's depth for the lowest altitude flown (so no ground pixel counts
    at any altitude of the corpus). Geometry only: no kind or label is used."""
    h, w = depth.shape[-2:]
    f = w / 2.0  # focal length in px for the 90° horizontal field of view
    dy = torch.arange(h, dtype=torch.float32) + 0.5 - h / 2.0
    ground = torch.where(dy > 0, min_altitude_m * f / dy.clamp(min=1e-3), torch.inf)
    limit = torch.minimum(0.8 * ground, torch.tensor(METRIC_CAP_M))
    return depth < limit[:, None]


def train(
    data: dict[str, np.ndarray],
    epochs: int = 5,
    batch_size: int = 32,
    lr: float = 2e-3,
    band_weight: float = 3.0,
    obstacle_weight: float = 1.0,
    widths: tuple[int, ...] = (16, 32, 48, 64),
    seed: int = 0,
    progress: bool = True,
    near_weight: float = 1.0,
    near_m: float = 12.0,
    grad_weight: float = 0.0,
    init: StandinDepthNet | None = None,
) -> tuple[StandinDepthNet, dict[str, list[float]]]:
    """Fit a StandinDepthNet on ``data`` (rgb (N,S,S,3) uint8, depth (N,S/2,S/2) m; S the
    network's input size), from ``init``'s weights when given. ``obstacle_weight``,
    ``near_weight`` 1 and ``grad_weight`` 0 are the first stand-ins' plain loss."""
    size = int(data["rgb"].shape[1])
    if data["depth"].shape[1:] != (size // 2, size // 2):
        raise ValueError(f"depth {data['depth'].shape[1:]} is not half the rgb's {size} px")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    model = StandinDepthNet(widths, size)
    if init is not None:
        if (init.widths, init.input_size) != (tuple(widths), size):
            raise ValueError(f"init is {init.widths} at {init.input_size} px, "
                             f"not {tuple(widths)} at {size} px")  # fmt: skip
        model.load_state_dict(init.state_dict())
    model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    n = len(data["rgb"])
    steps = epochs * math.ceil(n / batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    rgb = torch.from_numpy(data["rgb"])
    target = torch.from_numpy(np.log(np.clip(data["depth"].astype(np.float32), 0.3, 100.0)))
    weights = _band_weights(size // 2, band_weight)
    history: dict[str, list[float]] = {"step_loss": [], "epoch_loss": []}
    bar = tqdm(total=steps, desc="stand-in depth", unit="batch", disable=not progress)
    for _epoch in range(epochs):
        model.train()
        order = torch.randperm(n, generator=gen)
        total = 0.0
        for i in range(0, n, batch_size):
            idx = order[i : i + batch_size]
            x = rgb[idx].permute(0, 3, 1, 2).float().div_(255.0)
            y = target[idx]
            flip = torch.rand(len(idx), generator=gen) < 0.5
            x = torch.where(flip[:, None, None, None], x.flip(3), x)
            y = torch.where(flip[:, None, None], y.flip(2), y)
            gain = 1.0 + 0.3 * (torch.rand(len(idx), 1, 1, 1, generator=gen) - 0.5)
            bias = 0.15 * (torch.rand(len(idx), 1, 1, 1, generator=gen) - 0.5)
            x = (x * gain + bias).clamp_(0.0, 1.0).contiguous(memory_format=torch.channels_last)
            loss = _loss(model(x)[:, 0], y, weights, obstacle_weight, near_weight, near_m,
                         grad_weight)  # fmt: skip
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            history["step_loss"].append(float(loss.detach()))
            total += float(loss.detach()) * len(idx)
            bar.update()
            bar.set_postfix(loss=f"{history['step_loss'][-1]:.3f}")
        history["epoch_loss"].append(total / n)
    bar.close()
    model.eval()
    return model, history


def _loss(pred: torch.Tensor, y: torch.Tensor, weights: torch.Tensor, obstacle_weight: float,
          near_weight: float, near_m: float, grad_weight: float) -> torch.Tensor:  # fmt: skip
    """Weighted L1 on ln depth, plus ``grad_weight`` × L1 on its neighbour differences."""
    depth = y.exp()
    lifted = off_ground(depth)
    pix = weights * (1.0 + (obstacle_weight - 1.0) * lifted)
    if near_weight != 1.0:
        pix = pix * (1.0 + (near_weight - 1.0) * (lifted & (depth <= near_m)))
    loss = ((pred - y).abs() * pix).sum() / pix.sum()
    if grad_weight > 0.0:
        err = pred - y  # differences of the error: zero where the edges agree
        loss = loss + grad_weight * ((err[:, :, 1:] - err[:, :, :-1]).abs().mean()
                                     + (err[:, 1:] - err[:, :-1]).abs().mean())  # fmt: skip
    return loss


def depth_metrics(
    pred: np.ndarray, true: np.ndarray, cap_m: float = METRIC_CAP_M
) -> dict[str, float]:
    """AbsRel = mean |d̂ - d| / d and δ<1.25 = share of max(d̂/d, d/d̂) < 1.25, over
    pixels with true depth ≤ ``cap_m``; also over the flight-altitude band alone."""
    out: dict[str, float] = {}
    band = np.zeros(true.shape[1:], bool)
    rows = slice(true.shape[1] // 2 - 8, true.shape[1] // 2 + 9)
    band[rows] = True
    for name, region in (("", np.ones_like(band)), ("band_", band)):
        mask = (true <= cap_m) & region[None]
        p, t = pred[mask].astype(np.float64), true[mask].astype(np.float64)
        out[f"{name}abs_rel"] = float(np.mean(np.abs(p - t) / t))
        out[f"{name}delta_1_25"] = float(np.mean(np.maximum(p / t, t / p) < 1.25))
    return out


def occupancy_agreement(pred: np.ndarray, true: np.ndarray) -> float:
    """Share of columns where DEGAGE on the estimate puts the column in the same class
    (drivable / low risk / high risk) as DEGAGE on the true depth (first-frame grids)."""
    prm = DegageParams()

    def classes(depth: np.ndarray) -> np.ndarray:
        o, _ = degage(depth, None, prm)
        return np.digitize(o, [1e-6, prm.high_level + 1e-6])

    return float(
        np.mean([np.mean(classes(p) == classes(t)) for p, t in zip(pred, true, strict=True)])
    )


def evaluate(backend: StandinDepthBackend, test: dict[str, np.ndarray]) -> dict[str, Any]:
    """Held-out metrics and CPU latency (batch 1 and batch 8, this process's threads)."""
    pred = np.stack([dm.values for dm in backend.estimate(list(test["rgb"]))])
    true = test["depth"].astype(np.float32)
    result: dict[str, Any] = {"model": DESCRIPTION, **depth_metrics(pred, true)}
    result["occupancy_class_agreement"] = occupancy_agreement(pred, true)
    frames = list(test["rgb"][:8])
    for batch in (1, 8):
        backend.estimate(frames[:batch])  # warm-up
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            backend.estimate(frames[:batch])
            times.append((time.perf_counter() - t0) * 1e3)
        result[f"latency_ms_batch{batch}_median"] = float(np.median(times))
    result["test_frames"] = len(true)
    result["torch_threads"] = torch.get_num_threads()
    return result


def plot_history(history: dict[str, list[float]], path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(history["step_loss"], lw=0.6, alpha=0.6, label="batch")
    per_epoch = len(history["step_loss"]) / max(1, len(history["epoch_loss"]))
    xs = [(i + 1) * per_epoch for i in range(len(history["epoch_loss"]))]
    ax.plot(xs, history["epoch_loss"], "o-", label="epoch mean")
    ax.set(xlabel="batch", ylabel="weighted L1 on ln depth", yscale="log",
           title="stand-in depth network (stand-in for Depth Anything V2)")  # fmt: skip
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def parse_also(text: str) -> tuple[str, list[int]]:
    """``NAME:OFFSET:WORLDS`` -> (a corpus of :data:`CORPORA`, its world seeds)."""
    try:
        name, offset, worlds = text.split(":")
        first, count = int(offset), int(worlds)
    except ValueError:
        raise SystemExit(f"--also {text!r}: expected NAME:OFFSET:WORLDS, e.g. "
                         "broad3:200:160") from None  # fmt: skip
    if name not in CORPORA:
        raise SystemExit(f"--also {text!r}: unknown corpus {name!r} "
                         f"(one of {', '.join(CORPORA)})")  # fmt: skip
    seeds = list(CORPUS_SEEDS[first : first + count])
    if first < 0 or count < 1 or len(seeds) < count:
        raise SystemExit(f"--also {text!r}: worlds {first}..{first + count - 1} are not in the "
                         f"corpus's {len(CORPUS_SEEDS)}")  # fmt: skip
    return name, seeds


def _training_frames(
    args: argparse.Namespace, progress: bool
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    if args.corpus in CORPORA:
        first = args.corpus_offset
        seeds = list(CORPUS_SEEDS[first : first + args.corpus_worlds])
        if len(seeds) < args.corpus_worlds:
            raise SystemExit(f"--corpus-offset {first} + --corpus-worlds {args.corpus_worlds} "
                             f"is past the corpus's {len(CORPUS_SEEDS)} worlds")  # fmt: skip
        meta: dict[str, Any] = {"corpus": args.corpus, "train_seeds": seeds}
    else:
        seeds = list(TRAIN_SEEDS[: args.train_worlds])
        meta = {"corpus": "levels", "train_seeds": seeds}
    parts = [parse_also(a) for a in args.also]
    if parts:
        meta["also"] = [{"corpus": name, "train_seeds": s} for name, s in parts]
    cache = Path(args.cache) if args.cache else None
    size = args.input_size
    if cache is not None and cache.is_file():
        with np.load(cache) as z:
            data = {"rgb": z["rgb"], "depth": z["depth"]}
        if data["rgb"].shape[1:3] != (size, size):
            raise SystemExit(f"--cache {cache}: frames are {data['rgb'].shape[1]} px, "
                             f"--input-size is {size}")  # fmt: skip
        return data, meta
    if args.corpus in CORPORA:
        make = CORPORA[args.corpus]
        cfg_b = make(frames_per_world=args.frames_per_world, rgb_size=size, depth_size=size // 2)
        data = record_corpus(seeds, cfg_b, progress)
    else:
        cfg = DepthDatasetConfig(frames_per_world=args.frames_per_world, rgb_size=size,
                                 depth_size=size // 2)  # fmt: skip
        data = record_worlds(seeds, cfg, progress)
    for name, part_seeds in parts:  # each world's frames are seeded by the world alone
        cfg_p = CORPORA[name](frames_per_world=args.frames_per_world, rgb_size=size,
                              depth_size=size // 2)  # fmt: skip
        more = record_corpus(part_seeds, cfg_p, progress)
        data = {k: np.concatenate([data[k], more[k]]) for k in ("rgb", "depth")}
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, rgb=data["rgb"], depth=data["depth"])
    return data, meta


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--frames-per-world", type=int, default=60)
    ap.add_argument("--train-worlds", type=int, default=len(TRAIN_SEEDS))
    ap.add_argument("--test-worlds", type=int, default=len(TEST_SEEDS))
    ap.add_argument("--test-frames-per-world", type=int, default=30)
    ap.add_argument("--corpus", choices=("levels", *CORPORA), default="levels",
                    help="levels: the level worlds' frames (the first stand-in); broad: the "
                    "domain-randomised corpus of codrone.training.depth_corpus; broad2: its "
                    "variety 2, denser (CorpusConfig.dense); broad3: variety 3 "
                    "(CorpusConfig.broad3); broad4: variety 4 (CorpusConfig.broad4); broad5: "
                    "variety 5 (CorpusConfig.broad5)")  # fmt: skip
    ap.add_argument("--corpus-worlds", type=int, default=100, help="broad corpus: worlds")
    ap.add_argument("--corpus-offset", type=int, default=0,
                    help="broad corpus: skip this many of its worlds first")
    ap.add_argument("--also", action="append", default=[], metavar="NAME:OFFSET:WORLDS",
                    help="add another broad corpus's worlds to the training frames, after "
                    "--corpus's (repeatable), e.g. broad3:200:160")  # fmt: skip
    ap.add_argument("--init", default=None,
                    help="start from this stand-in's .pt (its widths and input size)")
    ap.add_argument("--lr", type=float, default=2e-3, help="peak learning rate")
    ap.add_argument("--near-weight", type=float, default=1.0,
                    help="extra loss weight of off-ground pixels within --near-m")
    ap.add_argument("--near-m", type=float, default=12.0)
    ap.add_argument("--grad-weight", type=float, default=0.0,
                    help="weight of the L1 term on log-depth differences (0: none)")
    ap.add_argument("--cache", default=None, help="training frames .npz (reused when present)")
    ap.add_argument("--input-size", type=int, default=INPUT_SIZE,
                    help="network input (px, square; the output is half of it)")
    ap.add_argument("--widths", default="16,32,48,64",
                    help="channels per U-Net level, comma-separated")
    ap.add_argument("--obstacle-weight", type=float, default=1.0,
                    help="loss weight of off-ground pixels (1: the plain loss)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default="out/depth/standin_depth.pt")
    ap.add_argument("--metrics", default=None, help="metrics JSON (default: beside --out)")
    ap.add_argument("--plot", default=None, help="loss plot PNG (default: beside --out)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    init = None
    if args.init:  # its architecture wins; say so if the flags asked for another
        init, _ = load_standin(args.init)
        args.widths = ",".join(str(w) for w in init.widths)
        args.input_size = init.input_size
    try:
        widths = tuple(int(w) for w in args.widths.split(","))
        StandinDepthNet(widths, args.input_size)
    except ValueError as exc:
        raise SystemExit(f"--widths / --input-size: {exc}") from exc
    if min(widths) < 1 or args.obstacle_weight <= 0 or args.epochs < 1:
        raise SystemExit("--widths must be positive, --obstacle-weight > 0, --epochs >= 1")
    if args.near_weight <= 0 or args.near_m <= 0 or args.grad_weight < 0 or args.lr <= 0:
        raise SystemExit("need --near-weight > 0, --near-m > 0, --grad-weight >= 0, --lr > 0")
    if args.corpus_offset < 0 or args.corpus_worlds < 1:
        raise SystemExit("need --corpus-offset >= 0 and --corpus-worlds >= 1")
    torch.set_num_threads(args.threads)
    progress = not args.no_progress
    t0 = time.time()
    data, train_meta = _training_frames(args, progress)
    test = record_worlds(TEST_SEEDS[: args.test_worlds],
                         DepthDatasetConfig(frames_per_world=args.test_frames_per_world,
                                            rgb_size=0, depth_size=0), progress)  # fmt: skip
    t_data = time.time() - t0
    model, history = train(data, epochs=args.epochs, lr=args.lr,
                           obstacle_weight=args.obstacle_weight, widths=widths,
                           progress=progress, near_weight=args.near_weight, near_m=args.near_m,
                           grad_weight=args.grad_weight, init=init)  # fmt: skip
    out = Path(args.out)
    meta = {"description": DESCRIPTION, **train_meta,
            "test_seeds": list(TEST_SEEDS[: args.test_worlds]), "train_frames": len(data["rgb"]),
            "epochs": args.epochs, "input_size": args.input_size, "widths": list(widths),
            "obstacle_weight": args.obstacle_weight, "near_weight": args.near_weight,
            "near_m": args.near_m, "grad_weight": args.grad_weight, "lr": args.lr,
            "init": args.init,
            "final_epoch_loss": history["epoch_loss"][-1]}  # fmt: skip
    save_standin(model, out, meta)
    result = evaluate(StandinDepthBackend(out), test)
    result.update(meta, data_s=round(t_data, 1), total_s=round(time.time() - t0, 1),
                  weights_bytes=out.stat().st_size)  # fmt: skip
    metrics_path = Path(args.metrics) if args.metrics else out.with_name(out.stem + "_metrics.json")
    metrics_path.write_text(json.dumps(result, indent=2) + "\n")
    plot_history(history, Path(args.plot) if args.plot else out.with_name(out.stem + "_loss.png"))
    print(json.dumps({k: v for k, v in result.items() if not k.endswith("seeds")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
