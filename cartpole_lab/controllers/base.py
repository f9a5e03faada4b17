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
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

STATE_OBSERVATION = ("x", "x_dot", "theta", "theta_dot")
"""The observation layout of the balance tasks, Gymnasium's CartPole and the swing-up's ``"angle"``."""

TRIG_OBSERVATION = ("x", "x_dot", "cos theta", "sin theta", "theta_dot")
"""The observation layout of an environment made with ``observation="trig"``."""


@dataclass(frozen=True)
class PolicyInterface:
    """What a policy consumes and produces, or what an environment gives and takes.

    Attributes
    ----------
    observation : tuple of str or None
        The names of the observation's components, in order; ``None``: any observation.
    action : {"discrete", "continuous"}
        Action indices, or the force in newtons.
    forces : tuple of float or None
        Discrete: the force of each action, N (``None``: only their number is known).
    n_actions : int or None
        Discrete: the number of actions.
    force_range : tuple of float or None
        Continuous: the lowest and highest force, N.
    """

    observation: tuple[str, ...] | None
    action: str
    forces: tuple[float, ...] | None = None
    n_actions: int | None = None
    force_range: tuple[float, float] | None = None

    def describe(self) -> str:
        """E.g. ``"2 actions {-10 N, +10 N} with observation [x, x_dot, theta, theta_dot]"``."""
        if self.action == "continuous":
            low, high = self.force_range if self.force_range is not None else (None, None)
            head = "a continuous force" + (f" in [{low:g}, {high:g}] N" if low is not None else "")
        else:
            n = self.n_actions if self.n_actions is not None else len(self.forces or ())
            head = f"{n} action{'s' if n != 1 else ''}"
            if self.forces is not None:
                head += " {" + ", ".join(f"{f:+g} N" if f else "0 N" for f in self.forces) + "}"
        obs = (
            "any observation" if self.observation is None else f"observation [{', '.join(self.observation)}]"
        )
        return f"{head} with {obs}"

    def mismatch(self, env: PolicyInterface) -> str | None:
        """Why a policy with this interface cannot act on an environment with interface ``env``.

        ``None`` when it can: same observation layout, same action kind and, for discrete
        actions, as many actions pushing the same ways (the forces' signs; their strength may
        differ, as on a plant with another ``force_mag``).
        """
        if (
            self.observation is not None
            and env.observation is not None
            and self.observation != env.observation
            # generic names (obs[i], a network's inputs) say only how many entries there are
            and not (
                (_generic(self.observation) or _generic(env.observation))
                and len(self.observation) == len(env.observation)
            )
        ):
            return "observation"
        if self.action != env.action:
            return "action kind"
        if self.action == "discrete":
            if self.n_actions is not None and env.n_actions is not None and self.n_actions != env.n_actions:
                return "number of actions"
            if self.forces is not None and env.forces is not None:
                if [np.sign(f) for f in self.forces] != [np.sign(f) for f in env.forces]:
                    return "action forces"
        return None


def _generic(names: tuple[str, ...]) -> bool:
    """Whether an observation layout names only positions (``obs[0]``, ...), not quantities."""
    return all(n.startswith("obs[") for n in names)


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
        clipped: np.ndarray = np.clip(force, -limit, limit)
        return clipped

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
            raise ConfigError(f"forces: expected at least two allowed forces, got {forces!r}")
        self.name = controller.name
        self.interface = PolicyInterface(
            STATE_OBSERVATION, "discrete", tuple(float(f) for f in self.forces), len(self.forces)
        )

    def reset(self, n: int = 1) -> None:
        """Start ``n`` new episodes."""
        self.controller.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Action indices of shape ``(N,)`` for observations of shape ``(N, 4)``."""
        u = self.controller.force_batch(state_columns(obs))
        index: np.ndarray = np.argmin(np.abs(u[:, None] - self.forces[None, :]), axis=1)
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
        f = float(controller.params.force_mag)
        self.interface = PolicyInterface(STATE_OBSERVATION, "continuous", force_range=(-f, f))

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
        force: np.ndarray = self.act_batch(np.asarray(obs, dtype=np.float64)[None, :])[0]
        return force


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped into ``[-pi, pi)``."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi
