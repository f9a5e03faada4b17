"""The history observation: the last k commanded actions (and past observations) appended.

A plant with actuator latency is not Markov in its bare state: the next few steps are decided by
commands already sent but not yet applied. With ``history_actions=k`` (an
:class:`~cartpole_lab.envs.options.Effects` option) the environments append the last ``k``
commanded actions to the observation, most recent first; with ``history_observations=m`` then
the previous ``m`` observations (a frame stack, for noisy sensors)::

    [obs(t) (4 numbers, 5 for the "trig" swing-up), a(t-1), ..., a(t-k), obs(t-1), ..., obs(t-m)]

Each action is its commanded force divided by ``force_mag``: a discrete action's unit force
(``-1`` / ``+1`` for balance, ``-1`` / ``0`` / ``+1`` for swing-up), a continuous force in
``[-1, 1]``. One number per step rather than a one-hot code: the dynamics are linear in the force,
so the pending force is what a learner needs, in one input per step for every action set (a
one-hot code of the two balance actions would carry the same information in twice the inputs,
and would lose the order of swing-up's ``-F, 0, +F``). Before an episode's first steps the
entries are 0, which is also what the actuator's latency ring holds. The entries are exact (no
sensor noise, no delay): an agent knows what it sent. The past observations are the task's
observations as observed (delayed, noisy); before the episode's first step they repeat its first
observation.

The environments (single and vector) build the entries in their effects pipeline
(:class:`~cartpole_lab.envs.effects.EffectsPipeline`). :class:`HistoryPolicy` builds the
same entries on the policy's side, from its own actions, so that a model trained on the history
observation acts on a plain environment too (``load_policy`` wraps saved models in it from their
metadata, ``docs/environments.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cartpole_lab.errors import ConfigError

METADATA_KEY = "observation"
"""The key of a saved model's metadata that records its observation (``{"history_actions": k, ...}``)."""


def history_bound(unit_forces: Sequence[float] | None) -> float:
    """The largest magnitude of a history entry: 1, or the largest unit force of a discrete task."""
    if unit_forces is None:
        return 1.0
    return max(1.0, *(abs(float(u)) for u in unit_forces))


def extend_space(space: spaces.Box, k: int, unit_forces: Sequence[float] | None, past: int = 0) -> spaces.Box:
    """``space`` followed by ``k`` history entries in ``[-bound, bound]`` and ``past`` copies of ``space``."""
    if k == 0 and past == 0:
        return space
    bound = np.float32(history_bound(unit_forces))
    low = np.concatenate((space.low, np.full(k, -bound, dtype=np.float32), *([space.low] * past)))
    high = np.concatenate((space.high, np.full(k, bound, dtype=np.float32), *([space.high] * past)))
    return spaces.Box(low, high, dtype=np.float32)


def history_layout(base: Sequence[str], k: int, past: int = 0) -> tuple[str, ...]:
    """The names of a history observation's entries, in order.

    ``base`` (the task's, e.g. ``("x", "x_dot", "theta", "theta_dot")``), then ``a(t-1)`` ...
    ``a(t-k)``, then each base name at ``t-1`` ... ``t-past`` (``"x(t-1)"``, ...).
    """
    names = list(base)
    names += [f"a(t-{i})" for i in range(1, k + 1)]
    names += [f"{name}(t-{j})" for j in range(1, past + 1) for name in base]
    return tuple(names)


def observation_metadata(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any] | None:
    """What a saved model records about its observation, ``None`` without a history.

    ``{"history_actions": k, "history_observations": past, "action_values": [...]}``, read from
    the training environment ``gymnasium.make(env_id, **env_kwargs)``: ``action_values[i]`` is
    the history entry of discrete action ``i`` (its unit force; ``None`` for a continuous task).
    A ``cartpole_lab/`` id must be registered first (``cartpole_lab.envs.register_envs()``).
    """
    if not {"history_actions", "history_observations", "effects"} & set(env_kwargs):
        return None
    env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
    try:
        inner = env.unwrapped
        effects = getattr(inner, "effects", None)
        k = int(getattr(effects, "history_actions", 0))
        past = int(getattr(effects, "history_observations", 0))
        task = getattr(inner, "task", None)
    finally:
        env.close()
    if not (k or past):
        return None
    values = None if task is None or task.unit_forces is None else [float(u) for u in task.unit_forces]
    return {"history_actions": k, "history_observations": past, "action_values": values}


