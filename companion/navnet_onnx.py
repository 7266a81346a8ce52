"""NavNet for Jetson-class deployment: ONNX export and onnxruntime inference.

The exported graph takes ``image`` (N, C, 200, 200) float32 in [0, 1] — the output of
:func:`navcore.navnet.preprocess` — and returns ``s`` (N,) in [-1, 1] and ``p`` (N,)
in [0, 1] (the sigmoid is inside the graph, unlike the training model's logit). The
``--features`` export (``navnet_*_features.onnx``) also returns ``f`` (N, 128), the
penultimate features (:meth:`navcore.navnet.NavNet.forward_features`), and ``h``
(N, 128, 7, 7), the feature map they average, which the novelty score reads
(:meth:`navcore.navnet.NavNet.forward_map`): one pass gives the extended scheduler
state, with no torch twin. The batch size is dynamic. :func:`max_output_difference`
checks the exported file against torch.

    .venv/bin/python -m companion.navnet_onnx --colour gray --out out/nav/navnet_gray.onnx
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import torch
from torch import nn

from navcore.decision import NavDecision
from navcore.frame import CameraFrame
from navcore.navnet import COLOURS, NavNet, default_weights, load_navnet, preprocess

OPSET = 18


class _Deployed(nn.Module):
    """The network as deployed: probabilities out, not logits."""

    def __init__(self, model: NavNet) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s, logit = self.model(x)
        return s, torch.sigmoid(logit)


class _DeployedFeatures(_Deployed):
    """... with the penultimate features and the feature map they average as third and
    fourth outputs."""

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:  # type: ignore[override]
        s, logit, h = self.model.forward_map(x)
        return s, torch.sigmoid(logit), h.mean(dim=(2, 3)), h


def export_onnx(model: NavNet, path: str | Path, features: bool = False) -> Path:
    """Write ``model`` (eval mode) as an ONNX file with a dynamic batch axis; with
    ``features`` the graph also returns ``f``. Two files, not one: a graph with the extra
    output computes s and p through a different fusion (≈ 2e-7 apart), and the plain
    export stays the one every stored flight flew."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    was_training = model.training
    example = torch.zeros(1, model.in_channels, 200, 200)
    # The TorchScript exporter: deterministic, no extra dependencies at export time. It
    # puts the module back in the mode it found it in afterwards: the wrapper must be in
    # eval mode too, or the caller's NavNet comes back in training mode (BatchNorm then
    # normalises by each batch and drifts its running statistics).
    outputs = ["s", "p", "f", "h"] if features else ["s", "p"]
    torch.onnx.export(
        (_DeployedFeatures if features else _Deployed)(model).eval(),
        (example,),
        str(path),
        input_names=["image"],
        output_names=outputs,
        dynamic_axes={name: {0: "batch"} for name in ["image", *outputs]},
        opset_version=OPSET,
        dynamo=False,
    )
    model.train(was_training)
    return path


class OnnxNavNet:
    """onnxruntime inference of an exported NavNet; also a Policy (``decide``).

    ``threads`` caps onnxruntime's intra-op threads (None: its default)."""

    def __init__(self, path: str | Path, colour: str = "gray", threads: int | None = None) -> None:
        import onnxruntime as ort

        if colour not in COLOURS:
            raise ValueError(f"colour must be one of {sorted(COLOURS)}, got {colour!r}")
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"ONNX model not found: {path}")
        opts = ort.SessionOptions()
        if threads is not None:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.colour = colour
        self.name = "navnet-onnx" if colour == "gray" else "navnet-rgb-onnx"
        # An export from before the features output gives s and p only.
        outputs = {o.name for o in self.session.get_outputs()}
        self.has_features, self.has_map = "f" in outputs, "h" in outputs

    def run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, p) arrays for a (N, C, 200, 200) float32 batch."""
        s, p = self.session.run(["s", "p"], {"image": np.ascontiguousarray(x, np.float32)})
        return s, p

    def predict(self, rgb: np.ndarray) -> tuple[float, float]:
        """(s, p) for one (H, W, 3) uint8 RGB image, as ``NavNetPolicy.predict``."""
        s, p = self.run(preprocess(rgb, self.colour)[None])
        return float(np.clip(s[0], -1, 1)), float(np.clip(p[0], 0, 1))

    def predict_features(self, rgb: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(s, p, f) for one image, as ``NavNetPolicy.predict_features``: f the (128,)
        penultimate features. Raises ValueError on an export without them."""
        return self._predict_with(rgb, "f", self.has_features, "features output `f`")

    def predict_map(self, rgb: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(s, p, h) for one image, as ``NavNetPolicy.predict_map``: h the (128, 7, 7)
        feature map. Raises ValueError on an export without it."""
        return self._predict_with(rgb, "h", self.has_map, "feature-map output `h`")

    def _predict_with(self, rgb: np.ndarray, output: str, has: bool,
                      what: str) -> tuple[float, float, np.ndarray]:  # fmt: skip
        if not has:
            raise ValueError(f"this ONNX export has no {what}: re-export it "
                             "(python -m companion.navnet_onnx --features)")  # fmt: skip
        s, p, extra = self.session.run(["s", "p", output],
                                       {"image": preprocess(rgb, self.colour)[None]})  # fmt: skip
        return (float(np.clip(s[0], -1, 1)), float(np.clip(p[0], 0, 1)),
                np.asarray(extra[0], np.float32))  # fmt: skip

    def decide(self, frame: CameraFrame) -> NavDecision:
        s, p = self.predict(frame.rgb)
        return NavDecision(s=s, p=p)


def max_output_difference(model: NavNet, onnx_path: str | Path, n: int = 8, seed: int = 0) -> dict:
    """Largest |torch - onnxruntime| over ``n`` random inputs, for s and p."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, model.in_channels, 200, 200, generator=gen)
    with torch.inference_mode():
        s_t, logit, f_t = model.eval().forward_features(x)
    colour = "gray" if model.in_channels == 1 else "rgb"
    net = OnnxNavNet(onnx_path, colour)
    s_o, p_o = net.run(x.numpy())
    f_o = net.session.run(["f"], {"image": x.numpy()})[0] if net.has_features else None
    return {
        "s": float(np.max(np.abs(s_t.numpy() - s_o))),
        "p": float(np.max(np.abs(torch.sigmoid(logit).numpy() - p_o))),
        "f": math.inf if f_o is None else float(np.max(np.abs(f_t.numpy() - f_o))),
        "inputs": n,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="export shipped NavNet weights to ONNX")
    ap.add_argument("--colour", choices=sorted(COLOURS), default="gray")
    ap.add_argument("--weights", default=None, help="weights file (default: shipped)")
    ap.add_argument("--out", required=True, help="ONNX file to write")
    ap.add_argument("--features", action="store_true",
                    help="also output the penultimate features f (the novelty score's input)")
    args = ap.parse_args(argv)
    model, _ = load_navnet(args.weights or default_weights(args.colour), COLOURS[args.colour])
    path = export_onnx(model, args.out, features=args.features)
    diff = max_output_difference(model, path)
    f = f", f {diff['f']:.2e}" if args.features else ""
    print(f"wrote {path}; max |torch - onnxruntime|: s {diff['s']:.2e}, p {diff['p']:.2e}{f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
