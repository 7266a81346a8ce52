"""The neural scheduler's seam (paper IV-B3): state, actions, the fixed schedulers and a
numpy-only inference of the trained MLP — what the drone runs, without the training stack.

**State.** The paper's ⟨θ_t, p_t, ap_t, w_t⟩: the filtered steering angle (rad), the last
collision probability, the mean p of the last 5 decisions, and the bandwidth reading
(Mbit/s, harmonic mean of the last 5). The extended state appends what the paper's four
cannot see: the novelty of the current frame (:mod:`navcore.novelty`: 1.0 at the 99th
percentile of NavNet's training frames), the last depth reply's window risk and its age,
and the current speed command. :func:`features` normalises all eight to [-1, 1]⁸, the
paper's four first; an actor reads the first 4 (``a2c-paper``) or all 8 (``a2c``), as its
weights' ``state`` says (:data:`STATE_SIZES`).

**Action** ⟨l, o, c⟩ with l ∈ {onboard, edge}, o ∈ {depth, none}, c ∈ {95, 80, 60}: 12
names, fewer distinct runs. Pairs that cannot differ collapse (:func:`canonical`):

- onboard ignores c (nothing is encoded): every onboard action is quality 95;
- depth needs an RGB frame: edge + depth sends RGB JPEG, edge alone sends gray;
- depth onboard runs only where the drone's profile has a depth entry; elsewhere it
  collapses to onboard NavNet alone.

So CoDrone's scheduler picks among 8 distinct actions (:data:`CODRONE_ACTIONS`) and the
AdaDrone baseline (RGB NavNet, no depth) among 4 (:data:`ADADRONE_ACTIONS`: ⟨l, c⟩).
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

QUALITIES = (95, 80, 60)
AP_WINDOW = 5
W_WINDOW = 5
W_REF_MBIT_S = 5.0  # w is read as min(w / 5, 2) - 1: 0 → -1, 5 Mbit/s → 0, ≥ 10 → 1
AGE_REF_S = 2.0  # depth age reads min(age / 1 s, 2) - 1: fresh → -1, ≥ 2 s or never → 1
SPEED_REF_M_S = 3.0  # the speed command reads 2 v / 3 m/s - 1: stopped → -1, 3 m/s → 1
STATE_SIZES = {"paper": 4, "extended": 8}
STATE_NAMES = ("theta", "p", "ap", "w", "novelty", "depth_risk", "depth_age", "speed")
WEIGHTS_FORMAT = "codrone-scheduler-mlp/1"
#: Inputs an ablated actor is trained and flown without (``held`` in its meta): each named
#: one is held at 0, mid-range, so the actor cannot read it. "depth" names both depth inputs.
HOLD_GROUPS = {"novelty": ("novelty",), "depth": ("depth_risk", "depth_age"),
               "speed": ("speed",)}  # fmt: skip


def held_indices(held: list[str] | tuple[str, ...], inputs: int) -> tuple[int, ...]:
    """``held`` (STATE_NAMES or HOLD_GROUPS names) → indices into the first ``inputs``
    features; ValueError for a name that is neither or an input the state does not have."""
    out: list[int] = []
    for name in held:
        for one in HOLD_GROUPS.get(name, (name,)):
            if one not in STATE_NAMES[:inputs]:
                raise ValueError(f"cannot hold {one!r}: the state's inputs are "
                                 f"{STATE_NAMES[:inputs]}")  # fmt: skip
            out.append(STATE_NAMES.index(one))
    return tuple(sorted(set(out)))


@dataclass(frozen=True)
class Action:
    """Where the decision runs, whether depth assists it, and the JPEG quality."""

    where: str = "onboard"
    depth: bool = False
    quality: int = 95

    def __post_init__(self) -> None:
        if self.where not in ("onboard", "edge"):
            raise ValueError(f"where must be onboard or edge, got {self.where!r}")
        if self.quality not in QUALITIES:
            raise ValueError(f"quality must be one of {QUALITIES}, got {self.quality}")

    @property
    def label(self) -> str:
        if self.where == "onboard":
            return "onboard+depth" if self.depth else "onboard"
        return f"edge{'+depth' if self.depth else ''}@q{self.quality}"

    def jpeg_colour(self, nav_colour: str = "gray") -> str:
        """RGB when depth is wanted or the navigation model is the RGB one, else gray."""
        return "rgb" if self.depth or nav_colour == "rgb" else "gray"


def canonical(action: Action, onboard_depth: bool = True) -> Action:
    """The run an action really is (module doc): onboard drops the quality, and depth
    onboard without a profile entry (``onboard_depth`` False) drops the depth."""
    if action.where == "onboard":
        return Action("onboard", action.depth and onboard_depth, 95)
    return action


def paper_action(l: int, o: int, c: int) -> Action:  # noqa: E741 - the paper's names
    """The paper's encoding: l 0 onboard / 1 edge; o 0 depth / 1 none; c index into 95/80/60."""
    return canonical(Action("edge" if l else "onboard", o == 0, QUALITIES[c]))


