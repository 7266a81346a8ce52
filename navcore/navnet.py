"""NavNet: the onboard navigation network (paper III-A), DroNet's ResNet-8 family.

One 200×200 frame in — grayscale (CoDrone) or RGB (the AdaDrone baseline, same
architecture) — two heads out: steering ``s ∈ [-1, 1]`` (tanh, s > 0 steers right) and
collision probability ``p ∈ [0, 1]`` (sigmoid; the network returns the logit so that the
loss can use the numerically stable BCE-with-logits).

Layout (DroNet, Loquercio et al. 2018): 5×5/2 conv (32) → 3×3/2 max-pool → three
residual blocks (32, 64, 128 channels; BN-ReLU-conv3×3/2, BN-ReLU-conv3×3, 1×1/2
shortcut) → flatten (128×7×7) → ReLU → dropout → two linear heads. About 0.32 M
parameters; MACs are counted by :func:`count_macs`.

Loading is strict (:func:`load_navnet`): a missing, unreadable or mismatched weights
file raises :class:`NavNetLoadError` naming the file — never a silently random network.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from navcore.decision import NavDecision
from navcore.frame import CameraFrame

INPUT_SIZE = 200  # pixels, square: the paper's (1, 200, 200, 1) input
WEIGHTS_DIR = Path(__file__).with_name("weights")
WEIGHTS_FORMAT = "codrone-navnet"
WEIGHTS_VERSION = 1
COLOURS = {"gray": 1, "rgb": 3}  # colour mode -> input channels


class NavNetLoadError(RuntimeError):
    """A weights file is missing, unreadable, or does not fit the architecture."""


class _ResBlock(nn.Module):
    """DroNet's pre-activation residual block; halves the spatial size."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(c_in)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.shortcut = nn.Conv2d(c_in, c_out, 1, stride=2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv1(torch.relu(self.bn1(x)))
        y = self.conv2(torch.relu(self.bn2(y)))
        out: torch.Tensor = y + self.shortcut(x)
        return out


