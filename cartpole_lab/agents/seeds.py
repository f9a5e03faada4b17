"""What one seed of a :class:`~cartpole_lab.agents.ddqn.DDQNTrainer` owns: its generator, environment,
result, current episode and totals (no other seed touches them)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.agents.nstep import NStepWindow
from cartpole_lab.agents.results import TrainingDiverged, TrainingResult
from cartpole_lab.controllers.base import Policy


@dataclass
class SeedState:
    """What one seed owns (no other seed touches it): generator, env, result, episode, totals."""

    index: int  # position in the call's seed list (its replay memory's slot)
    seed: int
    rng: np.random.Generator
    env: gym.Env[Any, Any]
    result: TrainingResult
    epsilon: float
    obs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    episode_return: float = 0.0  # on the original reward
    episode_length: int = 0
    horizon: int = 0  # guided start: the teacher acts for the first ``horizon`` steps
    env_steps: int = 0  # teacher steps included
    teacher_steps: int = 0
    own_steps: int = 0  # steps in the training episodes (teacher-guided ones included)
    updates: int = 0  # gradient steps
    loss_sum: float = 0.0  # of the value losses since the last episode end
    loss_count: int = 0
    next_step_eval: int = 0  # eval_every_steps: evaluate at the first episode end at or past this
    pending: list[tuple[Policy, dict[str, Any]]] = field(default_factory=list)  # evaluations to run
    window: NStepWindow | None = None  # n_step > 1: the steps not yet stored
    frozen: bool = False  # freeze_after: no more gradient steps
    good_evaluations: int = 0  # consecutive greedy evaluations at freeze_threshold
    safety: str | None = None  # the safety filter on env ("none": measured only), None: no wrapper
    interventions: int = 0  # steps whose action the filter changed, all training episodes
    episode_interventions: int = 0  # of them, in the current episode
    episode_violations: dict[str, int] = field(default_factory=dict)  # track/angle/force steps, this episode

    def count_safety(self, info: dict[str, Any]) -> None:
        """Count one step's filter intervention and constraint violations (``info`` of a safety wrapper)."""
        if self.safety != "none" and info.get("safety_intervened"):
            self.interventions += 1
            self.episode_interventions += 1
        for kind in self.episode_violations:
            if info.get(f"safety_{kind}_violation"):
                self.episode_violations[kind] += 1

    @property
    def episodes_done(self) -> int:
        """Training episodes finished."""
        return len(self.result.episodes)

    def take_mean_loss(self, where: str) -> float | None:
        """The mean loss since the last call (``None``: no gradient step); raises when not finite."""
        if self.loss_count == 0:
            return None
        mean = self.loss_sum / self.loss_count
        self.loss_sum, self.loss_count = 0.0, 0
        if not math.isfinite(mean):
            raise TrainingDiverged(f"DDQN seed {self.seed}: loss became {mean} ({where})")
        return mean
