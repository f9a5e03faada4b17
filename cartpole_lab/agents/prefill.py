"""Teacher episodes for the hybrids: run any policy for N episodes and keep every transition.

The episodes run side by side in one vector environment (like :func:`cartpole_lab.evaluate`) and
come back in episode order, ready to be written into a replay memory. Time-limit truncation is kept
apart from termination: a good teacher's episodes end by truncation at the time limit, and storing
those as terminal would cut the value target exactly where the teacher is best.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from cartpole_lab.controllers.base import Policy
from cartpole_lab.errors import ConfigError
from cartpole_lab.policies import fit_policy


@dataclass
class TeacherEpisodes:
    """Transitions of ``episodes`` teacher episodes, concatenated in episode order.

    Attributes
    ----------
    obs, next_obs : numpy.ndarray
        ``(T, obs_dim)`` float32.
    actions : numpy.ndarray
        ``(T,)`` int64 on a discrete action space; ``(T, action_dim)`` float32 (the forces) on a
        continuous one.
    rewards : numpy.ndarray
        ``(T,)`` float32, the environment's reward (what the agent learns from).
    terminated, truncated : numpy.ndarray
        ``(T,)`` bool: true termination, and time-limit truncation.
    lengths : numpy.ndarray
        Length of each episode.
    returns : numpy.ndarray
        Each episode's return on the original reward.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    lengths: np.ndarray
    returns: np.ndarray

    @property
    def steps(self) -> int:
        """Environment steps the teacher took (charged to the hybrid)."""
        return int(self.lengths.sum())


class _VecStep(NamedTuple):
    """One step of the vector environment: a row per teacher episode."""

    alive: np.ndarray  # the episode was still running at this step (the row is a real transition)
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray  # time limit only (a step that also terminated counts as terminated)


def _make_vec(env_id: str, n: int, env_kwargs: dict[str, Any]) -> gym.vector.VectorEnv:
    try:
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **env_kwargs)
    except (gym.error.Error, ValueError, TypeError):
        return gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **env_kwargs)


def collect_teacher_episodes(
    teacher: Policy,
    env_id: str = "cartpole_lab/Balance-v0",
    episodes: int = 50,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> TeacherEpisodes:
    """Run ``teacher`` for ``episodes`` episodes (episode ``i`` reset with seed ``seed + i``).

    The teacher is copied first, so a stateful teacher shared between seeds stays untouched. A
    controller's adapter is re-made for the env's actions; a teacher that cannot act on the env
    raises :class:`~cartpole_lab.policies.PolicyMismatchError`.
    """
    if episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    envs = _make_vec(env_id, episodes, dict(env_kwargs or {}))
    steps: list[_VecStep] = []
    try:
        teacher = copy.deepcopy(
            fit_policy(teacher, envs)
        )  # a controller adapts, a mismatched model is refused
        obs, _ = envs.reset(seed=seed)
        if hasattr(teacher, "reset"):
            teacher.reset(episodes)
        running = np.ones(episodes, dtype=bool)
        returns = np.zeros(episodes)
        space = envs.single_action_space
        box = space if isinstance(space, gym.spaces.Box) else None
        action_dtype: Any = np.float32 if box is not None else np.int64
        while running.any():
            actions = np.asarray(teacher.act_batch(obs)).astype(action_dtype)
            if box is not None:  # what the env applies (a Box env clips too): the transition's action
                actions = np.clip(actions.reshape(episodes, *box.shape), box.low, box.high)
            next_obs, reward, term, trunc, info = envs.step(actions)
            original = np.asarray(info.get("original_reward", reward), dtype=np.float64)
            returns += np.where(running, original, 0.0)
            steps.append(_VecStep(running.copy(), obs, actions, reward, next_obs, term, trunc & ~term))
            running &= ~(term | trunc)
            obs = next_obs
    finally:
        envs.close()
    alive = np.stack([s.alive for s in steps], axis=1)  # (episodes, T): step t of episode i happened
    lengths = alive.sum(axis=1)

    def episode_major(name: str, dtype: Any) -> np.ndarray:
        arr = np.stack([np.asarray(getattr(s, name)) for s in steps], axis=1)  # (episodes, T, ...)
        kept: np.ndarray = arr[alive].astype(dtype)  # boolean mask keeps episode order, then time order
        return kept

    return TeacherEpisodes(
        obs=episode_major("obs", np.float32),
        actions=episode_major("actions", action_dtype),
        rewards=episode_major("rewards", np.float32),
        next_obs=episode_major("next_obs", np.float32),
        terminated=episode_major("terminated", bool),
        truncated=episode_major("truncated", bool),
        lengths=lengths.astype(np.int64),
        returns=returns,
    )


MIRROR_STATE_SIZE = 4
"""The cart-pole state ``(x, x_dot, theta, theta_dot)``: what :func:`mirror_episodes` negates."""


def mirror_episodes(data: TeacherEpisodes, n_actions: int) -> TeacherEpisodes:
    """The teacher's episodes reflected through the cart-pole's left-right symmetry.

    Negating the state ``(x, x_dot, theta, theta_dot)`` and reversing a discrete action
    (``n_actions - 1 - a``: push left for push right) maps a trajectory of the plant onto another
    trajectory of it with the same rewards and ends, so the mirrored transitions are demonstrations
    the teacher did not have to run. Only the bare 4-entry state is mirrored: an observation with
    more entries (a history of actions, whose encoding this does not know) is refused.

    Raises
    ------
    ConfigError
        Observations that are not the 4-entry state, or actions that are not discrete indices
        in ``range(n_actions)``.
    """
    if data.obs.ndim != 2 or data.obs.shape[1] != MIRROR_STATE_SIZE:
        raise ConfigError(
            f"demo_mirror: needs the bare {MIRROR_STATE_SIZE}-entry cart-pole state, "
            f"got observations of shape {data.obs.shape[1:]}"
        )
    actions = np.asarray(data.actions)
    if actions.ndim != 1 or not np.issubdtype(actions.dtype, np.integer):
        raise ConfigError("demo_mirror: needs discrete actions (one index per step)")
    if actions.size and (actions.min() < 0 or actions.max() >= n_actions):
        raise ConfigError(f"demo_mirror: actions outside range({n_actions})")
    return TeacherEpisodes(
        obs=-data.obs,
        actions=(n_actions - 1 - actions).astype(actions.dtype),
        rewards=data.rewards.copy(),
        next_obs=-data.next_obs,
        terminated=data.terminated.copy(),
        truncated=data.truncated.copy(),
        lengths=data.lengths.copy(),
        returns=data.returns.copy(),
    )


def with_mirror(data: TeacherEpisodes, n_actions: int) -> TeacherEpisodes:
    """``data`` followed by :func:`mirror_episodes` of it (twice the episodes, in that order)."""
    mirror = mirror_episodes(data, n_actions)
    fields = [f.name for f in dataclasses.fields(TeacherEpisodes)]
    return TeacherEpisodes(*(np.concatenate([getattr(data, f), getattr(mirror, f)]) for f in fields))
