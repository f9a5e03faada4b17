"""Per-seed bookkeeping beside a DDQN seed's episodes, behind one small interface the loop calls.

The training loop of :mod:`cartpole_lab.agents.ddqn` asks each of a seed's :class:`EpisodeHook`
objects, at three fixed points: :meth:`~EpisodeHook.start_episode` when an episode starts,
:meth:`~EpisodeHook.step` after every environment step (with the step's ``info``), and
:meth:`~EpisodeHook.episode_fields` when the episode ends: the optional fields of its
:class:`~cartpole_lab.agents.results.EpisodeRecord` that the hook fills. A seed with no hook (the
plain case) records what plain DDQN records. :func:`episode_hooks` says which hooks a seed's
environment needs: today the safety counts (:class:`~cartpole_lab.agents.safety_counts.SafetyCounts`)
when a safety wrapper is on it. A new per-episode measure is a new hook here, not a new branch
in the loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import gymnasium as gym

from cartpole_lab.agents.safety_counts import SafetyCounts


class EpisodeHook(Protocol):
    """What the loop asks of one seed's per-episode bookkeeping."""

    def start_episode(self) -> None:
        """A new training episode starts: reset the episode's counts."""
        ...

    def step(self, info: Mapping[str, Any]) -> None:
        """Count one environment step of the episode (``info``: the step's info dict)."""
        ...

    def episode_fields(self) -> dict[str, Any]:
        """The :class:`~cartpole_lab.agents.results.EpisodeRecord` fields of the episode just ended."""
        ...


def episode_hooks(env: gym.Env[Any, Any]) -> list[EpisodeHook]:
    """The hooks a seed training on ``env`` needs (none for a plain environment)."""
    hooks: list[EpisodeHook] = []
    if (safety := SafetyCounts.of(env)) is not None:
        hooks.append(safety)
    return hooks
