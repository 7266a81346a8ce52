"""The depth backends by name. Kept apart from :mod:`edge.depth.base` so that the
interface never imports its implementations (each backend imports the base, not the other
way round)."""

from __future__ import annotations

from edge.depth.base import DepthBackend, DepthBackendError


def make_backend(spec: str, threads: int = 0) -> DepthBackend:
    """``standin[:WEIGHTS.pt]`` (torch), ``standin:FILE.onnx`` (the stand-in on ONNX
    Runtime), ``hf:MODEL_ID_OR_FOLDER``, ``onnx:FILE.onnx`` or ``gt``.

    ``threads`` (> 0): CPU threads for the stand-in (torch's, process-wide, or ONNX
    Runtime's) and for ``onnx:`` models. Raises DepthBackendError for an unknown spec or
    a model that cannot be loaded.
    """
    kind, _, arg = spec.partition(":")
    # Imported on demand: transformers and onnxruntime are slow to import.
    if kind == "standin" and arg.endswith(".onnx"):
        from edge.depth.standin_onnx import StandinOnnxBackend

        return StandinOnnxBackend(arg, threads=threads)
    if kind == "standin":
        from edge.depth.standin import StandinDepthBackend

        return StandinDepthBackend(arg or None, threads=threads or None)
    if kind == "hf":
        from edge.depth.hf_backend import HFDepthBackend

        return HFDepthBackend(arg or "depth-anything/Depth-Anything-V2-Small-hf")
    if kind == "onnx":
        from edge.depth.onnx_backend import OnnxDepthBackend

        if not arg:
            raise DepthBackendError("onnx backend needs a file: onnx:/path/model.onnx")
        return OnnxDepthBackend(arg, threads=threads)
    if kind == "gt":
        from edge.depth.ground_truth import GroundTruthDepthBackend

        return GroundTruthDepthBackend()
    raise DepthBackendError(f"unknown depth backend {spec!r}: use standin, hf:, onnx: or gt")