class NavNet(nn.Module):
    """ResNet-8 with a steering and a collision head.

    ``forward(x)``: x is (N, C, 200, 200) float in [0, 1] (C = 1 gray, 3 RGB); returns
    ``(s, p_logit)``, each (N,): s = tanh(·) ∈ [-1, 1], p = sigmoid(p_logit).
    """

    def __init__(self, in_channels: int = 1, dropout: float = 0.5) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, 32, 5, stride=2, padding=2),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        self.blocks = nn.Sequential(_ResBlock(32, 32), _ResBlock(32, 64), _ResBlock(64, 128))
        self.dropout = nn.Dropout(dropout)
        features = 128 * 7 * 7  # 200 -> 100 -> 50 -> 25 -> 13 -> 7
        self.steer = nn.Linear(features, 1)
        self.collision = nn.Linear(features, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s, logit, _ = self.forward_features(x)
        return s, logit

    def forward_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(s, p_logit, f)``: the heads' outputs and the penultimate features — the
        ReLU'd 128×7×7 map the heads read, averaged over its 7×7 positions, (N, 128)."""
        s, logit, h = self.forward_map(x)
        return s, logit, h.mean(dim=(2, 3))

    def forward_map(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(s, p_logit, h)``: the heads' outputs and the ReLU'd feature map they read,
        (N, 128, 7, 7) — each of the 7×7 positions keeps where in the image it looks
        (what :mod:`navcore.novelty` scores)."""
        conv, pool = self.stem
        # The max-pool runs in channels_last: torch's NCHW max_pool2d kernel is ~25x slower
        # on this CPU (6.4 vs 0.23 ms at batch 1, most of a forward pass). A max is exact,
        # so the result is bit-identical; the convolutions keep the NCHW layout (and so
        # their exact arithmetic).
        h = pool(conv(x).contiguous(memory_format=torch.channels_last)).contiguous()
        fmap = torch.relu(self.blocks(h))
        h = self.dropout(torch.flatten(fmap, 1))  # relu then flatten = flatten then relu
        return torch.tanh(self.steer(h)).squeeze(1), self.collision(h).squeeze(1), fmap


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 luma (OpenCV's BT.601 weights). The dataset
    stores exactly this, so training and flight see the same grayscale."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def preprocess(rgb: np.ndarray, colour: str = "gray") -> np.ndarray:
    """An (H, W, 3) uint8 RGB image -> (C, 200, 200) float32 in [0, 1].

    Grayscale uses OpenCV's BT.601 luma (what a camera's Y channel carries); any other
    size is resized with area averaging (no aliasing when shrinking).
    """
    if colour not in COLOURS:
        raise ValueError(f"colour must be one of {sorted(COLOURS)}, got {colour!r}")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    img = to_gray(rgb) if colour == "gray" else rgb
    if img.shape[:2] != (INPUT_SIZE, INPUT_SIZE):
        img = cv2.resize(img, (INPUT_SIZE, INPUT_SIZE), interpolation=cv2.INTER_AREA)
    x = img.astype(np.float32) * (1.0 / 255.0)
    return x[None] if x.ndim == 2 else np.ascontiguousarray(x.transpose(2, 0, 1))


def to_input(images: np.ndarray) -> torch.Tensor:
    """Stored uint8 frames, (N, H, W) gray or (N, H, W, 3) RGB at 200×200, to the
    network's (N, C, 200, 200) float tensor in [0, 1]."""
    t = torch.from_numpy(np.ascontiguousarray(images))
    t = t.unsqueeze(1) if t.ndim == 3 else t.permute(0, 3, 1, 2)
    return t.float().div_(255.0)


def count_macs(model: nn.Module, input_shape: tuple[int, ...]) -> int:
    """Multiply-accumulates of one forward pass over Conv2d and Linear layers (FLOPs ≈
    2 × MACs). Batch-norm, ReLU, pooling and the residual adds are left out, as is usual
    (they are < 1 % here)."""
    total = 0

    def hook(mod: nn.Module, _inp: Any, out: torch.Tensor) -> None:
        nonlocal total
        if isinstance(mod, nn.Conv2d):
            k = mod.kernel_size[0] * mod.kernel_size[1] * (mod.in_channels // mod.groups)
            total += int(out.numel() // out.shape[0]) * k
        elif isinstance(mod, nn.Linear):
            total += mod.in_features * mod.out_features

    handles = [m.register_forward_hook(hook) for m in model.modules()
               if isinstance(m, nn.Conv2d | nn.Linear)]  # fmt: skip
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(torch.zeros(1, *input_shape))
    finally:
        for h in handles:
            h.remove()
        model.train(was_training)
    return total


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def default_weights(colour: str) -> Path:
    """The shipped weights file for ``colour`` ("gray" or "rgb")."""
    return WEIGHTS_DIR / f"navnet_{colour}.pt"


def default_onnx(colour: str, features: bool = False) -> Path:
    """The shipped ONNX export of :func:`default_weights` (``companion.navnet_onnx``);
    ``features``: the export that also returns the penultimate features."""
    return WEIGHTS_DIR / f"navnet_{colour}{'_features' if features else ''}.onnx"


def save_navnet(model: NavNet, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write ``{format, version, in_channels, state_dict, meta}`` with torch.save."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "in_channels": model.in_channels,
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "meta": meta or {},
    }
    torch.save(blob, path)
    return path


def load_navnet(path: str | Path, in_channels: int | None = None) -> tuple[NavNet, dict[str, Any]]:
    """Load a weights file strictly; return the model in eval mode and its metadata.

    Raises NavNetLoadError (the message names the file) when the file is missing, not a
    torch file, not a NavNet weights file, has another channel count than
    ``in_channels`` (when given), or has a missing, extra or wrongly shaped tensor.
    """
    path = Path(path)
    if not path.is_file():
        raise NavNetLoadError(f"NavNet weights file not found: {path}")
    try:
        # weights_only: a weights file must never be able to run code when loaded.
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a damaged file
        raise NavNetLoadError(f"cannot read NavNet weights {path}: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != WEIGHTS_FORMAT:
        raise NavNetLoadError(f"{path} is not a NavNet weights file (format tag missing)")
    if blob.get("version") != WEIGHTS_VERSION:
        raise NavNetLoadError(f"{path}: weights version {blob.get('version')!r} unsupported")
    channels = blob.get("in_channels")
    if channels not in (1, 3):
        raise NavNetLoadError(f"{path}: in_channels must be 1 or 3, got {channels!r}")
    if in_channels is not None and channels != in_channels:
        raise NavNetLoadError(f"{path} holds a {channels}-channel model, {in_channels} expected")
    model = NavNet(in_channels=channels)
    try:
        model.load_state_dict(blob["state_dict"], strict=True)
    except (KeyError, RuntimeError, TypeError) as exc:
        raise NavNetLoadError(f"{path} does not fit the NavNet architecture: {exc}") from exc
    model.eval()
    return model, dict(blob.get("meta") or {})


class NavNetPolicy:
    """The onboard policy: camera frame -> preprocess -> NavNet -> (s, p).

    ``colour`` "gray" is CoDrone's model (policy name "navnet"), "rgb" the AdaDrone
    baseline ("navnet-rgb"). ``weights`` defaults to the file shipped in
    ``navcore/weights``. Raises NavNetLoadError if the weights cannot be loaded.
    """

    def __init__(self, colour: str = "gray", weights: str | Path | None = None) -> None:
        if colour not in COLOURS:
            raise ValueError(f"colour must be one of {sorted(COLOURS)}, got {colour!r}")
        self.colour = colour
        self.name = "navnet" if colour == "gray" else "navnet-rgb"
        self.weights_path = Path(weights) if weights is not None else default_weights(colour)
        self.model, self.meta = load_navnet(self.weights_path, COLOURS[colour])

    def predict(self, rgb: np.ndarray) -> tuple[float, float]:
        """(s, p) for one (H, W, 3) uint8 RGB image."""
        x = torch.from_numpy(preprocess(rgb, self.colour)).unsqueeze(0)
        with torch.inference_mode():
            s, logit = self.model(x)
        return float(s[0]), float(torch.sigmoid(logit[0]))

    def predict_features(self, rgb: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(s, p, f) for one image: f the (128,) penultimate features (NavNet.forward_features)."""
        x = torch.from_numpy(preprocess(rgb, self.colour)).unsqueeze(0)
        with torch.inference_mode():
            s, logit, f = self.model.forward_features(x)
        return float(s[0]), float(torch.sigmoid(logit[0])), f[0].numpy().astype(np.float32)

    def predict_map(self, rgb: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(s, p, h) for one image: h the (128, 7, 7) feature map (NavNet.forward_map)."""
        x = torch.from_numpy(preprocess(rgb, self.colour)).unsqueeze(0)
        with torch.inference_mode():
            s, logit, h = self.model.forward_map(x)
        return float(s[0]), float(torch.sigmoid(logit[0])), h[0].numpy().astype(np.float32)

    def decide(self, frame: CameraFrame) -> NavDecision:
        s, p = self.predict(frame.rgb)
        return NavDecision(s=s, p=p)
