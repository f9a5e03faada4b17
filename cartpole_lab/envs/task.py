"""What a cart-pole task is: its actions, start, observation, termination and reward.

A :class:`Task` is the part of an environment that differs between balance and swing-up. The
single environment (:mod:`cartpole_lab.envs.single`) and the batched one
(:mod:`cartpole_lab.envs.vector`) run any task on the shared model; each task method has a
scalar form (Python floats, the single env's fast path) and a batched form (numpy arrays) that
perform the same floating-point operations, so both environments produce identical numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from gymnasium import spaces

from cartpole_lab.errors import ConfigError

TWO_PI = 2.0 * math.pi

Observation = Literal["state", "angle", "trig"]
"""What a task observes: the state as integrated, with the angle wrapped, or with cos / sin of it."""

Reward = Literal["alive", "swingup"]
"""A task's reward: +1 per step (CartPole-v1's), or the swing-up reward."""


def wrap(theta: float) -> float:
    """Angle wrapped into ``[-pi, pi)`` (Python float; same arithmetic as :func:`wrap_batch`)."""
    return (theta + math.pi) % TWO_PI - math.pi


def wrap_batch(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped into ``[-pi, pi)``."""
    return (theta + math.pi) % TWO_PI - math.pi


@dataclass(frozen=True)
class Task:
    """A cart-pole task.

    Parameters
    ----------
    name : str
        Short name (``"balance"``, ``"swingup"``).
    x_limit : float
        The episode terminates when ``|x| > x_limit`` (m).
    theta_limit : float or None
        The episode terminates when ``|theta| > theta_limit`` (rad); ``None``: never on the angle.
    horizon : int
        Default truncation, steps.
    start_angle : float
        Centre of the initial angle (0 upright, pi hanging); every state component is drawn
        uniformly in ``[-0.05, 0.05]`` around ``[0, 0, start_angle, 0]`` (Gymnasium's start).
    unit_forces : tuple of float or None
        Discrete actions: action ``i`` applies ``unit_forces[i] * force_mag``. ``None``: the
        action is the force in newtons (a ``Box(-force_mag, force_mag, (1,))``).
    observation : {"state", "angle", "trig"}
        ``"state"``: ``[x, x_dot, theta, theta_dot]`` as integrated; ``"angle"``: the same with
        theta wrapped into ``[-pi, pi)``; ``"trig"``: ``[x, x_dot, cos theta, sin theta, theta_dot]``.
    reward : {"alive", "swingup"}
        ``"alive"``: +1 per step (CartPole-v1). ``"swingup"``: see :meth:`reward`.
    force_penalty : float
        Weight of the force penalty of the swing-up reward.
    """

    name: str
    x_limit: float
    theta_limit: float | None
    horizon: int
    start_angle: float = 0.0
    unit_forces: tuple[float, ...] | None = (-1.0, 1.0)
    observation: Observation = "state"
    reward: Reward = "alive"
    force_penalty: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x_limit) and self.x_limit > 0):
            raise ConfigError(f"x_limit: expected a positive number of metres, got {self.x_limit!r}")
        if self.observation not in get_args(Observation):
            raise ConfigError(
                f"observation: expected one of {', '.join(get_args(Observation))}, got {self.observation!r}"
            )
        if self.reward not in get_args(Reward):
            raise ConfigError(f"reward: expected one of {', '.join(get_args(Reward))}, got {self.reward!r}")
        if not (math.isfinite(self.force_penalty) and self.force_penalty >= 0):
            raise ConfigError(f"force_penalty: expected a non-negative number, got {self.force_penalty!r}")

    # --- spaces ----------------------------------------------------------------------------
    def action_space(self, force_mag: float) -> spaces.Space[Any]:
        """The action space for actuator strength ``force_mag``."""
        if self.unit_forces is None:
            return spaces.Box(-force_mag, force_mag, shape=(1,), dtype=np.float32)
        return spaces.Discrete(len(self.unit_forces))

    def observation_space(self) -> spaces.Box:
        """The observation space (bounds as Gymnasium's CartPole for the balance task)."""
        angle_bound = np.pi if self.theta_limit is None else 2.0 * self.theta_limit
        x_bound = 2.0 * self.x_limit
        if self.observation == "trig":
            high = np.array([x_bound, np.inf, 1.0, 1.0, np.inf], dtype=np.float32)
        else:
            high = np.array([x_bound, np.inf, angle_bound, np.inf], dtype=np.float32)
        return spaces.Box(-high, high, dtype=np.float32)

    # --- observation -----------------------------------------------------------------------
    def observe(self, x: float, x_dot: float, theta: float, theta_dot: float) -> np.ndarray:
        """The observation of one state (float32)."""
        if self.observation == "state":
            return np.array((x, x_dot, theta, theta_dot), dtype=np.float32)
        if self.observation == "angle":
            return np.array((x, x_dot, wrap(theta), theta_dot), dtype=np.float32)
        return np.array((x, x_dot, math.cos(theta), math.sin(theta), theta_dot), dtype=np.float32)

    def observe_batch(
        self, x: np.ndarray, x_dot: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray
    ) -> np.ndarray:
        """Observations of a batch of states, shape ``(N, 4)`` or ``(N, 5)`` (float32)."""
        comps: tuple[np.ndarray, ...]
        if self.observation == "state":
            comps = (x, x_dot, theta, theta_dot)
        elif self.observation == "angle":
            comps = (x, x_dot, wrap_batch(theta), theta_dot)
        else:
            comps = (x, x_dot, np.cos(theta), np.sin(theta), theta_dot)
        out = np.empty((len(x), len(comps)), dtype=np.float32)
        for i, c in enumerate(comps):
            out[:, i] = c
        return out

    def observe_states(self, states: np.ndarray) -> np.ndarray:
        """Observations of stacked states ``(N, 4)`` (float64); same values as :meth:`observe_batch`."""
        if self.observation == "state":
            return states.astype(np.float32)
        if self.observation == "angle":
            out = states.astype(np.float32)
            out[:, 2] = wrap_batch(states[:, 2])
            return out
        return self.observe_batch(states[:, 0], states[:, 1], states[:, 2], states[:, 3])

    # --- termination and reward ------------------------------------------------------------
    def terminated(self, x: float, theta: float) -> bool:
        """True when the state has left the allowed region (scalar)."""
        if self.theta_limit is None:
            return x < -self.x_limit or x > self.x_limit
        lim = self.theta_limit
        return x < -self.x_limit or x > self.x_limit or theta < -lim or theta > lim

    def terminated_batch(self, x: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Batched :meth:`terminated`."""
        # |v| > limit is exactly (v < -limit) | (v > limit), in fewer array operations
        out: np.ndarray = np.abs(x) > self.x_limit
        if self.theta_limit is not None:
            out |= np.abs(theta) > self.theta_limit
        return out

    def step_reward(self, x: float, theta: float, force: float, force_mag: float) -> float:
        """Reward of a step that ends in ``(x, theta)`` after applying ``force`` (scalar).

        ``"alive"``: 1. ``"swingup"``: ``u * c - force_penalty * (force / force_mag)^2`` with
        ``u = (1 + cos theta) / 2`` (1 upright, 0 hanging) and ``c = max(0, 1 - (x / x_limit)^2)``
        (1 centred, 0 at the end of the track).
        """
        if self.reward == "alive":
            return 1.0
        upright = 0.5 * (1.0 + math.cos(theta))
        r = x / self.x_limit
        centred = max(0.0, 1.0 - r * r)
        u = force / force_mag
        return upright * centred - self.force_penalty * (u * u)

    def step_reward_batch(
        self, x: np.ndarray, theta: np.ndarray, force: np.ndarray, force_mag: float | np.ndarray
    ) -> np.ndarray:
        """Batched :meth:`step_reward` (float64)."""
        if self.reward == "alive":
            return np.ones(len(x))
        upright = 0.5 * (1.0 + np.cos(theta))
        r = x / self.x_limit
        centred = np.maximum(0.0, 1.0 - r * r)
        u = force / force_mag
        reward: np.ndarray = upright * centred - self.force_penalty * (u * u)
        return reward
