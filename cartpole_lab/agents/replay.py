"""Replay memories: preallocated numpy ring buffers, one per seed, sampled in one vectorised gather.

:class:`ReplayBuffers` holds ``K`` independent ring buffers in arrays of shape ``(K, capacity, ...)``
(for a single seed, K = 1). Each seed draws its minibatch indices from its own
``numpy.random.Generator``; the transitions of all seeds are then gathered with one
fancy-indexing operation (all fields of a transition sit side by side in one float32 array). An
optional *demo* buffer (same layout) keeps a teacher's transitions permanently, and a fixed part
of each minibatch can be drawn from it. An optional *terminal reserve* (``terminal_capacity``) is a
second region of each seed's memory that holds its terminal transitions (failures) alone, so the
non-terminal steps of a good policy never overwrite them, and a fixed part of each minibatch is
drawn from it (DDQN's ``terminal_reserve``, ``terminal_fraction``). Each transition also records
the rewards it sums (``steps``: 1, or up to ``n_step`` for n-step returns).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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
    steps: np.ndarray | None = None
    """The rewards each transition sums (n-step returns: its target bootstraps with ``gamma**steps``);
    ``None``: one-step transitions (the memories always fill it)."""

    def of_seed(self, k: int) -> Batch:
        """The minibatch of seed ``k`` alone: arrays of shape ``(B, ...)``."""
        rows: dict[str, Any] = {f.name: _row(getattr(self, f.name), k) for f in dataclasses.fields(self)}
        return Batch(**rows)

    def placed_at(self, rows: Sequence[int], count: int) -> Batch:
        """This minibatch's seeds at ``rows`` of a minibatch for ``count`` seeds, zeros elsewhere
        (the rows that sit out an update, whose gradient step is masked away)."""
        if len(rows) == count:
            return self
        full: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            arr = getattr(self, f.name)
            if arr is not None:
                out = np.zeros((count, *arr.shape[1:]), dtype=arr.dtype)
                out[list(rows)] = arr
                arr = out
            full[f.name] = arr
        return Batch(**full)


def _row(arr: np.ndarray | None, k: int) -> np.ndarray | None:
    return None if arr is None else arr[k]


class _Ring:
    """``K`` ring buffers of one capacity (the storage of :class:`ReplayBuffers`).

    Every field of a transition lives in one float32 array ``data`` of shape ``(K, rows, W)``
    (``obs``, ``next_obs``, then action, reward, terminal flag, demo flag and steps, each exact in
    float32), so a minibatch is one gather (``np.take`` of rows) instead of one per field; ``obs``,
    ``actions``, ... are views of its columns. The first ``capacity`` rows of a slot are its
    ring; with ``reserve`` rows more, those are a second ring (``rpos``, ``rsize``) that a caller
    fills with the transitions it routes there (the terminal reserve).
    """

    def __init__(self, n: int, capacity: int, obs_dim: int, reserve: int = 0) -> None:
        self.capacity = int(capacity)
        self.reserve = int(reserve)
        self.rows = self.capacity + self.reserve
        d = int(obs_dim)
        self.obs_dim = d
        self.data = np.zeros((n, self.rows, 2 * d + 5), dtype=np.float32)
        self.obs = self.data[..., :d]
        self.next_obs = self.data[..., d : 2 * d]
        self.actions = self.data[..., 2 * d]
        self.rewards = self.data[..., 2 * d + 1]
        self.terminal = self.data[..., 2 * d + 2]
        self.demo = self.data[..., 2 * d + 3]
        self.steps = self.data[..., 2 * d + 4]
        self.steps[:] = 1.0
        self.pos = np.zeros(n, dtype=np.int64)
        self.size = np.zeros(n, dtype=np.int64)
        self.rpos = np.zeros(n, dtype=np.int64)
        self.rsize = np.zeros(n, dtype=np.int64)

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
        steps: np.ndarray | None = None,
        reserved: bool = False,
    ) -> None:
        """Append transitions of ``slot`` in order (``reserved``: to its reserve ring)."""
        n = len(actions)
        if n == 0:
            return
        pos, size = (self.rpos, self.rsize) if reserved else (self.pos, self.size)
        capacity, offset = (self.reserve, self.capacity) if reserved else (self.capacity, 0)
        counts = np.ones(n, dtype=np.float32) if steps is None else steps
        demo = np.broadcast_to(np.asarray(demo, dtype=bool), (n,))
        if n > capacity:  # only the newest ``capacity`` survive, as with one-by-one adds
            skip = n - capacity
            pos[slot] = (pos[slot] + skip) % capacity
            obs, actions, rewards = obs[skip:], actions[skip:], rewards[skip:]
            next_obs, terminal, demo, counts = next_obs[skip:], terminal[skip:], demo[skip:], counts[skip:]
            n = capacity
        idx = offset + (pos[slot] + np.arange(n)) % capacity
        self.obs[slot, idx] = obs
        self.next_obs[slot, idx] = next_obs
        self.actions[slot, idx] = actions
        self.rewards[slot, idx] = rewards
        self.terminal[slot, idx] = terminal
        self.demo[slot, idx] = demo
        self.steps[slot, idx] = counts
        pos[slot] = (pos[slot] + n) % capacity
        size[slot] = min(size[slot] + n, capacity)

    def gather(self, slots: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """The transitions ``idx[k]`` (rows of the slot, reserve rows after its ring) of slot
        ``slots[k]``: (obs, actions, rewards, next_obs, terminal, demo, steps), arrays of shape
        ``(K, B, ...)`` (actions int64, demo bool)."""
        rows = slots[:, None] * self.rows + idx  # rows of data seen as (K * rows, W)
        block = np.take(self.data.reshape(-1, self.data.shape[-1]), rows, axis=0)  # one gather, every field
        d = self.obs_dim
        return (
            block[..., :d],
            block[..., 2 * d].astype(np.int64),
            block[..., 2 * d + 1],
            block[..., d : 2 * d],
            block[..., 2 * d + 2],
            block[..., 2 * d + 3] > 0.5,
            block[..., 2 * d + 4],
        )


class ReplayBuffers:
    """``n`` independent replay memories (one per seed) with optional demo memories.

    Parameters
    ----------
    n : int
        Number of seeds.
    capacity : int
        Capacity of each seed's memory (oldest transitions are overwritten), the terminal
        reserve included.
    obs_dim : int
        Observation size.
    demo_capacity : int
        Capacity of each seed's demo memory (0: none).
    terminal_capacity : int
        Of ``capacity``, the transitions reserved for terminal ones (0: none). With a reserve,
        a transition whose terminal flag is set is stored there, every other one in the rest of
        the memory, and :meth:`sample` draws ``terminal_count`` of each minibatch from it.
    terminal_count : int
        Transitions of each minibatch drawn from the terminal reserve (when it holds any).
    """

    def __init__(
        self,
        n: int,
        capacity: int,
        obs_dim: int,
        demo_capacity: int = 0,
        terminal_capacity: int = 0,
        terminal_count: int = 0,
    ) -> None:
        if capacity <= 0:
            raise ConfigError(f"capacity: expected a positive integer, got {capacity!r}")
        if not 0 <= terminal_capacity < capacity:
            raise ConfigError(f"terminal_capacity: expected 0 <= it < capacity, got {terminal_capacity!r}")
        self.n = int(n)
        self.main = _Ring(n, capacity - terminal_capacity, obs_dim, reserve=terminal_capacity)
        self.demos = _Ring(n, demo_capacity, obs_dim) if demo_capacity > 0 else None
        self.reserves = terminal_capacity > 0
        self.terminal_count = int(terminal_count) if self.reserves else 0

    def sizes(self) -> np.ndarray:
        """Transitions held in each seed's ordinary memory (its terminal reserve included)."""
        return self.main.size + self.main.rsize if self.reserves else self.main.size.copy()

    def terminal_sizes(self) -> np.ndarray:
        """Transitions held in each seed's terminal reserve."""
        return self.main.rsize.copy()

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
        if not self.reserves:
            self.main.add(slots, obs, actions, rewards, next_obs, terminal, demo)
            return
        flags = np.broadcast_to(np.asarray(demo, dtype=bool), (len(slots),))
        for row, slot in enumerate(np.asarray(slots).tolist()):
            one = slice(row, row + 1)
            self.main.extend(
                slot,
                obs[one],
                actions[one],
                rewards[one],
                next_obs[one],
                terminal[one],
                flags[one],
                reserved=bool(terminal[row] > 0.5),
            )

    def extend(
        self,
        slot: int,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminal: np.ndarray,
        *,
        demo: bool | np.ndarray,
        to_demo_buffer: bool = False,
        steps: np.ndarray | None = None,
    ) -> None:
        """Append a sequence of transitions of seed ``slot`` in order (e.g. a teacher's episodes);
        ``demo``: one flag for all or one per transition; ``steps``: the rewards each sums (1)."""
        ring = self.demos if to_demo_buffer else self.main
        if ring is None:
            raise ValueError("to_demo_buffer: this ReplayBuffers has no demo memory (demo_capacity=0)")
        flags = np.broadcast_to(np.asarray(demo, dtype=bool), (len(actions),))
        if not self.reserves or to_demo_buffer:
            ring.extend(slot, obs, actions, rewards, next_obs, terminal, flags, steps)
            return
        failed = np.asarray(terminal) > 0.5
        for part, reserved in ((~failed, False), (failed, True)):  # each keeps its transitions' order
            if part.any():
                ring.extend(
                    slot,
                    obs[part],
                    np.asarray(actions)[part],
                    np.asarray(rewards)[part],
                    next_obs[part],
                    np.asarray(terminal)[part],
                    flags[part],
                    None if steps is None else steps[part],
                    reserved=reserved,
                )

    def _draw(self, slot: int, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` rows of ``slot``'s memory: ``terminal_count`` from its reserve when it holds
        any (from the ordinary memory when that is empty), the rest uniformly from the ordinary one."""
        ring = self.main
        if not self.reserves:  # a Python int bound: the same draws, less of numpy's scalar handling
            return rng.integers(0, int(ring.size[slot]), count)
        size, rsize = int(ring.size[slot]), int(ring.rsize[slot])
        k = self.terminal_count if rsize else 0
        if size == 0:
            k = count
        ordinary = rng.integers(0, size, count - k)
        return np.concatenate([ordinary, ring.capacity + rng.integers(0, rsize, k)])

    def sample(
        self,
        slots: Sequence[int],
        rngs: Sequence[np.random.Generator],
        batch_size: int,
        demo_count: int = 0,
    ) -> Batch:
        """A minibatch for each seed in ``slots``: ``batch_size - demo_count`` transitions drawn
        with replacement from its memory (uniformly, or with ``terminal_count`` of them from its
        terminal reserve) and ``demo_count`` from its demo memory, using that seed's generator
        (so a seed's draws never depend on the other seeds)."""
        slots_arr = np.asarray(slots, dtype=np.int64)
        n_main = batch_size - demo_count
        idx = np.empty((len(slots_arr), n_main), dtype=np.int64)
        didx = np.empty((len(slots_arr), demo_count), dtype=np.int64) if demo_count else None
        for row, (slot, rng) in enumerate(zip(slots_arr, rngs, strict=True)):
            idx[row] = self._draw(int(slot), rng, n_main)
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
