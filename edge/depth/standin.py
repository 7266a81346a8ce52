"""The offline default depth model: a small monocular network trained here on simulator
RGB → depth pairs. It is a **stand-in for Depth Anything V2**: no foundation-model weights
can be downloaded in this environment, so every report of its numbers says so.

``StandinDepthNet``: a U-Net (stride-2 3×3 convolutions, bilinear upsampling with skip
connections); the default is four levels of 16-32-48-64 channels, ≈ 0.19 M parameters.
Input (N, 3, S, S) RGB in [0, 1], S = ``input_size`` (96 by default; the weights file
records it); output (N, 1, S/2, S/2) log metric depth (ln m), resized by the backend to
each frame's size. Metric (not relative) depth is possible because the simulator's camera and
altitude are fixed, which is exactly why it is only a stand-in.

Loading is strict (:func:`load_standin`): a missing or mismatched file raises
:class:`DepthBackendError` naming the file — never a silently random network.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from edge.depth.base import DepthBackendError, check_images
from navcore.degage import DepthMap

INPUT_SIZE = 96  # px, square network input of the default (and of every version-1 file)
OUTPUT_SIZE = 48  # px, square network output of the default: half the input
WEIGHTS_FORMAT = "codrone-standin-depth"
WEIGHTS_VERSION = 2  # 2 adds ``input_size``; a version-1 file is a 96 px network
READABLE_VERSIONS = (1, 2)
DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "standin_depth.pt"
LOG_DEPTH_RANGE = (-1.2, 4.61)  # ln(0.3 m) .. ln(100 m): the simulator's clip range
DESCRIPTION = "stand-in for Depth Anything V2: small U-Net trained on simulator frames (metric)"


def _conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class StandinDepthNet(nn.Module):
    """``forward(x)``: (N, 3, S, S) in [0, 1] → (N, 1, S/2, S/2) log depth (ln m), with
    S = ``input_size`` (a multiple of 2 ** len(widths))."""

    def __init__(
        self, widths: tuple[int, ...] = (16, 32, 48, 64), input_size: int = INPUT_SIZE
    ) -> None:
        super().__init__()
        if input_size % (2 ** len(widths)) or input_size < 2 ** len(widths):
            raise ValueError(f"input_size {input_size} is not a multiple of {2 ** len(widths)}")
        self.widths = tuple(widths)
        self.input_size = int(input_size)
        self.output_size = self.input_size // 2
        chans = (3, *widths)
        self.down = nn.ModuleList(
            nn.Sequential(_conv(chans[i], chans[i + 1], 2), _conv(chans[i + 1], chans[i + 1]))
            for i in range(len(widths))
        )  # S → S/2 → S/4 → S/8 → S/16
        self.up = nn.ModuleList(
            _conv(widths[i + 1] + widths[i], widths[i]) for i in reversed(range(len(widths) - 1))
        )  # S/16 → S/8 → S/4 → S/2
        self.head = nn.Conv2d(widths[0], 1, 1)
        lo, hi = LOG_DEPTH_RANGE
        self.register_buffer("log_range", torch.tensor([lo, hi]), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
        x = skips.pop()
        for block in self.up:
            skip = skips.pop()
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], 1))
        log_range: torch.Tensor = self.log_range  # type: ignore[assignment]  # a buffer
        lo, hi = log_range[0], log_range[1]
        # A bounded head keeps an untrained or off-distribution net inside the sim's range.
        return lo + (hi - lo) * torch.sigmoid(self.head(x))


def to_input(images: Sequence[np.ndarray], size: int = INPUT_SIZE) -> torch.Tensor:
    """RGB uint8 frames of any size → (N, 3, size, size) float tensor in [0, 1]
    (channels-last: faster convolutions on CPU)."""
    batch = [
        img if img.shape[:2] == (size, size)
        else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        for img in images
    ]  # fmt: skip
    x = torch.from_numpy(np.stack(batch)).permute(0, 3, 1, 2)
    return x.float().div_(255.0).contiguous(memory_format=torch.channels_last)


def save_standin(
    model: StandinDepthNet, path: str | Path, meta: dict[str, Any] | None = None
) -> Path:
    """Write ``{format, version, widths, input_size, state_dict (float16), meta}``:
    float16 halves the shipped file; it loads back as float32."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if v.is_floating_point() else v).detach().clone()
             for k, v in model.state_dict().items()}  # fmt: skip
    blob = {"format": WEIGHTS_FORMAT, "version": WEIGHTS_VERSION, "widths": list(model.widths),
            "input_size": model.input_size, "state_dict": state, "meta": meta or {}}  # fmt: skip
    torch.save(blob, path)
    return path


