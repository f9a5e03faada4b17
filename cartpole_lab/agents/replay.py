"""Replay memories: preallocated numpy ring buffers, one per seed, sampled in one vectorised gather.

:class:`ReplayBuffers` holds ``K`` independent ring buffers in arrays of shape ``(K, capacity, ...)``
(for a single seed, K = 1). Each seed draws its minibatch indices from its own
``numpy.random.Generator``; the transitions of all seeds are then gathered with one
fancy-indexing operation (all fields of a transition sit side by side in one float32 array). An
optional *demo* buffer (same layout) keeps a teacher's transitions permanently, and a fixed part
of each minibatch can be drawn from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cartpole_lab.errors import ConfigError


@dataclass
class Batch:
    """A minibatch for ``K`` seeds: arrays of shape ``(K, B, ...)``."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminal: np.ndarray
    demo: np.ndarray

    def of_seed(self, k: int) -> Batch:
        """The minibatch of seed ``k`` alone: arrays of shape ``(B, ...)``."""
        return Batch(*(getattr(self, f.name)[k] for f in dataclasses.fields(self)))

    def placed_at(self, rows: Sequence[int], count: int) -> Batch:
        """This minibatch's seeds at ``rows`` of a minibatch for ``count`` seeds, zeros elsewhere
        (the rows that sit out an update, whose gradient step is masked away)."""
        if len(rows) == count:
            return self
        full = []
        for f in dataclasses.fields(self):
            arr = getattr(self, f.name)
            out = np.zeros((count, *arr.shape[1:]), dtype=arr.dtype)
            out[list(rows)] = arr
            full.append(out)
        return Batch(*full)