ONBOARD = Action("onboard")
CODRONE_ACTIONS: tuple[Action, ...] = (
    ONBOARD, Action("onboard", True),
    *(Action("edge", False, q) for q in QUALITIES),
    *(Action("edge", True, q) for q in QUALITIES),
)  # fmt: skip
ADADRONE_ACTIONS: tuple[Action, ...] = (ONBOARD, *(Action("edge", False, q) for q in QUALITIES))
ACTION_SETS = {"codrone": CODRONE_ACTIONS, "adadrone": ADADRONE_ACTIONS}


# -- state --------------------------------------------------------------------------------
def features(
    theta_rad: float, p: float, ap: float, w_mbit_s: float | None, novelty: float = 0.0,
    depth_risk: float = 0.0, depth_age_s: float | None = None, speed_m_s: float = 0.0,
) -> np.ndarray:
    """The state → float32 [-1, 1]⁸ (module doc; the paper's ⟨θ, p, ap, w⟩ first). Unknown
    w (no reading yet) reads as 0 Mbit/s; no depth reply yet (``depth_age_s`` None) reads
    as the oldest age with zero risk."""
    w = 0.0 if w_mbit_s is None or not math.isfinite(w_mbit_s) else max(w_mbit_s, 0.0)
    age = AGE_REF_S if depth_age_s is None else min(max(depth_age_s, 0.0), AGE_REF_S)
    risk = 0.0 if depth_age_s is None else depth_risk
    raw = (theta_rad / (math.pi / 2), 2 * p - 1, 2 * ap - 1, min(w / W_REF_MBIT_S, 2.0) - 1.0,
           min(novelty, 2.0) - 1.0, 2 * risk - 1, age - 1.0, 2 * speed_m_s / SPEED_REF_M_S - 1)
    # Plain floats, one array at the end: numpy's per-call overhead would be most of a
    # decision's 50 µs budget. NaN reads 0; everything is clipped to [-1, 1].
    return np.array([0.0 if v != v else -1.0 if v < -1.0 else 1.0 if v > 1.0 else v
                     for v in raw], np.float32)  # fmt: skip


class StateTracker:
    """The scheduler's memory: the last p values (ap_t), bandwidth readings (w_t), and the
    extended state's novelty, last depth reply (risk, time) and speed command."""

    def __init__(self) -> None:
        self._p: deque[float] = deque(maxlen=AP_WINDOW)
        self._w: deque[float] = deque(maxlen=W_WINDOW)
        self.theta_rad, self.p = 0.0, 0.0
        self.novelty, self.speed_m_s = 0.0, 0.0
        self.depth_risk: float = 0.0
        self.depth_t_s: float | None = None

    def update(self, theta_rad: float, p: float, speed_m_s: float | None = None) -> None:
        """After a decision was flown: its filtered steering angle, collision probability
        and (extended state) the speed command it gave."""
        self.theta_rad, self.p = float(theta_rad), float(p)
        self._p.append(float(p))
        if speed_m_s is not None:
            self.observe_speed(speed_m_s)

    def observe_speed(self, speed_m_s: float) -> None:
        """The speed command a decision gave (m/s, clamped at 0); non-finite is ignored."""
        if math.isfinite(speed_m_s):
            self.speed_m_s = max(float(speed_m_s), 0.0)

    def observe_bandwidth(self, mbit_s: float | None) -> None:
        if mbit_s is not None and math.isfinite(mbit_s) and mbit_s >= 0:
            self._w.append(max(float(mbit_s), 1e-3))

    def observe_novelty(self, score: float) -> None:
        """The current frame's novelty score (:mod:`navcore.novelty`); non-finite is ignored."""
        if math.isfinite(score) and score >= 0:
            self.novelty = float(score)

    def observe_depth(self, window_risk: float, t_s: float) -> None:
        """A depth reply arrived at ``t_s`` (s, any clock the caller keeps) with this
        window risk (:func:`navcore.caa.window_risk`)."""
        if math.isfinite(window_risk) and math.isfinite(t_s):
            self.depth_risk, self.depth_t_s = min(max(float(window_risk), 0.0), 1.0), float(t_s)

    @property
    def ap(self) -> float:
        return sum(self._p) / len(self._p) if self._p else 0.0

    @property
    def w_mbit_s(self) -> float | None:
        """Harmonic mean of the recent readings (robust to one fast outlier)."""
        if not self._w:
            return None
        return len(self._w) / sum(1.0 / w for w in self._w)

    def features(self, t_s: float | None = None) -> np.ndarray:
        """The state now; ``t_s`` (the clock of :meth:`observe_depth`) gives the depth age."""
        age = None if self.depth_t_s is None or t_s is None else t_s - self.depth_t_s
        return features(self.theta_rad, self.p, self.ap, self.w_mbit_s, self.novelty,
                        self.depth_risk, age, self.speed_m_s)  # fmt: skip


