"""The evaluation harness: run a policy over many seeded episodes at once in a vector env."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.errors import ConfigError
from cartpole_lab.policies import fit_policy

UPRIGHT_ANGLE = 0.2
"""The pole counts as upright while ``|theta| < UPRIGHT_ANGLE`` rad (theta wrapped into [-pi, pi))."""

UPRIGHT_HOLD = 1.0
"""It counts as *held* upright once it stayed upright this long, s (see :func:`evaluate`)."""


@dataclass
class EvaluationResult:
    """Per-episode records of an evaluation (arrays of length ``episodes``).

    Episode ``i`` is the episode that ``env.reset(seed=seed + i)`` starts, so any single episode
    can be replayed with a plain (non-vector) environment.

    Attributes
    ----------
    returns, lengths, terminated, truncated : ndarray
        Return (the environment's own reward), steps, and how the episode ended.
    control_effort : ndarray
        ``sum |F| dt`` over the episode, N s, of the actuator force actually applied (after
        latency, noise and saturation; pushes excluded).
    max_abs_x, max_abs_theta : ndarray
        Largest ``|x|`` (m) and ``|theta|`` (rad, wrapped into ``[-pi, pi)``) of the true state
        over the episode, the initial state included.
    time_to_upright : ndarray
        Time (s from the reset) at which the pole first began to be *held* upright:
        ``|theta| < UPRIGHT_ANGLE`` in ``ceil(UPRIGHT_HOLD / dt)`` consecutive states (50 at
        ``dt = 0.02`` s, i.e. one second) within the episode; NaN when it never was. Meant for
        swing-up (a balance episode that lasts a second scores 0).
    """

    env_id: str
    seed: int
    returns: np.ndarray
    lengths: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    wall_seconds: float
    control_effort: np.ndarray | None = None
    max_abs_x: np.ndarray | None = None
    max_abs_theta: np.ndarray | None = None
    time_to_upright: np.ndarray | None = None

    @property
    def episodes(self) -> int:
        """Number of episodes."""
        return len(self.returns)

    @property
    def steps(self) -> int:
        """Environment steps taken, all episodes together."""
        return int(self.lengths.sum())

    def summary(self) -> dict[str, Any]:
        """Mean, min, max and std of the return, mean length, effort, extremes, swing-up times, speed."""
        out: dict[str, Any] = {
            "env_id": self.env_id,
            "episodes": self.episodes,
            "seed": self.seed,
            "mean_return": float(self.returns.mean()),
            "std_return": float(self.returns.std()),
            "min_return": float(self.returns.min()),
            "max_return": float(self.returns.max()),
            "mean_length": float(self.lengths.mean()),
            "terminated": int(self.terminated.sum()),
            "truncated": int(self.truncated.sum()),
        }
        if self.control_effort is not None:
            out["mean_control_effort"] = _finite_mean(self.control_effort)
        if self.max_abs_x is not None:
            out["max_abs_x"] = float(self.max_abs_x.max())
        if self.max_abs_theta is not None:
            out["max_abs_theta"] = float(self.max_abs_theta.max())
        if self.time_to_upright is not None:
            held = np.isfinite(self.time_to_upright)
            out["held_upright"] = int(held.sum())
            out["mean_time_to_upright"] = float(self.time_to_upright[held].mean()) if held.any() else None
        out["steps"] = self.steps
        out["wall_seconds"] = self.wall_seconds
        out["steps_per_second"] = self.steps / self.wall_seconds if self.wall_seconds > 0 else None
        return out


def _finite_mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if np.isfinite(values).all() else None


def _wrap(theta: np.ndarray) -> np.ndarray:
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def _env_attr(envs: Any, names: tuple[str, ...]) -> Any:
    """An attribute of a vector env (ours or Gymnasium's), or of its first sub-env (sync mode)."""
    inner = envs.unwrapped
    for name in names:
        if hasattr(inner, name):
            return getattr(inner, name)
    for name in names:
        try:
            return envs.get_attr(name)[0]
        except (AttributeError, IndexError):
            continue
    return None


class _ForceOf:
    """The applied force of each step: ``info["force"]`` (our envs) or derived from the action."""

    def __init__(self, envs: Any) -> None:
        space = envs.single_action_space
        self.force_mag = _env_attr(envs, ("force_mag",))
        self.discrete = isinstance(space, gym.spaces.Discrete) and space.n == 2 and self.force_mag is not None
        self.box = isinstance(space, gym.spaces.Box) and space.shape == (1,)
        self.low = None if not self.box else float(space.low[0])
        self.high = None if not self.box else float(space.high[0])

    def __call__(self, actions: np.ndarray, info: dict[str, Any]) -> np.ndarray | None:
        if "force" in info:
            return np.asarray(info["force"], dtype=np.float64)
        forces: np.ndarray
        if self.discrete:
            forces = np.where(actions == 1, self.force_mag, -self.force_mag)
            return forces
        if self.box:
            forces = np.clip(actions.reshape(len(actions)), self.low, self.high)
            return forces
        return None


def evaluate(
    policy: Policy,
    env_id: str = "CartPole-v1",
    episodes: int = 100,
    seed: int = 0,
    **env_options: Any,
) -> EvaluationResult:
    """Run ``policy`` for ``episodes`` seeded episodes of ``env_id`` and record each one.

    All episodes run side by side in one vector environment
    (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` where the env has a
    batched implementation, a synchronous vector env otherwise); the policy's ``act_batch`` is
    called once per step for all of them. An episode that has ended is masked out until the
    slowest one ends. Besides returns and lengths, each episode records its control effort,
    largest ``|x|`` and ``|theta|`` and time to upright (see :class:`EvaluationResult`), from the
    env's ``info["force"]`` / ``info["state"]`` (the cartpole_lab envs) or from the actions and
    observations (Gymnasium's ``CartPole-v1``).

    Parameters
    ----------
    policy : Policy
        Any object with ``act_batch(obs[N, 4]) -> actions[N]`` (and ``reset(n)`` if stateful).
        A controller's adapter is re-made for the env's action space; a policy that declares
        another observation layout or other actions raises
        :class:`~cartpole_lab.policies.PolicyMismatchError` (see
        :func:`cartpole_lab.policies.fit_policy`).
    env_id : str
        A Gymnasium id (``"CartPole-v1"``, ``"cartpole_lab/SwingUp-v0"``, …) or a short name
        (``"balance"``, ``"balance-continuous"``, ``"swingup"``, ``"swingup-continuous"``).
    episodes : int
        Number of episodes (> 0).
    seed : int
        Episode ``i`` is reset with seed ``seed + i``.
    **env_options
        Keyword arguments of the environment (physical parameters, effects, ``shaping``, ...).
        Returns are always on the environment's original reward (``info["original_reward"]`` of a
        shaped env).
    """
    import time

    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    env_id = resolve_env_id(env_id)
    try:
        envs = gym.make_vec(env_id, num_envs=episodes, vectorization_mode="vector_entry_point", **env_options)
    except gym.error.Error:
        envs = gym.make_vec(env_id, num_envs=episodes, vectorization_mode="sync", **env_options)
    start = time.perf_counter()
    try:
        policy = fit_policy(policy, envs)
        obs, info = envs.reset(seed=seed)
        if hasattr(policy, "reset"):
            policy.reset(episodes)
        force_of = _ForceOf(envs)
        dt = info["params"]["dt"] if "dt" in info.get("params", {}) else _env_attr(envs, ("dt", "tau"))
        dt = np.broadcast_to(np.asarray(0.02 if dt is None else dt, dtype=np.float64), (episodes,))
        hold_steps = np.ceil(UPRIGHT_HOLD / dt - 1e-9).astype(np.int64)

        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, dtype=np.int64)
        terminated = np.zeros(episodes, dtype=bool)
        truncated = np.zeros(episodes, dtype=bool)
        effort = np.zeros(episodes)
        state = np.asarray(info.get("state", obs), dtype=np.float64)
        max_x = np.abs(state[:, 0])
        theta = np.abs(_wrap(state[:, 2]))
        max_theta = theta.copy()
        run = (theta < UPRIGHT_ANGLE).astype(np.int64)  # consecutive upright states, reset included
        upright_at = np.full(episodes, np.nan)
        running = np.ones(episodes, dtype=bool)
        while running.any():
            actions = np.asarray(policy.act_batch(obs))
            obs, reward, term, trunc, info = envs.step(actions)
            reward = info.get("original_reward", reward)  # metrics on the original reward (shaping)
            returns += np.where(running, reward, 0.0)
            lengths += running
            force = force_of(actions, info)
            effort += np.where(running, np.abs(force) * dt, 0.0) if force is not None else np.nan
            state = np.asarray(info.get("state", obs), dtype=np.float64)
            np.maximum(max_x, np.where(running, np.abs(state[:, 0]), 0.0), out=max_x)
            theta = np.abs(_wrap(state[:, 2]))
            np.maximum(max_theta, np.where(running, theta, 0.0), out=max_theta)
            run = np.where(theta < UPRIGHT_ANGLE, run + 1, 0)
            newly = running & np.isnan(upright_at) & (run >= hold_steps)
            upright_at[newly] = (lengths[newly] - run[newly] + 1) * dt[newly]
            terminated |= running & term
            truncated |= running & trunc & ~term
            running &= ~(term | trunc)
    finally:
        envs.close()
    return EvaluationResult(
        env_id=env_id,
        seed=seed,
        returns=returns,
        lengths=lengths,
        terminated=terminated,
        truncated=truncated,
        wall_seconds=time.perf_counter() - start,
        control_effort=effort,
        max_abs_x=max_x,
        max_abs_theta=max_theta,
        time_to_upright=upright_at,
    )
