"""The stand-in depth network (a **stand-in for Depth Anything V2**) exported to ONNX and
run on ONNX Runtime: the same network as :mod:`edge.depth.standin`, without torch.

The file takes ``rgb`` (N, 3, S, S) float32 in [0, 1] (S as the file declares: 96 for the
first stand-ins) and returns ``log_depth`` (N, 1, S/2, S/2), ln of metric depth (m);
:func:`edge.depth.standin.export_standin_onnx` writes it. The backend resizes,
exponentiates and returns metric depth, like the torch backend to within float rounding.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from edge.depth.base import DepthBackendError, check_images
from navcore.degage import DepthMap

DEFAULT_ONNX = Path(__file__).resolve().parent.parent / "weights" / "standin_depth.onnx"


class StandinOnnxBackend:
    """The stand-in network's ``.onnx`` file as a DepthBackend (metric depth, m)."""

    name = "standin-onnx"
    kind = "metric"
    needs_truth = False

    def __init__(self, path: str | Path | None = None, threads: int = 0) -> None:
        import onnxruntime as ort

        self.path = Path(path) if path else DEFAULT_ONNX
        if not self.path.is_file():
            raise DepthBackendError(
                f"stand-in depth ONNX file not found: {self.path} (export it with "
                "edge.depth.standin.export_standin_onnx, see edge/weights/README.md)"
            )
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(
                str(self.path), opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise DepthBackendError(f"cannot load stand-in ONNX file {self.path}: {exc}") from exc
        inp = self.session.get_inputs()[0]
        shape = list(inp.shape[1:])
        square = len(shape) == 3 and isinstance(shape[1], int) and shape[1] == shape[2]
        if not square or shape[0] != 3:
            raise DepthBackendError(f"{self.path}: input {inp.shape} is not (N, 3, S, S)")
        self.input_size = int(shape[1])
        self.input_name = inp.name
        self.description = (
            f"stand-in for Depth Anything V2 via ONNX Runtime ({self.path.name}), metric"
        )

    def estimate(
        self, images: Sequence[np.ndarray], truth: Sequence[np.ndarray | None] | None = None
    ) -> list[DepthMap]:
        check_images(images)
        if not images:
            return []
        size = self.input_size
        batch = [
            img if img.shape[:2] == (size, size)
            else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
            for img in images
        ]  # fmt: skip
        x = np.stack(batch).transpose(0, 3, 1, 2).astype(np.float32) / np.float32(255.0)
        (log_depth,) = self.session.run(None, {self.input_name: np.ascontiguousarray(x)})
        out = []
        for img, ld in zip(images, log_depth[:, 0], strict=True):
            h, w = img.shape[:2]
            depth = np.exp(cv2.resize(ld, (w, h), interpolation=cv2.INTER_LINEAR))
            out.append(DepthMap(depth.astype(np.float32), "metric"))
        return out