# -- schedulers ---------------------------------------------------------------------------
class Scheduler(Protocol):
    name: str
    nav_colour: str  # the navigation model the family flies: "gray" (CoDrone) or "rgb"

    def choose(self, x: np.ndarray, rng: np.random.Generator) -> Action: ...


@dataclass
class FixedScheduler:
    """``onboard``, ``local``, ``offload``, ``offload-nodepth`` (module doc of the lab's
    docs/scheduler.md): each a fixed rule, some with the paper's 1/3 coin."""

    name: str
    nav_colour: str = "gray"

    def choose(self, x: np.ndarray, rng: np.random.Generator) -> Action:
        if self.name == "onboard":
            return ONBOARD
        if self.name == "local":  # everything onboard, depth with probability 1/3
            return Action("onboard", bool(rng.random() < 1 / 3))
        if self.name == "offload":  # edge; 1/3 RGB q95 + depth, 2/3 gray q95
            return Action("edge", bool(rng.random() < 1 / 3), 95)
        if self.name == "offload-nodepth":
            return Action("edge", False, 95)
        raise ValueError(f"unknown fixed scheduler {self.name!r}")


@dataclass
class ThresholdScheduler:
    """A hand-tuned rule: onboard when the link is poor; otherwise the edge, with depth
    when the collision risk is up and the link can carry RGB, and a lower JPEG quality
    as the link weakens."""

    name: str = "threshold"
    nav_colour: str = "gray"
    w_min_mbit_s: float = 1.0
    risk_p: float = 0.4

    def choose(self, x: np.ndarray, rng: np.random.Generator) -> Action:
        w = (float(x[3]) + 1.0) * W_REF_MBIT_S
        p, ap = (float(x[1]) + 1) / 2, (float(x[2]) + 1) / 2
        if w < self.w_min_mbit_s:
            return ONBOARD
        quality = 95 if w >= 3.0 else 80 if w >= 1.8 else 60
        depth = max(p, ap) >= self.risk_p and w >= 1.5
        return Action("edge", depth, quality)


class MlpScheduler:
    """The trained actor, run with numpy only: tanh MLP → logits → argmax (deterministic).

    Loaded strictly from the ``.npz`` written by the lab's trainer: the exact arrays
    ``w0, b0, …`` with matching shapes and finite values, and a ``meta`` JSON naming the
    format, the action set and the activation. Anything else is a :class:`ValueError`
    naming the file.
    """

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        self.path = Path(path)
        self.layers, self.meta = load_mlp(self.path)
        self.state = str(self.meta.get("state", "paper"))
        self.inputs = STATE_SIZES[self.state]
        self.held = held_indices(self.meta.get("held", []), self.inputs)
        self.actions = ACTION_SETS[self.meta["action_set"]]
        self.nav_colour = "rgb" if self.meta["action_set"] == "adadrone" else "gray"
        self.name = name or str(self.meta.get("name", self.path.stem))

    def logits(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, np.float32)[..., : self.inputs]  # the paper's actor reads 4
        if self.held:  # an ablated actor: what it was trained without reads 0
            h = h.copy()
            h[..., self.held] = 0.0
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        return h

    def choose(self, x: np.ndarray, rng: np.random.Generator) -> Action:
        return self.actions[int(np.argmax(self.logits(x)))]

    def flops(self) -> int:
        return mlp_flops([w.shape for w, _ in self.layers])


