"""The named controllers known to :func:`cartpole_lab.load_policy`."""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.controllers.delay import DelayLQRController
from cartpole_lab.controllers.energy import EnergySwingUpController
from cartpole_lab.controllers.lqr import LQRController
from cartpole_lab.controllers.mpc import MPC_SWINGUP_OPTIONS, MPCController
from cartpole_lab.controllers.pid import CascadedPIDController
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import register_policy


@register_policy("lqr", "discrete-time LQR on the exact linearization, Q=diag(1,1,10,1), R=0.1")
def _lqr(params: CartPoleParams | None = None, **kwargs: Any) -> LQRController:
    return LQRController(params, **kwargs)


@register_policy("lqr-continuous", "continuous-time LQR (control.lqr), Q=diag(1,1,10,1), R=0.1")
def _lqr_continuous(params: CartPoleParams | None = None, **kwargs: Any) -> LQRController:
    return LQRController(params, discrete=False, **kwargs)


@register_policy(
    "lqr-delay",
    "LQR on the delay-augmented model (state + pending commands), latency=STEPS (eval: the env's)",
)
def _lqr_delay(params: CartPoleParams | None = None, **kwargs: Any) -> DelayLQRController:
    return DelayLQRController(params, **kwargs)


@register_policy(
    "energy-lqr",
    "Åström–Furuta energy swing-up through the exact inverse dynamics, LQR catch with hysteresis on s'Ps",
)
def _energy_lqr(params: CartPoleParams | None = None, **kwargs: Any) -> EnergySwingUpController:
    return EnergySwingUpController(params, **kwargs)


@register_policy("mpc", "nonlinear MPC (CasADi Opti + IPOPT), horizon 30 steps, track |x| <= 2.4 m, balance")
def _mpc(params: CartPoleParams | None = None, **kwargs: Any) -> MPCController:
    return MPCController(params, **kwargs)


@register_policy(
    "mpc-swingup",
    "nonlinear MPC with a periodic angle cost, horizon 60 steps, track |x| <= 3 m: swings up and balances",
)
def _mpc_swingup(params: CartPoleParams | None = None, **kwargs: Any) -> MPCController:
    options = {**MPC_SWINGUP_OPTIONS, **kwargs}
    return MPCController(params, **options)


@register_policy("pid", "cascaded PID: angle PID inside a cart-position PD loop (documented gains)")
def _pid(params: CartPoleParams | None = None, **kwargs: Any) -> CascadedPIDController:
    return CascadedPIDController(params, **kwargs)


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

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Random actions ``(N,)``."""
        return self.rng.integers(0, self.n_actions, len(obs))

    def act(self, obs: np.ndarray) -> int:
        """One random action."""
        return int(self.rng.integers(0, self.n_actions))


@register_policy("random", "uniformly random discrete actions, seeded (seed=0 by default)")
def _random(params: CartPoleParams | None = None, n_actions: int = 2, seed: int = 0) -> RandomPolicy:
    return RandomPolicy(n_actions, seed)