class HistoryPolicy:
    """A policy of the history observation, acting on observations with or without the history.

    Observations of the full width ``base_dim + k + past * base_dim`` (an environment with
    ``history_actions=k``, ``history_observations=past``) pass through unchanged. Plain
    observations (``base_dim`` entries) get the history built from this policy's own last ``k``
    actions and the ``past`` observations it saw, exactly as the environment builds it (actions
    most recent first as ``action_values[i]``, 0 before the first steps; observations most
    recent first, the episode's first one before it). Call :meth:`reset` at the start of every
    episode (the evaluation harness does).

    Parameters
    ----------
    policy : Policy
        The policy trained on the history observation (a discrete-action policy).
    k : int
        Action-history length (``history_actions``).
    action_values : sequence of float
        The history entry of each discrete action (the task's unit forces, ``(-1, 1)`` for balance).
    base_dim : int
        Width of the plain observation (4).
    past : int
        Observation-history length (``history_observations``).
    """

    def __init__(
        self,
        policy: Any,
        k: int,
        action_values: Sequence[float] = (-1.0, 1.0),
        base_dim: int = 4,
        past: int = 0,
    ) -> None:
        for option, value in (("history_actions", k), ("history_observations", past)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{option}: expected a non-negative integer, got {value!r}")
        if k == 0 and past == 0:
            raise ConfigError("history_actions, history_observations: expected at least one history")
        self.policy = policy
        self.k = k
        self.past = past
        self.values = np.asarray(action_values, dtype=np.float64)
        self.base_dim = int(base_dim)
        self.width = self.base_dim * (1 + past) + k
        self.name = getattr(policy, "name", "policy")
        self._episodes = 0
        self.reset(1)

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes with an empty history."""
        self._history = np.zeros((int(n), self.k))
        self._past: np.ndarray | None = None
        if hasattr(self.policy, "reset"):
            self.policy.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(N,)`` for plain observations ``(N, base_dim)`` or full ones ``(N, width)``."""
        o = np.asarray(obs)
        width = o.shape[1] if o.ndim == 2 else -1
        if width == self.width:
            return np.asarray(self.policy.act_batch(o))
        if width != self.base_dim:
            raise ConfigError(
                f"obs: expected {self.base_dim} entries (the plain observation) or {self.width} (with "
                f"history_actions={self.k}, history_observations={self.past}), got shape {o.shape}"
            )
        n, d = o.shape
        if self._history.shape[0] != n:
            self.reset(n)
        o32 = o.astype(np.float32)
        parts = [o32, self._history.astype(np.float32)]
        past = self._past
        if self.past:
            if past is None:  # the episode's first observation stands for the ones before it
                past = self._past = np.repeat(o32[None], self.past, axis=0)
            parts.append(past.transpose(1, 0, 2).reshape(n, self.past * d))
        actions = np.asarray(self.policy.act_batch(np.concatenate(parts, axis=1)))
        if self.k:
            self._history[:, 1:] = self._history[:, :-1]
            self._history[:, 0] = self.values[actions]
        if past is not None:
            past[1:] = past[:-1]
            past[0] = o32
        return actions

    def act(self, obs: np.ndarray) -> int:
        """Action for one observation."""
        return int(self.act_batch(np.asarray(obs)[None, :])[0])


def wrap_saved_policy(policy: Any, meta: Mapping[str, Any]) -> Any:
    """``policy`` wrapped in :class:`HistoryPolicy` when its metadata records a history."""
    obs = meta.get(METADATA_KEY)
    if not isinstance(obs, Mapping):
        return policy
    k, past = int(obs.get("history_actions") or 0), int(obs.get("history_observations") or 0)
    if not (k or past):
        return policy
    values = obs.get("action_values") or (-1.0, 1.0)
    sizes = getattr(policy, "sizes", None)
    width = int(sizes[0]) if sizes else int(np.shape(policy.weights)[0])
    return HistoryPolicy(policy, k, values, base_dim=(width - k) // (1 + past), past=past)
