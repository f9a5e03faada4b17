"""What a reward shaping is: a per-step term added to the environment's reward.

A :class:`Shaping` works on batches (one row per environment) and carries one number per
environment from step to step (the potential of the last observation for potential-based
shaping). The wrappers in :mod:`cartpole_lab.shaping.wrappers` drive it; the shaping itself never
sees an environment.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium.vector import AsyncVectorEnv

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

CARTPOLE_X_LIMIT = 2.4
"""Track half-length at which Gymnasium's CartPole terminates, m."""

CARTPOLE_THETA_LIMIT = 12 * 2 * math.pi / 360
"""Angle at which Gymnasium's CartPole terminates, rad (12 degrees)."""


@dataclass(frozen=True)
class ShapingContext:
    """What a shaping needs to know about its task.

    Parameters
    ----------
    params : CartPoleParams
        Nominal physical model (the LQR and the energies are computed on it).
    x_limit : float or None
        Track half-length at which an episode terminates, m (None: no track limit).
    theta_limit : float or None
        Angle at which an episode terminates, rad (None: no angle limit, as in swing-up).
    """

    params: CartPoleParams = field(default_factory=CartPoleParams)
    x_limit: float | None = CARTPOLE_X_LIMIT
    theta_limit: float | None = CARTPOLE_THETA_LIMIT

    def __post_init__(self) -> None:
        if not isinstance(self.params, CartPoleParams):
            raise ConfigError(f"params: expected CartPoleParams, got {self.params!r}")
        for option in ("x_limit", "theta_limit"):
            value = getattr(self, option)
            if value is not None:
                positive_number(option, value)

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> ShapingContext:
        """Read the model and the termination limits from an environment (single or vector).

        Looks at ``env.unwrapped`` for the nominal model ``base_params`` or ``params`` (a
        :class:`CartPoleParams`; CartPole-v1's defaults otherwise: a randomized env's drawn
        parameters are not used, the potential stays one fixed function), and for the limits in
        ``task.x_limit`` / ``task.theta_limit`` (cartpole_lab envs) or ``x_threshold`` /
        ``theta_threshold_radians`` (Gymnasium's names). A missing or non-finite angle limit means
        "none" (swing-up). ``overrides`` (``params``, ``x_limit``, ``theta_limit``) win.
        """
        limits_given = {"x_limit", "theta_limit"} <= set(overrides)
        if isinstance(getattr(env, "unwrapped", env), AsyncVectorEnv) and not limits_given:
            raise ConfigError(
                "env: an AsyncVectorEnv does not tell its sub-envs' limits; pass x_limit= and theta_limit= "
                "(and params=), or shape the sub-environments (gymnasium.make_vec(..., shaping=...))"
            )
        params = _attribute(env, "base_params")
        if not isinstance(params, CartPoleParams):
            params = _attribute(env, "params")
        if not isinstance(params, CartPoleParams):
            params = CartPoleParams()
        task = _attribute(env, "task")
        if task is not None and hasattr(task, "x_limit"):
            x_limit = _limit(task.x_limit)
            theta_limit = _limit(getattr(task, "theta_limit", None))
        else:
            x_limit = _limit(_attribute(env, "x_threshold", CARTPOLE_X_LIMIT))
            theta_limit = _limit(_attribute(env, "theta_threshold_radians"))
        values: dict[str, Any] = {"params": params, "x_limit": x_limit, "theta_limit": theta_limit}
        unknown = sorted(set(overrides) - set(values))
        if unknown:
            raise ConfigError(
                f"unknown context option(s) {', '.join(unknown)}; known are {', '.join(values)}"
            )
        values.update(overrides)
        return cls(**values)


def _attribute(env: Any, name: str, default: Any = None) -> Any:
    """``name`` of the unwrapped env; for a vector env of sub-envs (sync), of the first one."""
    base = getattr(env, "unwrapped", env)
    if hasattr(base, name):
        return getattr(base, name)
    subs = getattr(base, "envs", None)
    if subs:
        return getattr(subs[0].unwrapped, name, default)
    return default


def positive_number(option: str, value: Any) -> float:
    """``value`` as a float if it is a finite positive number, else ``ValueError`` naming ``option``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise ConfigError(f"{option}: expected a positive number, got {value!r}")
    return float(value)


def non_negative_number(option: str, value: Any) -> float:
    """``value`` as a float if it is a finite number >= 0, else ``ValueError`` naming ``option``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{option}: expected a non-negative number, got {value!r}")
    if value < 0:
        raise ConfigError(f"{option}: expected a non-negative number, got {value!r}")
    return float(value)


def _limit(value: Any) -> float | None:
    if value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) and number > 0 else None


