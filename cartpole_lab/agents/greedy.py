"""The greedy policies that training produces, in plain numpy (no torch needed to act or load).

- :class:`LinearPolicy`: ``argmax(obs @ W)`` (hill climbing).
- :class:`QNetworkPolicy`: ``argmax Q(obs, .)`` of a ReLU MLP (DDQN).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class LinearPolicy:
    """``action = argmax(obs @ W)`` for a weight matrix ``W`` of shape ``(obs_dim, n_actions)``."""

    name = "linear"

    def __init__(self, weights: np.ndarray) -> None:
        w = np.asarray(weights, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] < 2:
            raise ValueError(f"weights: expected shape (obs_dim, n_actions >= 2), got {w.shape}")
        self.weights = w

    def greedy_shape(self) -> tuple[int, int]:
        """``(observation size, number of actions)`` that the weights take and give."""
        return int(self.weights.shape[0]), int(self.weights.shape[1])

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(N,)`` for observations ``(N, obs_dim)``."""
        return np.asarray(np.argmax(np.asarray(obs, dtype=np.float64) @ self.weights, axis=1))

    def act(self, obs: np.ndarray) -> int:
        """Action for one observation."""
        return int(np.argmax(np.asarray(obs, dtype=np.float64) @ self.weights))


class QNetworkPolicy:
    """Greedy action of a ReLU MLP Q-network: ``argmax_a Q(obs, a)``.

    Parameters
    ----------
    weights : sequence of numpy arrays
        ``W0, b0, W1, b1, ...`` with ``W_i`` of shape ``(in, out)`` (float32).
    """

    name = "ddqn"

    def __init__(self, weights: Sequence[np.ndarray]) -> None:
        ws = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        if len(ws) < 2 or len(ws) % 2:
            raise ValueError(f"weights: expected W0, b0, W1, b1, ..., got {len(ws)} arrays")
        for i in range(0, len(ws), 2):
            w, b = ws[i], ws[i + 1]
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(f"weights: layer {i // 2} has W {w.shape} and b {b.shape}")
            if i and w.shape[0] != ws[i - 2].shape[1]:
                raise ValueError(f"weights: layer {i // 2} input {w.shape[0]} != previous output")
        self.weights = ws

    @property
    def sizes(self) -> tuple[int, ...]:
        """Layer widths, input first."""
        return (self.weights[0].shape[0], *(w.shape[1] for w in self.weights[0::2]))

    def greedy_shape(self) -> tuple[int, int]:
        """``(observation size, number of actions)`` that the weights take and give."""
        return int(self.sizes[0]), int(self.sizes[-1])

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values ``(N, n_actions)`` for observations ``(N, obs_dim)``."""
        h = np.asarray(obs, dtype=np.float32)
        last = len(self.weights) // 2 - 1
        for i in range(last + 1):
            h = h @ self.weights[2 * i] + self.weights[2 * i + 1]
            if i < last:
                np.maximum(h, 0.0, out=h)
        return h

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions ``(N,)``."""
        return np.asarray(np.argmax(self.q_values(obs), axis=1))

    def act(self, obs: np.ndarray) -> int:
        """Greedy action for one observation."""
        return int(self.act_batch(np.asarray(obs)[None, :])[0])
