"""The evaluation harness: run a policy over many seeded episodes at once in a vector env."""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv
from gymnasium.vector import SyncVectorEnv

from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.envs.vector import CartPoleLabVectorEnv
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
    return evaluate_policies([policy], env_id, episodes, seed, **env_options)[0]


def evaluate_policies(
    policies: Sequence[Policy],
    env_id: str = "CartPole-v1",
    episodes: int = 100,
    seed: int = 0,
    **env_options: Any,
) -> list[EvaluationResult]:
    """:func:`evaluate` of each of ``policies`` on the same episodes, stepped together.

    The results are those of ``[evaluate(p, env_id, episodes, seed, **env_options) for p in
    policies]``, bit for bit, for a fraction of the cost: one vector environment of
    ``len(policies) * episodes`` sub-environments, block ``j`` for policy ``j``, each block
    starting the episodes that ``reset(seed=seed)`` of ``episodes`` sub-environments starts (the
    environment's step is elementwise over sub-environments, and each policy acts on its own
    block). That needs an env whose reset can be given per sub-environment: the cartpole_lab envs
    (one seed per sub-environment), Gymnasium's ``CartPole-v1`` (its batched start state) and
    synchronous vector envs; any other env evaluates the policies one after the other.
    ``wall_seconds`` is the time of the whole call.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes <= 0:
        raise ConfigError(f"episodes: expected a positive integer, got {episodes!r}")
    env_id = resolve_env_id(env_id)
    count = len(policies)
    if count == 0:
        return []
    envs = _make_vec(env_id, episodes * count, env_options)
    if count > 1 and not _resets_per_block(envs):
        envs.close()
        return [
            result
            for p in policies
            for result in evaluate_policies([p], env_id, episodes, seed, **env_options)
        ]
    start = time.perf_counter()
    try:
        fitted = [fit_policy(p, envs) for p in _own_objects(policies)]
        obs, info = _reset_blocks(envs, env_id, episodes, count, seed, env_options)
        for p in fitted:
            if hasattr(p, "reset"):
                p.reset(episodes)
        n = episodes * count
        blocks = [slice(j * episodes, (j + 1) * episodes) for j in range(count)]
        force_of = _ForceOf(envs)
        dt = info["params"]["dt"] if "dt" in info.get("params", {}) else _env_attr(envs, ("dt", "tau"))
        dt = np.broadcast_to(np.asarray(0.02 if dt is None else dt, dtype=np.float64), (n,))
        hold_steps = np.ceil(UPRIGHT_HOLD / dt - 1e-9).astype(np.int64)

        returns = np.zeros(n)
        lengths = np.zeros(n, dtype=np.int64)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        effort = np.zeros(n)
        state = np.asarray(info.get("state", obs), dtype=np.float64)
        max_x = np.abs(state[:, 0])
        theta = np.abs(_wrap(state[:, 2]))
        max_theta = theta.copy()
        run = (theta < UPRIGHT_ANGLE).astype(np.int64)  # consecutive upright states, reset included
        upright_at = np.full(n, np.nan)
        running = np.ones(n, dtype=bool)
        while running.any():
            if count == 1:
                actions = np.asarray(fitted[0].act_batch(obs))
            else:
                per_block = [np.asarray(p.act_batch(obs[b])) for p, b in zip(fitted, blocks, strict=True)]
                actions = np.concatenate(per_block)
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
    wall = time.perf_counter() - start
    return [
        EvaluationResult(
            env_id=env_id,
            seed=seed,
            returns=returns[b].copy(),
            lengths=lengths[b].copy(),
            terminated=terminated[b].copy(),
            truncated=truncated[b].copy(),
            wall_seconds=wall,
            control_effort=effort[b].copy(),
            max_abs_x=max_x[b].copy(),
            max_abs_theta=max_theta[b].copy(),
            time_to_upright=upright_at[b].copy(),
        )
        for b in blocks
    ]


def _own_objects(policies: Sequence[Policy]) -> list[Policy]:
    """``policies`` with a copy of a stateful one (``reset``) that appears more than once, so that
    each block's policy keeps its own state."""
    seen: set[int] = set()
    out = []
    for policy in policies:
        if id(policy) in seen and hasattr(policy, "reset"):
            policy = copy.deepcopy(policy)
        seen.add(id(policy))
        out.append(policy)
    return out


def _make_vec(env_id: str, num_envs: int, env_options: dict[str, Any]) -> Any:
    """The batched vector env of ``env_id`` where it has one, else a synchronous one."""
    try:
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_options)
    except gym.error.Error:
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", **env_options)


def _resets_per_block(envs: Any) -> bool:
    """Whether :func:`_reset_blocks` can start the same episodes in every block of ``envs``."""
    return isinstance(envs, SyncVectorEnv | CartPoleLabVectorEnv | CartPoleVectorEnv)


def _reset_blocks(
    envs: Any, env_id: str, episodes: int, count: int, seed: int, env_options: dict[str, Any]
) -> tuple[np.ndarray, dict[str, Any]]:
    """Reset ``envs`` so that each of its ``count`` blocks starts the episodes of ``reset(seed=seed)``
    on ``episodes`` sub-environments."""
    if count == 1:
        obs, info = envs.reset(seed=seed)
        return obs, info
    if isinstance(envs, CartPoleVectorEnv):  # one generator for the batch: copy an N-env start state
        single = _make_vec(env_id, episodes, env_options)
        try:
            single.reset(seed=seed)
            first = np.asarray(single.unwrapped.state)
        finally:
            single.close()
        _, info = envs.reset(seed=seed)
        state = np.tile(first, (1, count))
        batched: Any = envs  # Gymnasium types the attribute as None before the first reset
        batched.state = state
        return state.T.astype(np.float32), info
    # a generator per sub-env (seed + i), as reset(seed=seed) seeds them
    obs, info = envs.reset(seed=[seed + i for i in range(episodes)] * count)
    return obs, info
