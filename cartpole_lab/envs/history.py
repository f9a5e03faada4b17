"""The action-history observation: the last k commanded actions appended to the observation.

A plant with actuator latency is not Markov in its bare state: the next few steps are decided by
commands already sent but not yet applied. With ``history_actions=k`` (an
:class:`~cartpole_lab.envs.options.Effects` option) the environments append the last ``k``
commanded actions to the observation, most recent first::

    [obs of the task (4 numbers, 5 for the "trig" swing-up) , a(t-1), a(t-2), ..., a(t-k)]

Each action is its commanded force divided by ``force_mag``: a discrete action's unit force
(``-1`` / ``+1`` for balance, ``-1`` / ``0`` / ``+1`` for swing-up), a continuous force in
``[-1, 1]``. One number per step rather than a one-hot code: the dynamics are linear in the force,
so the pending force is what a learner needs, in one input per step for every action set (a
one-hot code of the two balance actions would carry the same information in twice the inputs,
and would lose the order of swing-up's ``-F, 0, +F``). Before an episode's first steps the
entries are 0, which is also what the actuator's latency ring holds. The entries are exact (no
sensor noise, no delay): an agent knows what it sent.

The environments (single and vector) build the entries in their effects pipeline
(:class:`~cartpole_lab.envs.effects.EffectsPipeline`). :class:`ActionHistoryPolicy` builds the
same entries on the policy's side, from its own actions, so that a model trained on the history
observation acts on a plain environment too (``load_policy`` wraps saved models in it from their
metadata, ``docs/environments.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

METADATA_KEY = "observation"
"""The key of a saved model's metadata that records its observation (``{"history_actions": k, ...}``)."""


def history_bound(unit_forces: Sequence[float] | None) -> float:
    """The largest magnitude of a history entry: 1, or the largest unit force of a discrete task."""
    if unit_forces is None:
        return 1.0
    return max(1.0, *(abs(float(u)) for u in unit_forces))


def extend_space(space: spaces.Box, k: int, unit_forces: Sequence[float] | None) -> spaces.Box:
    """The observation space ``space`` followed by ``k`` history entries in ``[-bound, bound]``."""
    if k == 0:
        return space
    bound = np.float32(history_bound(unit_forces))
    low = np.concatenate((space.low, np.full(k, -bound, dtype=np.float32)))
    high = np.concatenate((space.high, np.full(k, bound, dtype=np.float32)))
    return spaces.Box(low, high, dtype=np.float32)


def observation_metadata(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any] | None:
    """What a saved model records about its observation, ``None`` without a history.

    ``{"history_actions": k, "action_values": [...]}``, read from the training environment
    ``gymnasium.make(env_id, **env_kwargs)``: ``k`` its ``history_actions``, ``action_values[i]``
    the history entry of discrete action ``i`` (its unit force; ``None`` for a continuous task).
    """
    if "history_actions" not in env_kwargs and "effects" not in env_kwargs:
        return None
    import gymnasium as gym

    import cartpole_lab.envs  # noqa: F401  (registers the environments)

    env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
    try:
        inner = env.unwrapped
        k = int(getattr(getattr(inner, "effects", None), "history_actions", 0))
        task = getattr(inner, "task", None)
    finally:
        env.close()
    if not k:
        return None
    values = None if task is None or task.unit_forces is None else [float(u) for u in task.unit_forces]
    return {"history_actions": k, "action_values": values}


class ActionHistoryPolicy:
    """A policy of the history observation, acting on observations with or without the history.

    Observations of ``base_dim + k`` entries (an environment with ``history_actions=k``) pass
    through unchanged. Observations of ``base_dim`` entries (a plain environment) get the history
    appended from this policy's own last ``k`` actions, exactly as the environment would build it
    (most recent first, action ``i`` as ``action_values[i]``, 0 before the first steps). Call
    :meth:`reset` at the start of every episode (the evaluation harness does).

    Parameters
    ----------
    policy : Policy
        The policy trained on the history observation (a discrete-action policy).
    k : int
        History length.
    action_values : sequence of float
        The history entry of each discrete action (the task's unit forces, ``(-1, 1)`` for balance).
    base_dim : int
        Width of the plain observation (4).
    """

    def __init__(
        self, policy: Any, k: int, action_values: Sequence[float] = (-1.0, 1.0), base_dim: int = 4
    ) -> None:
        if isinstance(k, bool) or not isinstance(k, int) or k <= 0:
            raise ValueError(f"history_actions: expected a positive integer, got {k!r}")
        self.policy = policy
        self.k = k
        self.values = np.asarray(action_values, dtype=np.float64)
        self.base_dim = int(base_dim)
        self.name = getattr(policy, "name", "policy")
        self._history = np.zeros((1, k))

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes with an empty (zero) history."""
        self._history = np.zeros((int(n), self.k))
        if hasattr(self.policy, "reset"):
            self.policy.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(N,)`` for observations ``(N, base_dim)`` or ``(N, base_dim + k)``."""
        o = np.asarray(obs)
        width = o.shape[1] if o.ndim == 2 else -1
        if width == self.base_dim + self.k:
            return self.policy.act_batch(o)
        if width != self.base_dim:
            raise ValueError(
                f"obs: expected {self.base_dim} entries (the plain observation) or {self.base_dim + self.k} "
                f"(with history_actions={self.k}), got shape {o.shape}"
            )
        if self._history.shape[0] != len(o):
            self._history = np.zeros((len(o), self.k))
        full = np.concatenate((o.astype(np.float32), self._history.astype(np.float32)), axis=1)
        actions = np.asarray(self.policy.act_batch(full))
        self._history[:, 1:] = self._history[:, :-1]
        self._history[:, 0] = self.values[actions]
        return actions

    def act(self, obs: np.ndarray) -> int:
        """Action for one observation."""
        return int(self.act_batch(np.asarray(obs)[None, :])[0])


def wrap_saved_policy(policy: Any, meta: Mapping[str, Any]) -> Any:
    """``policy`` wrapped in :class:`ActionHistoryPolicy` when its metadata records a history."""
    obs = meta.get(METADATA_KEY)
    if not isinstance(obs, Mapping) or not obs.get("history_actions"):
        return policy
    k = int(obs["history_actions"])
    values = obs.get("action_values") or (-1.0, 1.0)
    sizes = getattr(policy, "sizes", None)
    width = int(sizes[0]) if sizes else int(np.shape(getattr(policy, "weights", np.zeros((4 + k, 2))))[0])
    return ActionHistoryPolicy(policy, k, values, base_dim=width - k)
