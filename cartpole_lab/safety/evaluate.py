"""Evaluate a policy with or without a safety filter, and measure what the filter did."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.errors import ConfigError
from cartpole_lab.policies import fit_policy
from cartpole_lab.safety.limits import SafetyConfig
from cartpole_lab.safety.measures import SafetyStats


@dataclass(frozen=True)
class SafetyEvaluation:
    """Episodes of a (filtered) policy: their returns and the safety measures over all their steps.

    Attributes
    ----------
    env_id : str
        The environment.
    filter : str
        ``"mpsf"``, ``"cbf"`` or ``"none"``.
    returns : ndarray (episodes,)
        Returns on the task's own reward.
    lengths : ndarray (episodes,)
        Steps of each episode.
    stats : SafetyStats
        Violations, interventions and filter times of every step of every episode.
    """

    env_id: str
    filter: str
    returns: np.ndarray
    lengths: np.ndarray
    stats: SafetyStats

    def summary(self) -> dict[str, Any]:
        """Return statistics and :meth:`SafetyStats.summary` in one JSON-friendly dict."""
        return {
            "env_id": self.env_id,
            "filter": self.filter,
            "episodes": len(self.returns),
            "mean_return": float(self.returns.mean()),
            "std_return": float(self.returns.std()),
            "mean_length": float(self.lengths.mean()),
            **self.stats.summary(),
        }


def evaluate_safety(
    policy: Any,
    env_id: str,
    episodes: int = 100,
    seed: int = 0,
    safety: SafetyConfig | Mapping[str, Any] | str | None = None,
    **env_options: Any,
) -> SafetyEvaluation:
    """Run ``policy`` for ``episodes`` seeded episodes (episode ``i``: seed ``seed + i``), side by side.

    With ``safety`` (a declaration of :class:`SafetyConfig`, ``filter = "none"`` for none) the
    actions pass through the filter (the environment's ``safety=`` option); without, the
    violations are counted against the limits the same declaration resolves to on this
    environment (the task's track and angle, the plant's force), so that a filtered and an
    unfiltered evaluation are measured alike.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    env_id = resolve_env_id(env_id)
    if not env_id.startswith("cartpole_lab/"):
        raise ConfigError(
            f"safety: needs a cartpole_lab environment (balance, balance-continuous, swingup, "
            f"swingup-continuous), got {env_id}"
        )
    declared = dict(safety) if isinstance(safety, Mapping) else ({"filter": safety} if safety else {})
    name = str(declared.get("filter", "none"))
    config = SafetyConfig.coerce({**declared, "filter": "mpsf" if name == "none" else name})
    options = dict(env_options)
    if name != "none":
        options["safety"] = config.to_dict()
    envs = gym.make_vec(env_id, num_envs=episodes, vectorization_mode="vector_entry_point", **options)
    try:
        base: Any = envs.unwrapped
        wrapper: Any = envs
        force = base.base_params.force_mag
        limit = base.effects.force_limit
        limits = (
            wrapper.filter.limits
            if name != "none"
            else config.limits(base.task.x_limit, base.task.theta_limit, force if limit is None else limit)
        )
        stats = SafetyStats(limits, float(base.base_params.dt))
        fitted = fit_policy(policy, envs)
        obs, _ = envs.reset(seed=seed)
        if hasattr(fitted, "reset"):
            fitted.reset(episodes)
        running = np.ones(episodes, dtype=bool)
        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, dtype=np.int64)
        while running.any():
            actions = np.asarray(fitted.act_batch(obs))
            obs, reward, term, trunc, info = envs.step(actions)
            reward = np.asarray(info.get("original_reward", reward), dtype=np.float64)
            returns += np.where(running, reward, 0.0)
            lengths += running
            stats.record(
                info["state"],
                info.get("force"),
                info.get("safety_intervened"),
                info.get("safety_fallback"),
                info.get("safety_seconds"),
                mask=running,
            )
            running &= ~(np.asarray(term) | np.asarray(trunc))
    finally:
        envs.close()
    return SafetyEvaluation(env_id, name, returns, lengths, stats)
