"""What one seed of a :class:`~cartpole_lab.agents.ddqn.DDQNTrainer` owns: its generator, environment,
result, current episode and totals (no other seed touches them)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.hooks import EpisodeHook, episode_hooks
from cartpole_lab.agents.nstep import NStepWindow
from cartpole_lab.agents.results import TrainingDiverged, TrainingResult
from cartpole_lab.controllers.base import Policy
from cartpole_lab.errors import ConfigError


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
    window: NStepWindow = field(
        default_factory=lambda: NStepWindow(1, 1.0)
    )  # n_step > 1: steps not yet stored
    frozen: bool = False  # freeze_after: no more gradient steps
    good_evaluations: int = 0  # consecutive greedy evaluations at freeze_threshold
    hooks: list[EpisodeHook] = field(default_factory=list)  # per-episode bookkeeping (safety counts)

    @classmethod
    def create(
        cls,
        index: int,
        seed: int,
        cfg: DDQNConfig,
        env_id: str,
        env_kwargs: dict[str, Any],
        teacher_name: str | None,
        charged: int,
    ) -> SeedState:
        """Seed ``index`` of a call before training: its generator (seeded with ``seed``), its
        environment (``gymnasium.make(env_id, **env_kwargs)``, discrete actions), an empty result,
        its hooks and n-step window, and ``charged`` teacher steps already spent.

        Raises
        ------
        ConfigError
            The environment's action space is not discrete.
        """
        env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
        if not isinstance(space := env.action_space, gym.spaces.Discrete):
            raise ConfigError(f"env_id: DDQN needs a discrete action space, {env_id} has {space}")
        result = TrainingResult(
            method="ddqn",
            seed=int(seed),
            config=cfg.to_dict(),
            env_id=env_id,
            env_kwargs=dict(env_kwargs),
            policy=None,  # type: ignore[arg-type]  # set when the seed finishes
            teacher=teacher_name,
        )
        rng = np.random.default_rng(seed)
        state = cls(index, int(seed), rng, env, result, cfg.epsilon_start, hooks=episode_hooks(env))
        state.window = NStepWindow(cfg.n_step, cfg.gamma)  # used with n_step > 1
        state.env_steps = state.teacher_steps = charged  # spent making the teacher
        return state

    @property
    def n_actions(self) -> int:
        """Actions of the seed's (discrete) environment."""
        return int(self.env.action_space.n)  # type: ignore[attr-defined]

    @property
    def obs_dim(self) -> int:
        """Size of the seed's observations."""
        return int(np.prod(self.env.observation_space.shape or ()))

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


def charges_per_seed(seeds: Sequence[int], charge_steps: int | Sequence[int]) -> list[int]:
    """The teacher's steps charged to each of ``seeds`` (one number for all, or one per seed).

    Raises
    ------
    ConfigError
        No seed, a repeated seed, or not one charge per seed.
    """
    if len(seeds) == 0:
        raise ConfigError("seeds: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: expected distinct seeds, got {list(seeds)}")
    charges = [charge_steps] * len(seeds) if isinstance(charge_steps, int) else list(charge_steps)
    if len(charges) != len(seeds):
        raise ConfigError(f"charge_steps: expected one number per seed ({len(seeds)}), got {len(charges)}")
    return [int(c) for c in charges]