def reads_extended(scheduler: object) -> bool:
    """Whether ``scheduler`` reads the extended state (its flight must score novelty)."""
    return int(getattr(scheduler, "inputs", STATE_SIZES["paper"])) > STATE_SIZES["paper"]


def mlp_flops(shapes: list[tuple[int, ...]]) -> int:
    """FLOPs of one forward pass: 2·in·out per layer (multiply + add, bias included in
    the add) plus one per tanh output of the hidden layers (counted as one op)."""
    total = sum(2 * a * b for a, b in shapes)
    total += sum(b for _, b in shapes[:-1])
    return int(total)


def save_mlp(
    path: str | Path, layers: list[tuple[np.ndarray, np.ndarray]], meta: dict[str, Any]
) -> Path:
    """Write the actor's weights (``w`` as in × out) and its meta JSON."""
    path = Path(path)
    meta = {"format": WEIGHTS_FORMAT, "activation": "tanh", **meta}
    if meta.get("action_set") not in ACTION_SETS:
        raise ValueError(f"meta action_set must be one of {sorted(ACTION_SETS)}")
    arrays = {"meta": np.array(json.dumps(meta, sort_keys=True))}
    for i, (w, b) in enumerate(layers):
        arrays[f"w{i}"], arrays[f"b{i}"] = np.asarray(w, np.float32), np.asarray(b, np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub misreads **kwargs
    return path


def load_mlp(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict[str, Any]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read scheduler weights: {exc}") from None
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except (KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: no valid meta: {exc}") from None
    if meta.get("format") != WEIGHTS_FORMAT or meta.get("activation") != "tanh":
        raise ValueError(f"{path}: format must be {WEIGHTS_FORMAT!r} with tanh")
    if meta.get("action_set") not in ACTION_SETS:
        raise ValueError(f"{path}: unknown action_set {meta.get('action_set')!r}")
    n = len(arrays) // 2
    expected = {f"{k}{i}" for i in range(n) for k in ("w", "b")}
    if n < 1 or set(arrays) != expected:
        raise ValueError(f"{path}: arrays must be exactly w0, b0, …; got {sorted(arrays)}")
    state = meta.get("state", "paper")  # weights from before the extended state are "paper"
    if state not in STATE_SIZES:
        raise ValueError(f"{path}: state must be one of {sorted(STATE_SIZES)}, got {state!r}")
    held = meta.get("held", [])
    if not isinstance(held, list) or not all(isinstance(h, str) for h in held):
        raise ValueError(f"{path}: meta held must be a list of input names, got {held!r}")
    try:
        held_indices(held, STATE_SIZES[state])
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    layers, width = [], STATE_SIZES[state]
    for i in range(n):
        w, b = arrays[f"w{i}"], arrays[f"b{i}"]
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise ValueError(f"{path}: layer {i} has shapes {w.shape} / {b.shape}, "
                             f"expected ({width}, k) / (k,)")  # fmt: skip
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ValueError(f"{path}: layer {i} has non-finite values")
        layers.append((w.astype(np.float32), b.astype(np.float32)))
        width = w.shape[1]
    if width != len(ACTION_SETS[meta["action_set"]]):
        raise ValueError(f"{path}: {width} outputs for the {meta['action_set']} action set "
                         f"of {len(ACTION_SETS[meta['action_set']])}")  # fmt: skip
    return layers, meta


def default_scheduler_weights(name: str) -> Path:
    """The shipped weights: ``a2c`` (CoDrone's actions, extended state), ``a2c-paper``
    (CoDrone's actions, the paper's state) or ``adadrone``."""
    return Path(__file__).resolve().parent / "weights" / f"scheduler_{name}.npz"


FIXED = ("onboard", "local", "offload", "offload-nodepth", "threshold")
LEARNED = ("a2c", "a2c-paper", "adadrone")
SCHEDULERS = (*LEARNED, *FIXED)


def make_scheduler(name: str, weights: str | Path | None = None) -> Scheduler:
    """Any scheduler by name: ``a2c``, ``a2c-paper`` and ``adadrone`` load their shipped
    weights (or ``weights``); the fixed ones need nothing."""
    if name in LEARNED:
        return MlpScheduler(weights or default_scheduler_weights(name), name)
    if name == "threshold":
        return ThresholdScheduler()
    if name in FIXED:
        return FixedScheduler(name)
    raise ValueError(f"unknown scheduler {name!r}; choose from {SCHEDULERS}")
