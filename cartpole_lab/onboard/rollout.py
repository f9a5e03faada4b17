"""The on-board closed loop in Python: the same plant, the same initial states, the same policy.

The firmware of ``firmware/onboard`` runs the policy and the float cart-pole model on the chip;
:func:`rollout` runs the episodes it runs on the Python model (:func:`cartpole_lab.model.step`,
float64), vectorised over episodes, so that the two returns can be compared episode by episode:
CartPole-v1's task (start uniform in +-0.05, a reward per step, the episode ends when
``|x| > 2.4`` m or ``|theta| > 12`` degrees, at most 500 steps), with the plant's actuator latency
and the action history of the environment the policy was trained on (:class:`Plant`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.model import CartPoleParams, step

X_LIMIT = 2.4
THETA_LIMIT = 12 * 2 * math.pi / 360
MAX_STEPS = 500


@dataclass(frozen=True)
class Plant:
    """The plant around an on-board policy.

    Parameters
    ----------
    forces : tuple of float
        Force of each action, N (the balance task's ``(-10, +10)``).
    latency : int
        Actuator latency, steps: a commanded force acts ``latency`` steps later (0 N before).
    history : int
        Commanded actions (force / force_mag, newest first) appended to the observation.
    params : CartPoleParams
        The model (CartPole-v1's by default: ``dt`` 0.02 s, no friction).
    """

    forces: tuple[float, ...] = (-10.0, 10.0)
    latency: int = 0
    history: int = 0
    params: CartPoleParams = field(default_factory=CartPoleParams)
    max_steps: int = MAX_STEPS

    @property
    def inputs(self) -> int:
        """Size of the policy's observation."""
        return 4 + self.history


def plant_for(metadata: dict[str, Any] | None) -> Plant:
    """The plant of a saved model's metadata (``env_kwargs``: ``actuator_latency``,
    ``history_actions``); the plain balance task for a named controller. Sensor noise and
    pushes are left out: the comparison is of the policies, on the noise-free model."""
    kwargs: dict[str, Any] = (metadata or {}).get("env_kwargs") or {}
    nested = kwargs.get("effects")
    effects: dict[str, Any] = nested if isinstance(nested, dict) else {}
    latency = int(kwargs.get("actuator_latency", effects.get("actuator_latency", 0)) or 0)
    history = int(kwargs.get("history_actions", effects.get("history_actions", 0)) or 0)
    return Plant(latency=latency, history=history)


def initial_states(episodes: int, seed: int = 0) -> np.ndarray:
    """``(episodes, 4)`` start states, uniform in ``[-0.05, 0.05]`` (CartPole-v1's reset), rounded
    to float32 so that the board and Python start from the same numbers."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.05, 0.05, size=(episodes, 4)).astype(np.float32).astype(np.float64)


@dataclass(frozen=True)
class Rollout:
    """Episode lengths ``(episodes,)`` (the return, one reward a step) and every observation the
    policy was given ``(steps, inputs)``."""

    lengths: np.ndarray
    observations: np.ndarray

    @property
    def mean_return(self) -> float:
        """Mean episode length."""
        return float(np.mean(self.lengths))


def rollout(act_batch: Callable[[np.ndarray], np.ndarray], initial: np.ndarray, plant: Plant) -> Rollout:
    """Run one episode from each of ``initial``'s states with ``act_batch`` (observations
    ``(N, plant.inputs)`` to action indices ``(N,)``) on the float64 model."""
    states = np.array(initial, dtype=np.float64)
    n = len(states)
    forces = np.asarray(plant.forces, dtype=np.float64)
    force_mag = plant.params.force_mag
    history = np.zeros((n, plant.history))
    pending = np.zeros((n, plant.latency + 1))  # forces not yet applied, oldest first
    lengths = np.full(n, plant.max_steps)
    alive = np.ones(n, dtype=bool)
    seen = []
    for t in range(1, plant.max_steps + 1):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        obs = np.concatenate([states[idx], history[idx]], axis=1)
        seen.append(obs)
        actions = np.asarray(act_batch(obs), dtype=np.int64)
        commanded = np.where(actions < 0, 0.0, forces[np.clip(actions, 0, len(forces) - 1)])
        if plant.history:
            history[idx, 1:] = history[idx, :-1]
            history[idx, 0] = commanded / force_mag
        pending[idx, :-1] = pending[idx, 1:]
        pending[idx, -1] = commanded
        states[idx] = step(states[idx], pending[idx, 0], plant.params)
        out = (np.abs(states[idx, 0]) > X_LIMIT) | (np.abs(states[idx, 2]) > THETA_LIMIT)
        lengths[idx[out]] = t
        alive[idx[out]] = False
    return Rollout(
        lengths=lengths, observations=np.concatenate(seen) if seen else np.zeros((0, plant.inputs))
    )
