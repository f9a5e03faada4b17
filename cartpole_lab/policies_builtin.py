"""The built-in policies of :func:`cartpole_lab.load_policy` that are not a controller class.

``"mpc-swingup"`` and ``"mpc-swingup-rti"`` (an MPC with the swing-up options) and ``"random"``
(:class:`RandomPolicy`);
the names themselves are listed in :data:`cartpole_lab.policies.BUILTIN_POLICIES`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.controllers.base import PolicyInterface
from cartpole_lab.controllers.mpc import MPC_SWINGUP_OPTIONS, MPCController
from cartpole_lab.model.params import CartPoleParams


def mpc_swingup(params: CartPoleParams | None = None, **kwargs: Any) -> MPCController:
    """The ``"mpc-swingup"`` controller: :data:`MPC_SWINGUP_OPTIONS` overridden by ``kwargs``."""
    options = {**MPC_SWINGUP_OPTIONS, **kwargs}
    return MPCController(params, **options)


class RandomPolicy:
    """Uniformly random discrete actions from its own seeded generator (a baseline and a teacher).

    Parameters
    ----------
    n_actions : int
        Number of discrete actions (2 for the balance task).
    seed : int
        Seed of the policy's ``numpy.random.Generator``; ``reset`` does not reseed, so a run of
        episodes is one reproducible stream.
    """

    name = "random"

    def __init__(self, n_actions: int = 2, seed: int = 0) -> None:
        if n_actions < 1:
            raise ValueError(f"n_actions: expected a positive integer, got {n_actions!r}")
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng(seed)
        self.interface = PolicyInterface(None, "discrete", None, self.n_actions)  # any observation

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Random actions ``(N,)``."""
        return self.rng.integers(0, self.n_actions, len(obs))

    def act(self, obs: np.ndarray) -> int:
        """One random action."""
        return int(self.rng.integers(0, self.n_actions))


def random_policy(params: CartPoleParams | None = None, n_actions: int = 2, seed: int = 0) -> RandomPolicy:
    """The ``"random"`` policy (``params`` is ignored)."""
    return RandomPolicy(n_actions, seed)
