"""A policy wrapper that remembers the last observations it was shown (for checks on env runs)."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError


class ObservationRecorder:
    """Pass-through policy keeping the observation batches of the last ``keep`` steps.

    Wrap a policy before :func:`cartpole_lab.evaluate` to check, for instance, that the pole was
    upright over the last steps of every episode: ``np.stack(recorder.last)`` has shape
    ``(keep, N, obs_dim)``. Since ``evaluate`` keeps stepping episodes that have ended until the
    slowest one ends, the recorded steps are those of the last steps of the run, which are the
    last steps of every episode when all episodes reach the same time limit.

    Parameters
    ----------
    policy : Policy
        The policy that acts.
    keep : int
        Number of steps to remember.
    """

    def __init__(self, policy: Any, keep: int = 100) -> None:
        if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
            raise ConfigError(f"keep: expected a positive integer, got {keep!r}")
        self.policy = policy
        self.keep = keep
        self.name = getattr(policy, "name", "policy")
        self._last: deque[np.ndarray] = deque(maxlen=keep)

    @property
    def last(self) -> list[np.ndarray]:
        """The remembered observation batches, oldest first."""
        return list(self._last)

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes: forget the observations and reset the wrapped policy."""
        self._last.clear()
        if hasattr(self.policy, "reset"):
            self.policy.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Remember ``obs`` and return the wrapped policy's actions."""
        self._last.append(np.array(obs, dtype=np.float64))
        actions: np.ndarray = self.policy.act_batch(obs)
        return actions

    def act(self, obs: np.ndarray) -> Any:
        """Action for one observation (not recorded)."""
        return self.policy.act(obs)
