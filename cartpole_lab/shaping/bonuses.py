"""State bonuses: shapings that are NOT potential-based and can change the optimal policy.

They are here because the project report describes one ("custom reward shaping" that rewards
an upright pole and a centred cart) and because comparing them with the potential-based ones is
the point: the study must show what a non-invariant shaping does, on the original reward.
"""

from __future__ import annotations

import math

import numpy as np

from cartpole_lab.controllers.base import wrap_angle
from cartpole_lab.errors import ConfigError
from cartpole_lab.shaping.base import (
    CARTPOLE_X_LIMIT,
    Bonus,
    ShapingContext,
    as_batch,
    as_state,
    non_negative_number,
)


class UprightCentredBonus(Bonus):
    """``b(s') = upright_weight * u(theta') + centre_weight * c(x')``: NOT policy-invariant.

    ``u = max(0, 1 - |theta| / theta_limit)`` (with no angle limit, as in swing-up,
    ``u = (1 + cos theta) / 2``) and ``c = max(0, 1 - |x| / x_limit)``: both 1 upright and centred,
    0 on the limits. Added to the reward of every transition into ``s'``, terminal ones included.
    It rewards being near the centre rather than surviving, so an agent may trade length of
    episode for bonus: the optimal policy of the shaped task is in general not that of the task.

    Parameters
    ----------
    context : ShapingContext, optional
        Limits of the task.
    upright_weight, centre_weight : float
        Weights (0.5 each by default: the bonus is at most 1 per step, the size of the reward).
    """

    name = "upright-centred"

    def __init__(
        self, context: ShapingContext | None = None, upright_weight: float = 0.5, centre_weight: float = 0.5
    ) -> None:
        ctx = context or ShapingContext()
        self.upright_weight = non_negative_number("upright_weight", upright_weight)
        self.centre_weight = non_negative_number("centre_weight", centre_weight)
        self.theta_limit = ctx.theta_limit
        self.x_limit = ctx.x_limit if ctx.x_limit is not None else CARTPOLE_X_LIMIT

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The bonus of each row of ``obs``."""
        s = as_batch(obs)
        if self.theta_limit is None:
            upright = 0.5 * (1.0 + np.cos(s[:, 2]))
        else:
            upright = np.maximum(0.0, 1.0 - np.abs(s[:, 2]) / self.theta_limit)
        centred = np.maximum(0.0, 1.0 - np.abs(s[:, 0]) / self.x_limit)
        bonus: np.ndarray = self.upright_weight * upright + self.centre_weight * centred
        return bonus

    def one(self, obs: np.ndarray) -> float:
        """The bonus of one observation, in float arithmetic."""
        x, _, theta, _ = as_state(obs)
        if self.theta_limit is None:
            upright = 0.5 * (1.0 + math.cos(theta))
        else:
            upright = max(0.0, 1.0 - abs(theta) / self.theta_limit)
        centred = max(0.0, 1.0 - abs(x) / self.x_limit)
        return self.upright_weight * upright + self.centre_weight * centred


class HuberBonus(Bonus):
    """``b(s') = -weight * mean_i huber_delta(s'_i / scale_i)``: a Huber penalty on the state.

    Named after Mishra and Arora (2023), whose "Huber reward function" for DQN on CartPole is, from
    their abstract, the Huber loss of the value fit; this is our own Huber penalty on the state in
    that spirit: quadratic near upright and centred, linear far from it, so a few large deviations
    do not dominate. The state is normalized by ``(x_limit, 1 m/s, theta_limit, 1
    rad/s)`` (pi for the angle with no angle limit). NOT policy-invariant.

    Parameters
    ----------
    context : ShapingContext, optional
        Limits of the task.
    weight : float
        Size of the penalty (0.5 by default).
    delta : float
        Huber threshold on the normalized components (0.5 by default).
    """

    name = "huber"

    def __init__(
        self, context: ShapingContext | None = None, weight: float = 0.5, delta: float = 0.5
    ) -> None:
        ctx = context or ShapingContext()
        self.weight = non_negative_number("weight", weight)
        self.delta = non_negative_number("delta", delta)
        if self.delta == 0:
            raise ConfigError(f"delta: expected a positive number, got {delta!r}")
        x_ref = ctx.x_limit if ctx.x_limit is not None else CARTPOLE_X_LIMIT
        theta_ref = ctx.theta_limit if ctx.theta_limit is not None else math.pi
        self.scales = np.array([x_ref, 1.0, theta_ref, 1.0])
        self.wrap = ctx.theta_limit is None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The (negative) bonus of each row of ``obs``."""
        s = np.array(as_batch(obs), dtype=np.float64, copy=True)
        if self.wrap:
            s[:, 2] = wrap_angle(s[:, 2])
        a = np.abs(s / self.scales)
        d = self.delta
        huber = np.where(a <= d, 0.5 * a * a, d * (a - 0.5 * d))
        penalty: np.ndarray = -self.weight * huber.mean(axis=1)
        return penalty
