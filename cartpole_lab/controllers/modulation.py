"""Sigma-delta modulation: a force controller on a discrete task, tracking its force on average.

Rounding each force to the nearest allowed one (:class:`DiscreteForcePolicy`) throws away every
command smaller than half the gap between allowed forces: with ``{-F, 0, +F}`` the cart-centring
terms of a swing-up law vanish and the cart drifts off the track. First-order sigma-delta
modulation (error diffusion) instead carries each step's rounding error into the next one, so
the allowed forces applied over a few steps average to the commanded force.
"""

from __future__ import annotations

import numpy as np

from cartpole_lab.controllers.base import DiscreteForcePolicy, ForceController, state_columns


class SigmaDeltaDiscretePolicy(DiscreteForcePolicy):
    """Discrete-task adapter with first-order error diffusion, per episode.

    At each step the action is the allowed force nearest to ``u + e`` (``u`` the controller's
    force, ``e`` the episode's carried error), and ``e`` becomes ``u + e - applied``. With the
    controller's force inside the range of allowed forces the error stays bounded by half the
    largest gap between them.

    Parameters
    ----------
    controller : ForceController
        The controller to adapt.
    forces : tuple of float, optional
        The force of each action, N; default ``(-force_mag, +force_mag)``.
    """

    def __init__(self, controller: ForceController, forces: tuple[float, ...] | None = None) -> None:
        super().__init__(controller, forces)
        self.error = np.zeros(1)

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes with no carried error."""
        self.controller.reset(n)
        self.error = np.zeros(int(n))

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Action indices of shape ``(N,)`` for observations of shape ``(N, 4)``."""
        u = self.controller.force_batch(state_columns(obs))
        if self.error.shape != u.shape:
            self.error = np.zeros(u.shape)
        target = u + self.error
        index: np.ndarray = np.argmin(np.abs(target[:, None] - self.forces[None, :]), axis=1)
        self.error = target - self.forces[index]
        self.controller.commanded(self.forces[index])
        return index
