"""Policies and force controllers: the one interface every controller and agent implements.

A *policy* maps observations to actions of one task: ``act(obs) -> action`` and, batched,
``act_batch(obs[N, 4]) -> actions[N]``. A *force controller* maps observations to forces on the
cart in newtons; adapters turn it into a policy for a discrete task (nearest allowed force) or a
continuous one (the force itself). The adapters hand the controller the first
:data:`STATE_DIM` entries of each observation (the state), so a controller also acts on an
observation that carries more after the state (``history_actions``), and tell it the force
they commanded (:meth:`ForceController.commanded`).
"""

from __future__ import annotations

import abc
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cartpole_lab.model.params import CartPoleParams

STATE_DIM = 4
"""Entries of the state ``[x, x_dot, theta, theta_dot]`` at the start of every observation."""


def state_columns(obs: np.ndarray) -> np.ndarray:
    """The state part of a batch of observations: ``obs[:, :STATE_DIM]`` as float64."""
    o = np.asarray(obs, dtype=np.float64)
    return o[:, :STATE_DIM] if o.ndim == 2 and o.shape[1] > STATE_DIM else o


@runtime_checkable
class Policy(Protocol):
    """Anything that acts: ``act(obs) -> action`` and ``act_batch(obs) -> actions``."""

    def act(self, obs: np.ndarray) -> Any:
        """Action for one observation of shape ``(4,)``."""
        ...

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch of observations of shape ``(N, 4)``."""
        ...


class ForceController(abc.ABC):
    """A controller whose output is a force on the cart, saturated at ``params.force_mag``.

    Subclasses implement :meth:`force_batch`. Stateful controllers (integrators, warm starts)
    also override :meth:`reset`, which is called at the start of every episode with the number
    of parallel episodes.
    """

    name: str = "controller"

    def __init__(self, params: CartPoleParams | None = None) -> None:
        self.params = params or CartPoleParams()

    @abc.abstractmethod
    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces, N, of shape ``(N,)`` for observations of shape ``(N, 4)``."""

    def force(self, obs: np.ndarray) -> float:
        """Force, N, for one observation of shape ``(4,)``."""
        return float(self.force_batch(np.asarray(obs, dtype=np.float64)[None, :])[0])

    def reset(self, n: int = 1) -> None:  # noqa: B027 - stateless controllers need nothing
        """Start ``n`` new episodes (stateless controllers ignore it)."""

    def commanded(self, forces: np.ndarray) -> None:  # noqa: B027 - most controllers need nothing
        """The forces ``(N,)`` an adapter actually commanded after the last :meth:`force_batch`.

        Called by the adapters at every step (a discrete task's allowed force, a continuous
        task's force as the env receives it); controllers that remember their own commands
        (:class:`~cartpole_lab.controllers.delay.DelayLQRController`) override it.
        """

    def saturate(self, force: np.ndarray) -> np.ndarray:
        """Clip forces to ``[-force_mag, +force_mag]``."""
        limit = self.params.force_mag
        return np.clip(force, -limit, limit)

    def discrete(self, forces: tuple[float, ...] | None = None) -> DiscreteForcePolicy:
        """This controller as a policy of a discrete task (default ``{0: -F, 1: +F}``)."""
        return DiscreteForcePolicy(self, forces)

    def continuous(self) -> ContinuousForcePolicy:
        """This controller as a policy of a continuous-force task (action = force in N)."""
        return ContinuousForcePolicy(self)


class DiscreteForcePolicy:
    """Adapter from a force controller to a discrete task whose action ``i`` applies ``forces[i]``.

    The action is the index of the allowed force nearest to the controller's force; a tie goes to
    the lower index. For the balance task's ``{0: -F, 1: +F}`` this is: push right (1) when the
    force is positive, left (0) otherwise — bang-bang control with the controller's sign.

    Parameters
    ----------
    controller : ForceController
        The controller to adapt.
    forces : tuple of float, optional
        The force of each action, N; default ``(-force_mag, +force_mag)``.
    """

    def __init__(self, controller: ForceController, forces: tuple[float, ...] | None = None):
        self.controller = controller
        f = controller.params.force_mag
        self.forces = np.asarray(forces if forces is not None else (-f, f), dtype=np.float64)
        if self.forces.ndim != 1 or len(self.forces) < 2:
            raise ValueError(f"forces: expected at least two allowed forces, got {forces!r}")
        self.name = controller.name

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes."""
        self.controller.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Action indices of shape ``(N,)`` for observations of shape ``(N, 4)``."""
        u = self.controller.force_batch(state_columns(obs))
        index = np.argmin(np.abs(u[:, None] - self.forces[None, :]), axis=1)
        self.controller.commanded(self.forces[index])
        return index

    def act(self, obs: np.ndarray) -> int:
        """Action index for one observation."""
        return int(self.act_batch(np.asarray(obs, dtype=np.float64)[None, :])[0])


class ContinuousForcePolicy:
    """Adapter from a force controller to a continuous-force task: the action is the force, N."""

    def __init__(self, controller: ForceController):
        self.controller = controller
        self.name = controller.name

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes."""
        self.controller.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces of shape ``(N, 1)`` (float32, the continuous envs' action dtype)."""
        u = self.controller.force_batch(state_columns(obs)).astype(np.float32)
        self.controller.commanded(u.astype(np.float64))
        return u[:, None]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Force of shape ``(1,)``."""
        return self.act_batch(np.asarray(obs, dtype=np.float64)[None, :])[0]


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped into ``[-pi, pi)``."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi
