"""Hill climbing with adaptive noise on a linear policy ``argmax(obs @ W)`` (the report's method).

Keep the best W found so far. Judge each candidate by its mean return over
``episodes_per_candidate`` episodes. On improvement, halve the noise scale (floor ``min_noise``);
otherwise double it (cap ``max_noise``); the next candidate is the best W plus that much Gaussian
noise. Stop when the mean of the last ``solved_window`` episode returns reaches the threshold
(unless ``stop_on_solved`` is off) or the episode budget is spent; the result's policy is the
best W.

Greedy evaluations (``eval_every > 0``: the initial W at episode 0, then the best W every
``eval_every`` episodes) use their own seeded episodes and none of the training's randomness; the
evaluated W with the highest mean return is the best checkpoint (``TrainingResult.best_policy``).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.agents.config import HillClimbingConfig
from cartpole_lab.agents.greedy import LinearPolicy
from cartpole_lab.agents.results import (
    Callback,
    EpisodeRecord,
    EvaluationRecord,
    TrainingResult,
    keeps_best,
)
from cartpole_lab.envs.registration import DEFAULT_ENV_ID
from cartpole_lab.errors import ConfigError
from cartpole_lab.evaluation import evaluate


def _episode(env: gym.Env, w: np.ndarray) -> tuple[float, int, bool, bool]:
    """One episode of ``argmax(obs @ w)``: original-reward return, length, terminated, truncated."""
    obs, _ = env.reset()
    total, length = 0.0, 0
    while True:
        action = int(np.argmax(np.asarray(obs, dtype=np.float64) @ w))
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(info.get("original_reward", reward))
        length += 1
        if terminated or truncated:
            return total, length, bool(terminated), bool(truncated and not terminated)


def train_hill_climbing(
    config: HillClimbingConfig | None = None,
    seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    callback: Callback | None = None,
) -> TrainingResult:
    """Train a linear policy by adaptive-noise hill climbing.

    Parameters
    ----------
    config : HillClimbingConfig, optional
        Hyper-parameters (the report's, with ``episodes_per_candidate=5``).
    seed : int
        Seeds the run's generator: initial W, noise and the environment's episodes.
    env_id : str
        Gymnasium id (discrete actions).
    env_kwargs : dict, optional
        Keyword arguments of ``gymnasium.make``.
    callback : callable, optional
        ``callback(seed, record)`` for every episode and evaluation record.

    Returns
    -------
    TrainingResult
        ``policy`` is a :class:`~cartpole_lab.agents.greedy.LinearPolicy` with the best W.
    """
    cfg = config or HillClimbingConfig()
    env_kwargs = dict(env_kwargs or {})
    rng = np.random.default_rng(seed)
    env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ConfigError(
            f"env_id: hill climbing needs a discrete action space, {env_id} has {env.action_space}"
        )
    shape = (int(np.prod(env.observation_space.shape or ())), int(env.action_space.n))
    start = time.perf_counter()
    result = TrainingResult(
        method="hill-climbing",
        seed=int(seed),
        config=cfg.to_dict(),
        env_id=env_id,
        env_kwargs=env_kwargs,
        policy=None,  # type: ignore[arg-type]
    )

    def emit(record: EpisodeRecord | EvaluationRecord) -> None:
        if callback:
            callback(int(seed), record)

    def run_evaluation(weights: np.ndarray, episode: int, steps: int) -> None:
        policy = LinearPolicy(weights.copy())
        res = evaluate(policy, env_id, cfg.eval_episodes, cfg.eval_seed, **env_kwargs)
        record = EvaluationRecord.of(
            res, episode=episode, env_steps=steps, teacher_steps=0, wall_seconds=time.perf_counter() - start
        )
        result.evaluations.append(record)
        if keeps_best(record, result.best_evaluation):
            result.best_evaluation, result.best_policy = record, policy
        emit(record)

    env.reset(seed=int(rng.integers(2**31 - 1)))
    w = rng.standard_normal(shape) * cfg.init_scale
    best_w, best_r = w.copy(), -np.inf
    noise = cfg.initial_noise
    returns: list[float] = []
    steps = 0
    last_eval = 0
    if cfg.eval_every:
        run_evaluation(w, 0, 0)
    try:
        while len(returns) < cfg.episodes:
            candidate: list[float] = []
            for _ in range(min(cfg.episodes_per_candidate, cfg.episodes - len(returns))):
                ret, length, term, trunc = _episode(env, w)
                steps += length
                returns.append(ret)
                candidate.append(ret)
                record = EpisodeRecord(
                    episode=len(returns),
                    env_steps=steps,
                    teacher_steps=0,
                    episode_return=ret,
                    length=length,
                    terminated=term,
                    truncated=trunc,
                    epsilon=None,
                    mean_loss=None,
                    wall_seconds=time.perf_counter() - start,
                )
                result.episodes.append(record)
                emit(record)
                if cfg.eval_every and len(returns) % cfg.eval_every == 0:
                    run_evaluation(best_w if np.isfinite(best_r) else w, len(returns), steps)
                    last_eval = len(returns)
            score = float(np.mean(candidate))
            if score > best_r:
                best_r, best_w = score, w.copy()
                noise = max(cfg.min_noise, noise / 2.0)
            else:
                noise = min(cfg.max_noise, noise * 2.0)
            w = best_w + noise * rng.standard_normal(shape)
            window = returns[-cfg.solved_window :]
            if (len(window) == cfg.solved_window or cfg.short_window_solved) and (
                np.mean(window) >= cfg.solved_threshold
            ):
                if result.solved_at_episode is None:
                    result.solved_at_episode = len(returns)
                if cfg.stop_on_solved:
                    break
    finally:
        env.close()
    if cfg.final_eval and last_eval != len(returns):
        run_evaluation(best_w, len(returns), steps)
    result.policy = LinearPolicy(best_w)
    result.wall_seconds = time.perf_counter() - start
    return result