class _Ring:
    """``K`` ring buffers of one capacity (the storage of :class:`ReplayBuffers`).

    Every field of a transition lives in one float32 array ``data`` of shape ``(K, capacity, W)``
    (``obs``, ``next_obs``, then action, reward, terminal flag and demo flag, each exact in
    float32), so a minibatch is one gather (``np.take`` of rows) instead of one per field; ``obs``,
    ``actions``, ... are views of its columns.
    """

    def __init__(self, n: int, capacity: int, obs_dim: int) -> None:
        self.capacity = int(capacity)
        d = int(obs_dim)
        self.obs_dim = d
        self.data = np.zeros((n, self.capacity, 2 * d + 4), dtype=np.float32)
        self.obs = self.data[..., :d]
        self.next_obs = self.data[..., d : 2 * d]
        self.actions = self.data[..., 2 * d]
        self.rewards = self.data[..., 2 * d + 1]
        self.terminal = self.data[..., 2 * d + 2]
        self.demo = self.data[..., 2 * d + 3]
        self.pos = np.zeros(n, dtype=np.int64)
        self.size = np.zeros(n, dtype=np.int64)

    def add(
        self,
        slots: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminal: np.ndarray,
        demo: np.ndarray | bool,
    ) -> None:
        pos = self.pos[slots]
        self.obs[slots, pos] = obs
        self.next_obs[slots, pos] = next_obs
        self.actions[slots, pos] = actions
        self.rewards[slots, pos] = rewards
        self.terminal[slots, pos] = terminal
        self.demo[slots, pos] = demo
        self.pos[slots] = (pos + 1) % self.capacity
        self.size[slots] = np.minimum(self.size[slots] + 1, self.capacity)

    def extend(
        self,
        slot: int,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminal: np.ndarray,
        demo: np.ndarray,
    ) -> None:
        n = len(actions)
        if n == 0:
            return
        if n > self.capacity:  # only the newest ``capacity`` survive, as with one-by-one adds
            skip = n - self.capacity
            self.pos[slot] = (self.pos[slot] + skip) % self.capacity
            obs, actions, rewards = obs[skip:], actions[skip:], rewards[skip:]
            next_obs, terminal, demo = next_obs[skip:], terminal[skip:], demo[skip:]
            n = self.capacity
        idx = (self.pos[slot] + np.arange(n)) % self.capacity
        self.obs[slot, idx] = obs
        self.next_obs[slot, idx] = next_obs
        self.actions[slot, idx] = actions
        self.rewards[slot, idx] = rewards
        self.terminal[slot, idx] = terminal
        self.demo[slot, idx] = demo
        self.pos[slot] = (self.pos[slot] + n) % self.capacity
        self.size[slot] = min(self.size[slot] + n, self.capacity)

    def gather(self, slots: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """The transitions ``idx[k]`` of slot ``slots[k]``: (obs, actions, rewards, next_obs,
        terminal, demo), arrays of shape ``(K, B, ...)`` (actions int64, demo bool)."""
        rows = slots[:, None] * self.capacity + idx  # rows of data seen as (K * capacity, W)
        block = np.take(self.data.reshape(-1, self.data.shape[-1]), rows, axis=0)  # one gather, every field
        d = self.obs_dim
        return (
            block[..., :d],
            block[..., 2 * d].astype(np.int64),
            block[..., 2 * d + 1],
            block[..., d : 2 * d],
            block[..., 2 * d + 2],
            block[..., 2 * d + 3] > 0.5,
        )


class ReplayBuffers:
    """``n`` independent replay memories (one per seed) with optional demo memories.

    Parameters
    ----------
    n : int
        Number of seeds.
    capacity : int
        Capacity of each seed's ordinary replay memory (oldest transitions are overwritten).
    obs_dim : int
        Observation size.
    demo_capacity : int
        Capacity of each seed's demo memory (0: none).
    """

    def __init__(self, n: int, capacity: int, obs_dim: int, demo_capacity: int = 0) -> None:
        if capacity <= 0:
            raise ConfigError(f"capacity: expected a positive integer, got {capacity!r}")
        self.n = int(n)
        self.main = _Ring(n, capacity, obs_dim)
        self.demos = _Ring(n, demo_capacity, obs_dim) if demo_capacity > 0 else None

    def sizes(self) -> np.ndarray:
        """Transitions held in each seed's ordinary memory."""
        return self.main.size.copy()

    def demo_sizes(self) -> np.ndarray:
        """Transitions held in each seed's demo memory."""
        return self.demos.size.copy() if self.demos is not None else np.zeros(self.n, dtype=np.int64)

    def add(
        self,
        slots: np.ndarray,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminal: np.ndarray,
        demo: np.ndarray | bool = False,
    ) -> None:
        """Append one transition to each memory in ``slots`` (arrays with one row per slot)."""
        self.main.add(slots, obs, actions, rewards, next_obs, terminal, demo)

    def extend(
        self,
        slot: int,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminal: np.ndarray,
        *,
        demo: bool,
        to_demo_buffer: bool = False,
    ) -> None:
        """Append a sequence of transitions of seed ``slot`` in order (e.g. a teacher's episodes)."""
        ring = self.demos if to_demo_buffer else self.main
        if ring is None:
            raise ValueError("to_demo_buffer: this ReplayBuffers has no demo memory (demo_capacity=0)")
        flags = np.full(len(actions), demo, dtype=bool)
        ring.extend(slot, obs, actions, rewards, next_obs, terminal, flags)

    def sample(
        self,
        slots: Sequence[int],
        rngs: Sequence[np.random.Generator],
        batch_size: int,
        demo_count: int = 0,
    ) -> Batch:
        """A minibatch for each seed in ``slots``: ``batch_size - demo_count`` transitions drawn
        uniformly with replacement from its memory and ``demo_count`` from its demo memory, using
        that seed's generator (so a seed's draws never depend on the other seeds)."""
        slots_arr = np.asarray(slots, dtype=np.int64)
        n_main = batch_size - demo_count
        idx = np.empty((len(slots_arr), n_main), dtype=np.int64)
        didx = np.empty((len(slots_arr), demo_count), dtype=np.int64) if demo_count else None
        for row, (slot, rng) in enumerate(zip(slots_arr, rngs, strict=True)):
            idx[row] = rng.integers(0, self.main.size[slot], n_main)
            if didx is not None:
                didx[row] = rng.integers(0, self.demos.size[slot], demo_count)  # type: ignore[union-attr]
        parts = self.main.gather(slots_arr, idx)
        if didx is not None:
            dparts = self.demos.gather(slots_arr, didx)  # type: ignore[union-attr]
            parts = tuple(np.concatenate([a, b], axis=1) for a, b in zip(parts, dparts, strict=True))
        return Batch(*parts)

    def sample_demos(
        self, slots: Sequence[int], rngs: Sequence[np.random.Generator], batch_size: int
    ) -> Batch:
        """A minibatch for each seed in ``slots`` drawn from its demo memory alone (pretraining);
        without demo memories, from the ordinary ones (where the prefill put the demos)."""
        if self.demos is None:
            return self.sample(slots, rngs, batch_size)
        slots_arr = np.asarray(slots, dtype=np.int64)
        idx = np.stack(
            [
                rng.integers(0, self.demos.size[slot], batch_size)
                for slot, rng in zip(slots_arr, rngs, strict=True)
            ]
        )
        return Batch(*self.demos.gather(slots_arr, idx))
