"""The swing-up task: bring the hanging pole upright and keep it there, on a longer track.

- Start: hanging, ``[0, 0, pi, 0]`` plus a uniform perturbation in ``[-0.05, 0.05]`` per component.
- Track: ``|x| <= x_limit`` (5 m by default, configurable); leaving it terminates the episode.
  The angle never terminates.
- Horizon: truncation after 1000 steps (20 s at ``dt = 0.02``).
- Reward per step: ``u * c - force_penalty * (F / force_mag)^2`` with ``u = (1 + cos theta) / 2``
  (1 upright, 0 hanging), ``c = max(0, 1 - (x / x_limit)^2)`` (1 centred) and ``F`` the
  actuator force applied; ``force_penalty = 0.01`` by default. At most 1 per step.
- Observation: ``[x, x_dot, theta, theta_dot]`` with theta wrapped into ``[-pi, pi)``
  (``observation="angle"``, the default, what the controllers expect), or
  ``[x, x_dot, cos theta, sin theta, theta_dot]`` (``observation="trig"``, continuous at +-pi).
- Actions: ``Discrete(3)`` = ``{0: -F, 1: 0, 2: +F}``, or the force in newtons for the
  continuous variant (clipped to ``+- force_mag``).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

from cartpole_lab.envs.single import CartPoleLabEnv
from cartpole_lab.envs.task import Task
from cartpole_lab.envs.vector import CartPoleLabVectorEnv
from cartpole_lab.errors import ConfigError

X_LIMIT = 5.0
"""Default half-length of the swing-up track, m."""

HORIZON = 1000
"""Default truncation, steps (20 s at dt = 0.02 s)."""

FORCE_PENALTY = 0.01
"""Default weight of the squared normalized force in the reward."""

REWARD_THRESHOLD = 800.0
"""The swing-up task's "solved" return (its Gymnasium ``reward_threshold``): a step's reward is at
most 1 (upright, centred, no force), so 800 of the 1000 possible means the pole was brought up and
held near the centre for at least 80% of the 20 s episode."""


def swingup_task(
    continuous: bool = False,
    x_limit: float = X_LIMIT,
    observation: Literal["angle", "trig"] = "angle",
    force_penalty: float = FORCE_PENALTY,
) -> Task:
    """The swing-up task (see the module docstring)."""
    if observation not in ("angle", "trig"):
        raise ConfigError(f"observation: expected 'angle' or 'trig', got {observation!r}")
    return Task(
        name="swingup-continuous" if continuous else "swingup",
        x_limit=float(x_limit),
        theta_limit=None,
        horizon=HORIZON,
        start_angle=math.pi,
        unit_forces=None if continuous else (-1.0, 0.0, 1.0),
        observation=observation,
        reward="swingup",
        force_penalty=float(force_penalty),
    )


class SwingUpEnv(CartPoleLabEnv):
    """``cartpole_lab/SwingUp-v0``: swing-up with ``Discrete(3)`` = ``{0: -F, 1: 0, 2: +F}``.

    Parameters
    ----------
    x_limit : float
        Half-length of the track, m (5).
    observation : {"angle", "trig"}
        Wrapped angle (4 components) or ``cos`` / ``sin`` (5 components).
    force_penalty : float
        Weight of the force penalty in the reward (0.01).
    **kwargs
        As :class:`~cartpole_lab.envs.single.CartPoleLabEnv`.
    """

    continuous: ClassVar[bool] = False

    def __init__(
        self,
        render_mode: str | None = None,
        x_limit: float = X_LIMIT,
        observation: Literal["angle", "trig"] = "angle",
        force_penalty: float = FORCE_PENALTY,
        **kwargs: Any,
    ) -> None:
        task = swingup_task(self.continuous, x_limit, observation, force_penalty)
        super().__init__(task, render_mode=render_mode, **kwargs)


class SwingUpContinuousEnv(SwingUpEnv):
    """``cartpole_lab/SwingUpContinuous-v0``: swing-up with the force in newtons as action."""

    continuous: ClassVar[bool] = True


class SwingUpVectorEnv(CartPoleLabVectorEnv):
    """Batched :class:`SwingUpEnv` (same arguments, plus ``num_envs``)."""

    continuous: ClassVar[bool] = False

    def __init__(
        self,
        num_envs: int = 1,
        x_limit: float = X_LIMIT,
        observation: Literal["angle", "trig"] = "angle",
        force_penalty: float = FORCE_PENALTY,
        **kwargs: Any,
    ) -> None:
        task = swingup_task(self.continuous, x_limit, observation, force_penalty)
        super().__init__(task, num_envs=num_envs, **kwargs)


class SwingUpContinuousVectorEnv(SwingUpVectorEnv):
    """Batched :class:`SwingUpContinuousEnv`."""

    continuous: ClassVar[bool] = True
