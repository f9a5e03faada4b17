"""Shapings by name: ``make_shaped(env, "lyapunov")``, ``apply_shaping(env, shaping, options)``."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
from gymnasium.vector import VectorEnv

from cartpole_lab.errors import ConfigError
from cartpole_lab.shaping.base import BonusShaping, PotentialShaping, Shaping, ShapingContext
from cartpole_lab.shaping.bonuses import HuberBonus, UprightCentredBonus
from cartpole_lab.shaping.potentials import BarrierPotential, EnergyPotential, LyapunovPotential
from cartpole_lab.shaping.wrappers import ShapedReward, ShapedRewardVector

DEFAULT_GAMMA = 0.99
"""Discount used by potential-based shapings unless told otherwise (the agents' default)."""

NO_SHAPING = "none"
"""The name that means "no shaping" (the environment is returned unchanged)."""

CONTEXT_OPTIONS: tuple[str, ...] = ("params", "x_limit", "theta_limit")
"""Options that override what is read from the environment (see :class:`ShapingContext`)."""


@dataclass(frozen=True)
class ShapingSpec:
    """A registered shaping: the class that builds its potential or bonus, and what it is."""

    name: str
    factory: type
    potential_based: bool
    description: str

    def options(self) -> tuple[str, ...]:
        """Names of the keyword options of the factory (besides ``context``)."""
        sig = inspect.signature(self.factory)
        return tuple(p for p in sig.parameters if p != "context")


_SHAPINGS: dict[str, ShapingSpec] = {}


def register_shaping(name: str, factory: type, potential_based: bool, description: str) -> None:
    """Register a potential (``potential_based=True``) or bonus class under ``name``.

    ``factory(context, **options)`` must return a :class:`~cartpole_lab.shaping.base.Potential`
    or a :class:`~cartpole_lab.shaping.base.Bonus`.
    """
    if name == NO_SHAPING or name in _SHAPINGS:
        raise ValueError(f"shaping {name!r} is already registered")
    _SHAPINGS[name] = ShapingSpec(name, factory, potential_based, description)


register_shaping(
    "lyapunov", LyapunovPotential, True, "potential -c s'Ps from the LQR Riccati solution (policy-invariant)"
)
register_shaping(
    "energy",
    EnergyPotential,
    True,
    "potential -|E - E_up| / E_up: pole energy vs upright (swing-up, invariant)",
)
register_shaping(
    "barrier",
    BarrierPotential,
    True,
    "barrier potential on the track and angle limits, after Nilaksh et al. 2024 (policy-invariant)",
)
register_shaping(
    "upright-centred",
    UprightCentredBonus,
    False,
    "bonus for an upright pole and a centred cart, as the report describes (NOT policy-invariant)",
)
register_shaping(
    "huber", HuberBonus, False, "Huber penalty on the state, after Mishra & Arora 2023 (NOT policy-invariant)"
)


def known_shapings() -> dict[str, str]:
    """Registered shaping names with a one-line description (``"none"`` included)."""
    known = {NO_SHAPING: "no shaping: the environment's reward"}
    known.update({name: spec.description for name, spec in _SHAPINGS.items()})
    return known


def _spec(name: Any) -> ShapingSpec:
    if not isinstance(name, str) or name not in _SHAPINGS:
        raise ConfigError(f"shaping: unknown name {name!r}; known are {', '.join(known_shapings())}")
    return _SHAPINGS[name]


def make_shaping(
    name: str, context: ShapingContext | None = None, gamma: float = DEFAULT_GAMMA, **options: Any
) -> Shaping:
    """Build the :class:`Shaping` called ``name`` for a task described by ``context``.

    ``gamma`` matters only to potential-based shapings (it must be the learner's discount);
    ``options`` are the keyword arguments of the potential or bonus class (``scale``, ``form``,
    ...), unknown ones raise ``ValueError`` naming them.
    """
    spec = _spec(name)
    allowed = spec.options()
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ConfigError(
            f"shaping {name!r}: unknown option(s) {', '.join(unknown)}; "
            f"known are gamma, {', '.join((*allowed, *CONTEXT_OPTIONS))}"
        )
    made = spec.factory(context or ShapingContext(), **options)
    if spec.potential_based:
        return PotentialShaping(made, gamma=gamma)
    return BonusShaping(made)


def make_shaped(env: Any, name: str, gamma: float = DEFAULT_GAMMA, **options: Any) -> Any:
    """Wrap a single or vector environment with the shaping called ``name``.

    The model and the termination limits are read from ``env`` (see
    :meth:`ShapingContext.from_env`); ``params``, ``x_limit`` and ``theta_limit`` in ``options``
    override them; the other options go to the potential or bonus. ``"none"`` returns ``env``.

    Returns
    -------
    ShapedReward or ShapedRewardVector
        The wrapped environment (``env`` itself for ``"none"``).
    """
    if name == NO_SHAPING:
        return env
    _spec(name)
    context_overrides = {k: options.pop(k) for k in CONTEXT_OPTIONS if k in options}
    context = ShapingContext.from_env(env, **context_overrides)
    shaping = make_shaping(name, context, gamma=gamma, **options)
    if isinstance(env, VectorEnv):
        return ShapedRewardVector(env, shaping)
    if isinstance(env, gym.Env):
        return ShapedReward(env, shaping)
    raise ValueError(f"env: expected a gymnasium Env or VectorEnv, got {type(env).__name__}")


def shaping_wrapper(name: str, gamma: float = DEFAULT_GAMMA, **options: Any) -> Callable[[Any], Any]:
    """A function ``env -> make_shaped(env, name, gamma, **options)`` (checked now, applied later)."""
    if name != NO_SHAPING:
        spec = _spec(name)
        unknown = sorted(set(options) - set(spec.options()) - set(CONTEXT_OPTIONS))
        if unknown:
            raise ConfigError(f"shaping {name!r}: unknown option(s) {', '.join(unknown)}")

    def wrap(env: Any) -> Any:
        return make_shaped(env, name, gamma=gamma, **dict(options))

    return wrap


def apply_shaping(
    env: Any,
    shaping: str | Mapping[str, Any] | None,
    shaping_options: Mapping[str, Any] | None = None,
    *,
    gamma: float | None = None,
) -> Any:
    """What environment constructors and trainers call for a ``shaping=`` argument.

    Parameters
    ----------
    env : gymnasium.Env or gymnasium.vector.VectorEnv
        The environment to wrap.
    shaping : str, mapping or None
        A registered name, or a mapping ``{"name": NAME, **options}`` (the form of a study
        file's ``shaping`` table). None, ``"none"`` or an empty mapping: no shaping, ``env`` is
        returned unchanged.
    shaping_options : mapping, optional
        Options with a name given as a string (``gamma``, ``scale``, ...).
    gamma : float, optional
        The learner's discount, used when the options do not set ``gamma`` (0.99 otherwise).
    """
    name, options = parse_shaping(shaping, shaping_options)
    if name == NO_SHAPING:
        return env
    discount = options.pop("gamma", DEFAULT_GAMMA if gamma is None else gamma)
    return make_shaped(env, name, gamma=discount, **options)


def parse_shaping(
    shaping: str | Mapping[str, Any] | None, shaping_options: Mapping[str, Any] | None = None
) -> tuple[str, dict[str, Any]]:
    """``(name, options)`` of a shaping given as a name or a ``{"name": ..., **options}`` mapping.

    Names are checked (``ValueError`` listing the known ones); ``"none"`` stands for no shaping.
    """
    options = dict(shaping_options or {})
    if isinstance(shaping, Mapping):
        inline = dict(shaping)
        if options:
            raise ConfigError("shaping_options: give options in the shaping mapping or here, not both")
        name = inline.pop("name", None)
        options = inline
        if name is None:
            if options:
                raise ConfigError(f"shaping: options ({', '.join(options)}) without a shaping name")
            return NO_SHAPING, {}
    else:
        name = NO_SHAPING if shaping is None else shaping
    if name == NO_SHAPING:
        if options:
            raise ConfigError(f"shaping_options: given ({', '.join(options)}) but no shaping is selected")
        return NO_SHAPING, {}
    _spec(name)
    return name, options


def shaping_env_kwargs(
    shaping: str | Mapping[str, Any] | None,
    shaping_options: Mapping[str, Any] | None = None,
    gamma: float | None = None,
) -> dict[str, Any]:
    """``shaping=`` / ``shaping_options=`` keyword arguments of ``gymnasium.make`` (cartpole_lab envs).

    ``shaping`` as for :func:`apply_shaping` (a name or a ``{"name": ..., **options}`` mapping);
    no shaping gives ``{}``. ``gamma`` (the learner's discount) becomes the shaping's discount
    unless the options set one. Names are checked now (``ValueError`` listing the known ones).
    """
    name, options = parse_shaping(shaping, shaping_options)
    if name == NO_SHAPING:
        return {}
    if gamma is not None:
        options.setdefault("gamma", gamma)
    return {"shaping": name, "shaping_options": options}


def with_shaping(env_factory: Callable[..., Any]) -> Callable[..., Any]:
    """An env constructor that also takes ``shaping=`` and ``shaping_options=``.

    ``with_shaping(BalanceEnv)(shaping="lyapunov", **kwargs)`` is
    ``apply_shaping(BalanceEnv(**kwargs), "lyapunov")``. Register the result as an ``entry_point``
    or ``vector_entry_point`` so that ``gymnasium.make(id, shaping=...)`` and
    ``gymnasium.make_vec(id, ..., shaping=...)`` return shaped environments (inside Gymnasium's own
    ``TimeLimit`` / checker wrappers). The factory keeps ``env_factory``'s ``metadata`` (render
    modes) for ``gymnasium.make``.
    """

    def make(
        *args: Any, shaping: Any = None, shaping_options: Mapping[str, Any] | None = None, **kwargs: Any
    ) -> Any:
        return apply_shaping(env_factory(*args, **kwargs), shaping, shaping_options)

    make.__name__ = make.__qualname__ = f"shaped_{getattr(env_factory, '__name__', 'env')}"
    make.__doc__ = f"{getattr(env_factory, '__name__', 'env')} with ``shaping=`` / ``shaping_options=``."
    make.metadata = getattr(env_factory, "metadata", {})  # type: ignore[attr-defined]
    return make
