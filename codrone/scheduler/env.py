"""The scheduler's training environment: one step = one scheduling decision of a
simulated-time flight (:class:`codrone.sim.flight.SimFlight`) through the latency model
and a bandwidth trace.

- observation: ⟨θ, p, ap, w⟩ normalised to [-1, 1]⁴ (``state="paper"``) or the extended
  state's 8 inputs (``state="extended"``: + novelty, the last depth reply's window risk
  and age, the speed command; :func:`navcore.scheduler.features`);
- action: an index into the family's distinct actions — ``codrone``: the 8 of
  :data:`navcore.scheduler.CODRONE_ACTIONS` (gray NavNet); ``adadrone``: the 4 ⟨l, c⟩ of
  :data:`~navcore.scheduler.ADADRONE_ACTIONS` (RGB NavNet, no depth);
- reward ``qon`` (the paper's): 1 when the flown decision's direction had ≥ ε of true
  depth (Eq. 2's indicator), else 0 — summed over an episode it is QoN × decisions.
  ``qon+safety`` (tried, not shipped: its per-step progress term pays slow decisions
  more per step) adds ``progress_weight`` × the road gained since the last decision /
  (V_max × 0.1 s), and ``-collision_penalty`` when the flight ends in a collision or off
  the road. ``qon-rate`` (the departure the shipped policies use, docs/scheduler.md) pays
  the indicator × 0.1 s / the time the decision held the pipeline (capture to the next
  capture), so a step carries the paper's "more good decisions per second" incentive
  directly, plus the same ``-collision_penalty``. ``safe-rate`` (ours): ``qon-rate`` with
  the indicator read where the CAA sent the drone (its filtered direction, not NavNet's
  raw one) against a clearance scaled to the commanded speed
  (:func:`navcore.qon.clear_at_speed`), times the commanded speed over V_max: the paper's
  indicator saturates (≥ 3 m ahead almost always), so nothing paid for depth; here a
  decision flown fast into what lies within two seconds earns nothing, and a stop earns
  nothing either, so depth pays where it turns or slows the drone in time and costs its
  latency elsewhere. ``progress-rate`` (ours, what the evaluation measures): the road
  gained during the step over the time the step took, over V_max — the flight's speed
  along the road as a share of V_max — and the same ``-collision_penalty``. Each step's
  reward is a rate, so the critic's horizon of decisions values the mean speed over the
  next decisions: latency costs only what it costs the flight (a stale decision, a stop,
  a collision), not once more as ``safe-rate``'s × 0.1 s / held does, which halves a
  190 ms onboard-depth decision's pay whatever it bought (``tools/reward_of_rules.py``).

``caa``: the CAA the training flights run (``paper`` or ``steer``, navcore.steer), as the
method the actor will fly in.

Each reset draws a world seed from ``seeds``, a world kind from ``difficulty`` and a
speed from ``speed_m_s`` when they are tuples, (held out from the evaluation's ≥ 3000), a
trace from ``traces`` and a start offset into it, all from the env's seeded generator.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from codrone.sim.flight import SimFlight
from codrone.sim.latency_files import make_latency
from codrone.sim.pipeline import Pipeline
from navcore.caa import ControlParams
from navcore.qon import clear_at_speed
from navcore.scheduler import ACTION_SETS, STATE_SIZES, held_indices
from navcore.steer import check_mode
from sitl_bridge.world import generate_world

REWARDS = ("qon", "qon+safety", "qon-rate", "safe-rate", "progress-rate")
TRAIN_SEEDS = range(100, 3000)
FAIL_ENDS = ("collision", "deviation")


class SchedulerEnv(gym.Env):
    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        family: str = "codrone",
        seeds: range | list[int] = TRAIN_SEEDS,
        traces: tuple[str, ...] = ("bw1", "bw2", "bw3", "bw4"),
        speed_m_s: float | tuple[float, ...] = 2.0,
        episode_s: float = 60.0,
        rtt_ms: float = 40.0,
        onboard: str = "jetson-nano",
        edge: str = "gpu-workstation",
        difficulty: str | tuple[str, ...] = "medium",
        reward: str = "qon",
        collision_penalty: float = 50.0,
        progress_weight: float = 1.0,
        deadline_s: float = 0.25,
        state: str = "paper",
        nav_runtime: str = "torch",
        depth_model: str = "standin",
        caa: str = "paper",
        held: tuple[str, ...] = (),
    ) -> None:
        if family not in ACTION_SETS or reward not in REWARDS or state not in STATE_SIZES:
            raise ValueError(f"family in {sorted(ACTION_SETS)}, reward in {REWARDS}, "
                             f"state in {sorted(STATE_SIZES)}")  # fmt: skip
        self.state, self.n_inputs = state, STATE_SIZES[state]
        self.held = held_indices(held, self.n_inputs)  # an ablation's inputs, read as 0
        self.caa = check_mode(caa)
        self.family, self.actions = family, ACTION_SETS[family]
        self.seeds, self.traces = list(seeds), tuple(traces)
        # Several speeds or world kinds: each reset draws one (after the seed and trace).
        speeds = (speed_m_s,) if isinstance(speed_m_s, (int, float)) else tuple(speed_m_s)
        self._controls = [ControlParams(v_max_m_s=float(v)) for v in speeds]
        self.control = self._controls[0]
        self.difficulties = (difficulty,) if isinstance(difficulty, str) else tuple(difficulty)
        self.difficulty = self.difficulties[0]
        self.episode_s, self.reward_kind = episode_s, reward
        self.collision_penalty, self.progress_weight = collision_penalty, progress_weight
        self.action_space = gym.spaces.Discrete(len(self.actions))
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (self.n_inputs,), np.float32)
        self._latency = {t: make_latency(onboard, edge, t, rtt_ms) for t in self.traces}
        nav = "rgb" if family == "adadrone" else "gray"
        self._pipeline = Pipeline(self._latency[self.traces[0]], nav, deadline_s,
                                  depth_spec=depth_model, nav_runtime=nav_runtime,
                                  novelty=state == "extended")  # fmt: skip
        self.flight: SimFlight | None = None
        self._last_distance, self._last_t = 0.0, 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.close()
        rng = self.np_random
        world_seed = int(self.seeds[int(rng.integers(len(self.seeds)))])
        trace = self.traces[int(rng.integers(len(self.traces)))]
        latency = self._latency[trace]
        offset = float(rng.uniform(0.0, latency.link.trace.duration_s)) if latency.link else 0.0
        if len(self._controls) > 1:
            self.control = self._controls[int(rng.integers(len(self._controls)))]
        if len(self.difficulties) > 1:
            self.difficulty = self.difficulties[int(rng.integers(len(self.difficulties)))]
        self._pipeline.reset(latency)
        self.flight = SimFlight(
            generate_world(world_seed, self.difficulty), self._pipeline, self.control,
            time_limit_s=self.episode_s, seed=int(rng.integers(2**31)), link_offset_s=offset,
            caa_mode=self.caa,
        )  # fmt: skip
        self._last_distance, self._last_t = 0.0, 0.0
        info = {"world_seed": world_seed, "trace": trace, "offset_s": offset,
                "difficulty": self.difficulty, "speed_m_s": self.control.v_max_m_s}  # fmt: skip
        return self._obs(), info

    def step(self, action):
        assert self.flight is not None, "call reset() first"
        decision = self.flight.decide(self.actions[int(action)])
        reward = 0.0
        info: dict[str, Any] = {}
        if decision is not None:
            reward = float(decision.qon_ok)
            info = {"e2e_s": decision.e2e_s, "where": decision.where, "action": decision.action}
        if self.reward_kind == "safe-rate" and decision is not None:
            v = decision.forward_m_s
            reward = clear_at_speed(decision.command_depth_m, v) * v / self.control.v_max_m_s
        if self.reward_kind in ("qon-rate", "safe-rate") and decision is not None:
            held = max(self.flight.t - decision.t_capture_s, 0.1)
            reward *= 0.1 / held
            info["held_s"] = held
        if self.reward_kind == "qon+safety":
            d = float(self.flight.truth.distance_m)
            reward += (
                self.progress_weight * (d - self._last_distance) / (self.control.v_max_m_s * 0.1)
            )
            self._last_distance = d
        if self.reward_kind == "progress-rate":
            d, t = float(self.flight.truth.distance_m), float(self.flight.t)
            dt = t - self._last_t
            reward = (d - self._last_distance) / (dt * self.control.v_max_m_s) if dt > 0 else 0.0
            self._last_distance, self._last_t = d, t
        end = self.flight.sim.end_reason if self.flight.done else None
        terminated = end is not None and end != "time_limit"
        truncated = end == "time_limit"
        if end in FAIL_ENDS and self.reward_kind != "qon":
            reward -= self.collision_penalty
        if end is not None:
            info["end_reason"] = end
            info["distance_m"] = float(self.flight.truth.distance_m)
        return self._obs(), reward, terminated, truncated, info

    def _obs(self) -> np.ndarray:
        assert self.flight is not None
        x = self.flight.features()[: self.n_inputs]
        x[list(self.held)] = 0.0
        return x

    def close(self) -> None:
        if self.flight is not None:
            self.flight.close()
            self.flight = None
