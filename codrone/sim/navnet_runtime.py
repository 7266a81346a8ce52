"""Which inference runtime the simulated-time lab runs NavNet on: ``torch`` or ``onnx``.

``torch`` (the default) is the network as trained, eager mode. ``onnx`` runs the shipped
export (``navcore/weights/navnet_*.onnx``, written by ``companion.navnet_onnx`` from the
``.pt`` beside it) on onnxruntime, one thread: the same network, about 4× cheaper per
frame on this CPU, with outputs within ~2e-7 of torch's. Flights are deterministic in
either runtime, but not bit-identical across them (a decision that sits on a threshold
can go the other way), so a flight record says which runtime flew it and figures are
compared within one runtime. ``codrone bench flight`` measures both.
"""

from __future__ import annotations

from typing import Any

RUNTIMES = ("torch", "onnx")


def check_runtime(runtime: str) -> str:
    if runtime not in RUNTIMES:
        raise ValueError(f"NavNet runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime


def make_navnet(colour: str, runtime: str = "torch", features: bool = False) -> Any:
    """A NavNet with ``predict(rgb) -> (s, p)`` and ``decide(frame)``, on ``runtime``;
    ``features``: one that also has ``predict_features(rgb) -> (s, p, f)`` and
    ``predict_map(rgb) -> (s, p, h)`` in one pass (on onnx, the ``_features`` export: its
    s and p are within ~2e-7 of the plain one's)."""
    if check_runtime(runtime) == "torch":
        from navcore.navnet import NavNetPolicy

        return NavNetPolicy(colour)
    from companion.navnet_onnx import OnnxNavNet
    from navcore.navnet import default_onnx

    net = OnnxNavNet(default_onnx(colour, features), colour, threads=1)
    net.name = "navnet" if colour == "gray" else "navnet-rgb"  # the same policy, another runtime
    return net