class Shaping(abc.ABC):
    """A reward shaping on batches of transitions.

    The wrappers call :meth:`start` with the first observations of new episodes and
    :meth:`term` on every step; the value returned with the term (``carried``) comes back on the
    next step. Contract: the ``carried`` returned by :meth:`term` for ``next_obs`` equals
    ``start(next_obs)``, so a wrapper can restart an episode (autoreset) without another call.

    Attributes
    ----------
    name : str
        Registry name.
    policy_invariant : bool
        True when the shaping provably keeps the optimal policies (potential-based shaping).
    """

    name: str = "shaping"
    policy_invariant: bool = False

    @abc.abstractmethod
    def start(self, obs: np.ndarray) -> np.ndarray:
        """Carried values, shape ``(N,)``, for first observations ``obs`` of shape ``(N, 4)``."""

    @abc.abstractmethod
    def term(
        self, carried: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Shaping terms ``(N,)`` of the transitions into ``next_obs`` and the new carried values."""

    def start_one(self, obs: np.ndarray) -> float:
        """:meth:`start` for one observation (the single-env wrapper's path)."""
        return float(self.start(as_batch(obs))[0])

    def term_one(self, carried: float, next_obs: np.ndarray, terminated: bool) -> tuple[float, float]:
        """:meth:`term` for one transition (the single-env wrapper's path)."""
        term, new = self.term(np.array([carried]), as_batch(next_obs), np.array([terminated]))
        return float(term[0]), float(new[0])


class Potential(abc.ABC):
    """A potential ``Phi(s)`` on observations: ``potential(obs[N, 4]) -> (N,)`` (float64).

    Attributes
    ----------
    name : str
        Registry name.
    """

    name: str = "potential"

    @abc.abstractmethod
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``Phi`` of each row of ``obs`` (shape ``(N, 4)`` or ``(4,)``)."""

    def one(self, obs: np.ndarray) -> float:
        """``Phi`` of one observation as a float (subclasses override it with scalar math)."""
        return float(self(obs)[0])


class PotentialShaping(Shaping):
    """Potential-based shaping (Ng, Harada and Russell 1999): ``F = gamma Phi(s') - Phi(s)``.

    ``Phi`` of a terminal state is 0 (so the shaped return of every episode differs from the
    original one by ``-Phi(s_0)`` plus, if it was truncated, ``gamma^T Phi(s_T)``); a truncated
    state is not terminal, its potential counts. This is what keeps the optimal policies of the
    discounted task with discount ``gamma`` unchanged.

    Parameters
    ----------
    potential : Potential
        The potential.
    gamma : float
        Discount of the learner, in ``(0, 1]``: must be the agent's discount for the invariance.
    """

    policy_invariant = True

    def __init__(self, potential: Potential, gamma: float = 0.99) -> None:
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not (0.0 < gamma <= 1.0):
            raise ConfigError(f"gamma: expected a number in (0, 1], got {gamma!r}")
        self.potential = potential
        self.gamma = float(gamma)
        self.name = potential.name

    def start(self, obs: np.ndarray) -> np.ndarray:
        """``Phi(obs)``."""
        return self.potential(obs)

    def term(
        self, carried: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``gamma * Phi(s') * (1 - terminated) - Phi(s)`` and ``Phi(s')``."""
        phi_next = self.potential(next_obs)
        term = self.gamma * np.where(terminated, 0.0, phi_next) - carried
        return term, phi_next

    def start_one(self, obs: np.ndarray) -> float:
        """``Phi(obs)`` for one observation."""
        return self.potential.one(obs)

    def term_one(self, carried: float, next_obs: np.ndarray, terminated: bool) -> tuple[float, float]:
        """The term of one transition, in scalar arithmetic."""
        phi_next = self.potential.one(next_obs)
        return (0.0 if terminated else self.gamma * phi_next) - carried, phi_next


class Bonus(abc.ABC):
    """A state bonus ``b(s')`` added to the reward of every transition into ``s'``.

    Not potential-based: it can change the optimal policy.
    """

    name: str = "bonus"

    @abc.abstractmethod
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``b`` of each row of ``obs`` (shape ``(N, 4)``)."""

    def one(self, obs: np.ndarray) -> float:
        """``b`` of one observation as a float (subclasses override it with scalar math)."""
        return float(self(obs)[0])


class BonusShaping(Shaping):
    """Shaping by a state bonus on the next observation: ``F = b(s')`` (NOT policy-invariant)."""

    policy_invariant = False

    def __init__(self, bonus: Bonus) -> None:
        self.bonus = bonus
        self.name = bonus.name

    def start(self, obs: np.ndarray) -> np.ndarray:
        """Zeros: a bonus carries nothing."""
        return np.zeros(np.shape(obs)[0] if np.ndim(obs) == 2 else 1)

    def term(
        self, carried: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``b(s')`` (also on terminal transitions) and zeros."""
        return self.bonus(next_obs), np.zeros_like(carried)

    def start_one(self, obs: np.ndarray) -> float:
        """0."""
        return 0.0

    def term_one(self, carried: float, next_obs: np.ndarray, terminated: bool) -> tuple[float, float]:
        """``b(s')`` and 0."""
        return self.bonus.one(next_obs), 0.0


def as_state(obs: Any) -> tuple[float, float, float, float]:
    """One observation (4 components, or 5 for ``"trig"``) as the state ``(x, x_dot, theta, theta_dot)``."""
    values = obs.tolist() if isinstance(obs, np.ndarray) else list(obs)
    if len(values) == 4:
        return values[0], values[1], values[2], values[3]
    if len(values) == 5:
        return values[0], values[1], math.atan2(values[3], values[2]), values[4]
    raise ValueError(f"obs: expected a state of 4 components (or 5 for trig), got {len(values)}")


def as_batch(obs: np.ndarray) -> np.ndarray:
    """Observations as states: a float64 array of shape ``(N, 4)`` ``[x, x_dot, theta, theta_dot]``.

    Accepts ``(4,)`` / ``(N, 4)`` states and the swing-up task's ``"trig"`` observations
    ``[x, x_dot, cos theta, sin theta, theta_dot]`` (``(5,)`` / ``(N, 5)``), whose angle is
    recovered with ``atan2``.
    """
    s = np.asarray(obs, dtype=np.float64)
    if s.ndim == 1:
        s = s[None, :]
    if s.shape[-1] == 5:
        s = np.column_stack([s[:, 0], s[:, 1], np.arctan2(s[:, 3], s[:, 2]), s[:, 4]])
    elif s.shape[-1] != 4:
        raise ValueError(f"obs: expected states of 4 components (or 5 for trig), got shape {np.shape(obs)}")
    return s
