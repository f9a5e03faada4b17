"""n-step returns: each seed's window of pending steps, turned into transitions as they complete.

A one-step transition ``(s_t, a_t, r_t, s_{t+1})`` becomes, with ``n`` steps,
``(s_t, a_t, R, s_{t+k}, terminal, k)`` with ``R = sum_{i<k} gamma^i r_{t+i}`` and ``k = n``, or
fewer when the episode ends inside the window. The target then bootstraps with ``gamma^k``:
``R + gamma^k (1 - terminal) Q(s_{t+k}, .)``. A termination inside the window sets ``terminal``
(no bootstrap); a time-limit truncation ends the window but bootstraps from the last state.

:class:`NStepWindow` is the per-seed ring of the last ``n - 1`` steps the training loop keeps;
:func:`store_n_steps` passes one step of every training seed through its window into its replay
memory; :func:`n_step_transitions` applies the same window to recorded episodes (a teacher's prefill).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cartpole_lab.agents.replay import ReplayBuffers


@dataclass(frozen=True)
class NStepTransition:
    """One stored transition of an n-step window (``steps``: the rewards summed, ``k``)."""

    obs: np.ndarray
    action: int
    reward: float
    next_obs: np.ndarray
    terminal: bool
    demo: bool
    steps: int


def discounted_sum(rewards: list[float], gamma: float) -> float:
    """``sum_i gamma^i r_i`` in float64, in order (the reference computes it the same way)."""
    return sum(gamma**i * r for i, r in enumerate(rewards))


class NStepWindow:
    """The pending steps of one seed (at most ``n``), emitted as n-step transitions.

    Parameters
    ----------
    n : int
        Steps per transition (``n_step``), at least 1 (1: every step is emitted at once).
    gamma : float
        Discount of the summed rewards.
    """

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError(f"n: expected at least 1, got {n}")
        self.n, self.gamma = int(n), float(gamma)
        self.pending: deque[tuple[np.ndarray, int, float, bool]] = deque()

    def push(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
        ended: bool,
        demo: bool = False,
    ) -> list[NStepTransition]:
        """Add one step; return the transitions it completes, oldest first.

        ``terminal``: the stored terminal flag of this step (no bootstrap); ``ended``: the episode
        ended here (terminated or truncated). At an episode's end every pending step is emitted
        with ``next_obs`` as its last state and the window is empty again.
        """
        self.pending.append((obs, int(action), float(reward), bool(demo)))
        out: list[NStepTransition] = []
        if terminal or ended:
            while self.pending:
                out.append(self._emit(next_obs, terminal))
                self.pending.popleft()
        elif len(self.pending) == self.n:
            out.append(self._emit(next_obs, False))
            self.pending.popleft()
        return out

    def _emit(self, next_obs: np.ndarray, terminal: bool) -> NStepTransition:
        first_obs, action, _, demo = self.pending[0]
        rewards = [r for _, _, r, _ in self.pending]
        return NStepTransition(
            first_obs, action, discounted_sum(rewards, self.gamma), next_obs, terminal, demo, len(rewards)
        )


def stack_transitions(items: list[NStepTransition]) -> tuple[np.ndarray, ...]:
    """Arrays ``(obs, actions, rewards, next_obs, terminal, demo, steps)`` of ``items``, in order."""
    return (
        np.stack([t.obs for t in items]).astype(np.float32),
        np.array([t.action for t in items], dtype=np.int64),
        np.array([t.reward for t in items], dtype=np.float32),
        np.stack([t.next_obs for t in items]).astype(np.float32),
        np.array([t.terminal for t in items], dtype=np.float32),
        np.array([t.demo for t in items], dtype=bool),
        np.array([t.steps for t in items], dtype=np.float32),
    )


def store_n_steps(
    buffers: ReplayBuffers,
    windows: Sequence[tuple[int, NStepWindow]],
    obs: np.ndarray,
    actions: Sequence[int],
    rewards: Sequence[float],
    next_obs: Sequence[np.ndarray],
    terminal: Sequence[bool] | np.ndarray,
    ended: Sequence[bool] | np.ndarray,
    demo: Sequence[bool],
) -> None:
    """One step of each seed (``windows``: its memory slot and window, in the order of the arrays)
    into its window; the transitions it completes into the seed's memory, oldest first."""
    for row, (slot, window) in enumerate(windows):
        done = window.push(
            obs[row],
            actions[row],
            rewards[row],
            np.asarray(next_obs[row], dtype=np.float32),
            bool(terminal[row]),
            bool(ended[row]),
            bool(demo[row]),
        )
        if done:
            o, a, r, o2, term, is_demo, counts = stack_transitions(done)
            buffers.extend(slot, o, a, r, o2, term, demo=is_demo, steps=counts)


def n_step_transitions(
    obs: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_obs: np.ndarray,
    terminal: np.ndarray,
    ended: np.ndarray,
    n: int,
    gamma: float,
) -> tuple[np.ndarray, ...]:
    """Recorded one-step transitions (consecutive episodes, each ending where ``ended``) as n-step
    ones: arrays ``(obs, actions, rewards, next_obs, terminal, demo, steps)`` (demo all False)."""
    window = NStepWindow(n, gamma)
    items: list[NStepTransition] = []
    for t in range(len(actions)):
        items += window.push(
            obs[t], int(actions[t]), float(rewards[t]), next_obs[t], bool(terminal[t]), bool(ended[t])
        )
    if window.pending:
        raise ValueError("ended: the last recorded episode does not end")
    return stack_transitions(items)