def load_standin(path: str | Path | None = None) -> tuple[StandinDepthNet, dict[str, Any]]:
    """Load weights strictly; the model in eval mode and its metadata. Raises
    DepthBackendError (naming the file) when missing, unreadable or mismatched."""
    path = Path(path) if path else DEFAULT_WEIGHTS
    if not path.is_file():
        raise DepthBackendError(
            f"stand-in depth weights not found: {path} "
            "(train them with `python -m codrone.training.train_depth`, see edge/weights/README.md)"
        )
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a damaged file
        raise DepthBackendError(f"cannot read stand-in depth weights {path}: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != WEIGHTS_FORMAT:
        raise DepthBackendError(f"{path} is not a stand-in depth weights file")
    if blob.get("version") not in READABLE_VERSIONS:
        raise DepthBackendError(f"{path}: weights version {blob.get('version')!r} unsupported")
    try:
        model = StandinDepthNet(tuple(blob["widths"]), int(blob.get("input_size", INPUT_SIZE)))
        model.load_state_dict({k: v.float() if v.is_floating_point() else v
                               for k, v in blob["state_dict"].items()}, strict=True)  # fmt: skip
    except (KeyError, RuntimeError, TypeError, ValueError) as exc:
        raise DepthBackendError(f"{path} does not fit StandinDepthNet: {exc}") from exc
    model.eval()
    # torch's stubs lack Module.to(memory_format=...), which torch documents and supports.
    model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    return model, dict(blob.get("meta") or {})


def export_standin_onnx(model: StandinDepthNet, path: str | Path, opset: int = 17) -> Path:
    """Write ``model`` as ONNX (float32, dynamic batch): ``rgb`` (N, 3, S, S) in [0, 1]
    → ``log_depth`` (N, 1, S/2, S/2), S the model's input size;
    :mod:`edge.depth.standin_onnx` runs it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.float().eval().to(memory_format=torch.contiguous_format)  # type: ignore[call-overload]
    torch.onnx.export(
        model, (torch.zeros(1, 3, model.input_size, model.input_size),), str(path),
        input_names=["rgb"], output_names=["log_depth"],
        dynamic_axes={"rgb": {0: "batch"}, "log_depth": {0: "batch"}},
        opset_version=opset, dynamo=False,
    )  # fmt: skip
    return path


class StandinDepthBackend:
    """The stand-in network as a DepthBackend (metric depth, m)."""

    name = "standin"
    description = DESCRIPTION
    kind = "metric"
    needs_truth = False

    def __init__(self, weights: str | Path | None = None, threads: int | None = None) -> None:
        self.model, self.meta = load_standin(weights)
        corpus = self.meta.get("corpus", "levels")
        name = Path(weights or DEFAULT_WEIGHTS).name
        self.description = f"{DESCRIPTION}, {corpus} corpus ({name})"
        if threads:
            torch.set_num_threads(threads)

    def estimate(
        self, images: Sequence[np.ndarray], truth: Sequence[np.ndarray | None] | None = None
    ) -> list[DepthMap]:
        check_images(images)
        if not images:
            return []
        with torch.inference_mode():
            log_depth = self.model(to_input(images, self.model.input_size))[:, 0].numpy()
        out = []
        for img, ld in zip(images, log_depth, strict=True):
            h, w = img.shape[:2]
            depth = np.exp(cv2.resize(ld, (w, h), interpolation=cv2.INTER_LINEAR))
            out.append(DepthMap(depth.astype(np.float32), "metric"))
        return out
