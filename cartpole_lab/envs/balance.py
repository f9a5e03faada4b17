"""The balance task: Gymnasium's CartPole-v1 on the shared model, discrete or continuous force.

With default arguments :class:`BalanceEnv` *is* CartPole-v1: same dynamics (the model's Euler
step is bit-identical to Gymnasium's), same start (each state component uniform in
``[-0.05, 0.05]``, drawn from ``self.np_random`` as Gymnasium draws it), same termination
(``|x| > 2.4`` m or ``|theta| > 12`` degrees), +1 reward per step including the terminating one,
same spaces, and truncation at 500 steps.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from cartpole_lab.envs.single import CartPoleLabEnv
from cartpole_lab.envs.task import Task
from cartpole_lab.envs.vector import CartPoleLabVectorEnv

X_LIMIT = 2.4
"""Half the track, m: the episode terminates beyond it (Gymnasium's ``x_threshold``)."""

THETA_LIMIT = 12 * 2 * math.pi / 360
"""Largest pole angle, rad (12 degrees, Gymnasium's ``theta_threshold_radians``)."""

HORIZON = 500
"""Truncation, steps (CartPole-v1's)."""


def balance_task(continuous: bool = False, x_limit: float = X_LIMIT) -> Task:
    """The balance task: actions ``{0: -F, 1: +F}`` or, ``continuous``, the force in newtons;
    ``x_limit``: half the track, m (a short track for the safety studies)."""
    return Task(
        name="balance-continuous" if continuous else "balance",
        x_limit=float(x_limit),
        theta_limit=THETA_LIMIT,
        horizon=HORIZON,
        unit_forces=None if continuous else (-1.0, 1.0),
        observation="state",
        reward="alive",
    )


class BalanceEnv(CartPoleLabEnv):
    """``cartpole_lab/Balance-v0``: CartPole-v1 on the shared model, ``Discrete(2)`` = ``{0: -F, 1: +F}``.

    Keyword arguments are those of :class:`~cartpole_lab.envs.single.CartPoleLabEnv`
    (``params=``, ``effects=``, any parameter or effect field, ``max_episode_steps=``), and
    ``x_limit`` (half the track, m; 2.4 as CartPole-v1).
    """

    continuous: ClassVar[bool] = False

    def __init__(self, render_mode: str | None = None, x_limit: float = X_LIMIT, **kwargs: Any) -> None:
        super().__init__(balance_task(self.continuous, x_limit), render_mode=render_mode, **kwargs)


class BalanceContinuousEnv(BalanceEnv):
    """``cartpole_lab/BalanceContinuous-v0``: the balance task with a continuous force.

    The action is the force on the cart in newtons, ``Box(-force_mag, force_mag, (1,), float32)``;
    a value outside the bound is clipped to it (actuator saturation at ``force_mag``, 10 N by
    default). Everything else is as :class:`BalanceEnv`.
    """

    continuous: ClassVar[bool] = True


class BalanceVectorEnv(CartPoleLabVectorEnv):
    """Batched :class:`BalanceEnv` (``vector_entry_point`` of ``cartpole_lab/Balance-v0``)."""

    continuous: ClassVar[bool] = False

    def __init__(self, num_envs: int = 1, x_limit: float = X_LIMIT, **kwargs: Any) -> None:
        super().__init__(balance_task(self.continuous, x_limit), num_envs=num_envs, **kwargs)


class BalanceContinuousVectorEnv(BalanceVectorEnv):
    """Batched :class:`BalanceContinuousEnv`."""

    continuous: ClassVar[bool] = True
