"""Real-world effects of the environments, declared as validated data.

An :class:`Effects` value says which effects act on an environment: domain randomization of the
physical parameters, sensor noise, observation delay, actuator latency, force noise and
saturation, pushes, and the history of commanded actions appended to the observation. It is plain
data (build it from a ``dict`` with :meth:`Effects.from_dict`),
validated on construction: a bad option raises ``ValueError`` naming it. All effects are off by
default, and an environment with every effect off runs its plain fast path.

The order in which the effects act on one step is documented in ``docs/environments.md``:
the action becomes a commanded force, which waits ``actuator_latency`` steps, gets Gaussian
``force_noise`` and is clipped at ``force_limit`` (saturation); a cart push adds its force over
the step, a pole push kicks the pole's angular velocity; the model integrates one step; the
observation is the state of ``observation_delay`` steps ago plus Gaussian ``sensor_noise``, followed
by the last ``history_actions`` commanded actions (:mod:`cartpole_lab.envs.history`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

PushTarget = Literal["cart", "pole"]
PUSH_TARGETS: tuple[str, ...] = get_args(PushTarget)
"""What a push acts on: ``"cart"`` (an impulse, N s) or ``"pole"`` (a kick of angular velocity, rad/s)."""

RANDOMIZABLE: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(CartPoleParams) if f.name != "integrator"
)
"""Physical parameters that domain randomization may draw (every numeric field of CartPoleParams)."""

STATE_COMPONENTS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")


def _number(option: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{option}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{option}: expected a finite number, got {value!r}")
    return float(value)


def _non_negative(option: str, value: Any) -> float:
    number = _number(option, value)
    if number < 0:
        raise ConfigError(f"{option}: expected a non-negative number, got {value!r}")
    return number


def _steps(option: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(f"{option}: expected a non-negative integer number of steps, got {value!r}")
    return int(value)


def _target(option: str, value: Any) -> PushTarget:
    if value not in PUSH_TARGETS:
        raise ConfigError(f"{option}: expected one of {', '.join(PUSH_TARGETS)}, got {value!r}")
    return value


def _from_mapping(cls: type, option: str, data: Any) -> Any:
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{option}: expected a mapping of {cls.__name__} fields, got {data!r}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"{option}: unknown key(s) {', '.join(map(str, unknown))}; "
            f"known keys are {', '.join(sorted(known))}"
        )
    try:
        return cls(**data)
    except TypeError as exc:
        raise ConfigError(f"{option}: {exc}") from None


@dataclass(frozen=True)
class ScheduledPush:
    """A push at a given step of every episode.

    Parameters
    ----------
    step : int
        Index of the step (0 = the first ``step()`` after ``reset()``) during which it acts.
    magnitude : float
        Signed size: for ``target="cart"`` an impulse in N s, applied as the force
        ``magnitude / dt`` over that step; for ``target="pole"`` an instantaneous change of the
        pole's angular velocity in rad/s (a tap on the pole; the cart's velocity is unchanged).
    target : {"cart", "pole"}
        What is pushed.
    """

    step: int
    magnitude: float
    target: PushTarget = "cart"

    def __post_init__(self) -> None:
        object.__setattr__(self, "step", _steps("pushes.step", self.step))
        object.__setattr__(self, "magnitude", _number("pushes.magnitude", self.magnitude))
        object.__setattr__(self, "target", _target("pushes.target", self.target))


@dataclass(frozen=True)
class RandomPushes:
    """Pushes at random times: a Poisson process of ``rate`` pushes per second.

    Each step carries a push with probability ``1 - exp(-rate * dt)``; its sign is random (equally
    likely), its size ``magnitude`` (same units as :class:`ScheduledPush`).
    """

    rate: float
    magnitude: float
    target: PushTarget = "cart"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _non_negative("random_pushes.rate", self.rate))
        object.__setattr__(self, "magnitude", _non_negative("random_pushes.magnitude", self.magnitude))
        object.__setattr__(self, "target", _target("random_pushes.target", self.target))

    def probability(self, dt: float) -> float:
        """Probability that one step of length ``dt`` carries a push."""
        return -math.expm1(-self.rate * dt)


@dataclass(frozen=True)
class Effects:
    """Every real-world effect of an environment (all off by default).

    Parameters
    ----------
    randomize : mapping of str to (low, high)
        Domain randomization: at each reset each named physical parameter (a numeric field of
        :class:`~cartpole_lab.model.CartPoleParams`) is drawn uniformly from ``[low, high]`` with the
        environment's generator; the drawn values are reported in ``info["params"]``.
    sensor_noise : float or 4 floats
        Standard deviation of zero-mean Gaussian noise added to each observed state component
        ``[x, x_dot, theta, theta_dot]`` (one number applies to all four).
    observation_delay : int
        The observation is the (noisy) state of this many steps ago (the initial state until then).
    actuator_latency : int
        The force applied is the one commanded this many steps ago (0 N until then).
    randomize_latency : (int, int) or None
        Domain randomization of the actuator latency: at each reset the latency is drawn uniformly
        from the integers ``low, ..., high`` with the environment's generator (after the
        randomized parameters), reported in ``info["actuator_latency"]`` at reset. Exclusive with
        a non-zero ``actuator_latency``.
    force_noise : float
        Standard deviation of zero-mean Gaussian noise added to the commanded force, N.
    force_limit : float or None
        Actuator saturation: the applied force is clipped to ``[-force_limit, +force_limit]`` N.
    pushes : sequence of ScheduledPush (or mappings)
        Pushes at fixed steps of every episode.
    random_pushes : RandomPushes (or mapping) or None
        Pushes at random times.
    history_actions : int
        Append the last ``history_actions`` commanded actions to the observation, most recent
        first, each as its force divided by ``force_mag`` (a discrete action's unit force, e.g.
        -1 / +1; a continuous force in [-1, 1]), 0 before the episode's first steps. They are the
        commands as sent, before latency, noise and saturation: with ``actuator_latency`` d <= k
        the observation holds every command still in flight, so a delayed plant is Markov in it.
        The observation space grows by ``history_actions`` entries after the task's own.
    history_observations : int
        Then append the previous ``history_observations`` observations of the task (as observed:
        delayed and noisy), most recent first; at the start of an episode they repeat its first
        observation.
    """

    randomize: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    observation_delay: int = 0
    actuator_latency: int = 0
    randomize_latency: tuple[int, int] | None = None
    force_noise: float = 0.0
    force_limit: float | None = None
    pushes: tuple[ScheduledPush, ...] = ()
    random_pushes: RandomPushes | None = None
    history_actions: int = 0
    history_observations: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "randomize", _validate_randomize(self.randomize))
        set_(self, "sensor_noise", _validate_sensor_noise(self.sensor_noise))
        set_(self, "observation_delay", _steps("observation_delay", self.observation_delay))
        set_(self, "actuator_latency", _steps("actuator_latency", self.actuator_latency))
        set_(self, "history_actions", _steps("history_actions", self.history_actions))
        set_(self, "history_observations", _steps("history_observations", self.history_observations))
        if self.randomize_latency is not None:
            bounds = _validate_latency_range(self.randomize_latency, self.actuator_latency)
            set_(self, "randomize_latency", bounds)
        set_(self, "force_noise", _non_negative("force_noise", self.force_noise))
        if self.force_limit is not None:
            limit = _number("force_limit", self.force_limit)
            if limit <= 0:
                raise ConfigError(
                    f"force_limit: expected a positive number of newtons, got {self.force_limit!r}"
                )
            set_(self, "force_limit", limit)
        if isinstance(self.pushes, (str, bytes)) or not isinstance(self.pushes, Sequence):
            raise ConfigError(f"pushes: expected a list of scheduled pushes, got {self.pushes!r}")
        pushes = tuple(_from_mapping(ScheduledPush, "pushes", p) for p in self.pushes)
        set_(self, "pushes", tuple(sorted(pushes, key=lambda p: p.step)))
        if self.random_pushes is not None:
            set_(self, "random_pushes", _from_mapping(RandomPushes, "random_pushes", self.random_pushes))

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Effects:
        """Build from a mapping; unknown keys raise ``ValueError`` naming them."""
        return _from_mapping(cls, "effects", data)

    @classmethod
    def coerce(cls, value: Effects | Mapping[str, Any] | None) -> Effects:
        """An :class:`Effects` from an instance, a mapping or ``None`` (no effect)."""
        if value is None:
            return cls()
        return cls.from_dict(value)

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` (JSON-friendly) of the options."""
        return {
            "randomize": {k: list(v) for k, v in self.randomize.items()},
            "sensor_noise": list(self.sensor_noise),
            "observation_delay": self.observation_delay,
            "actuator_latency": self.actuator_latency,
            "randomize_latency": list(self.randomize_latency) if self.randomize_latency else None,
            "force_noise": self.force_noise,
            "force_limit": self.force_limit,
            "pushes": [dataclasses.asdict(p) for p in self.pushes],
            "random_pushes": dataclasses.asdict(self.random_pushes) if self.random_pushes else None,
            "history_actions": self.history_actions,
            "history_observations": self.history_observations,
        }

    # --- what is on ---------------------------------------------------------------------
    @property
    def noisy(self) -> bool:
        """True when an effect draws random numbers at every step."""
        return (
            any(s > 0 for s in self.sensor_noise)
            or self.force_noise > 0
            or (
                self.random_pushes is not None
                and self.random_pushes.rate > 0
                and self.random_pushes.magnitude > 0
            )
        )

    @property
    def active(self) -> bool:
        """True when any effect is on (the environment then leaves its plain fast path)."""
        return bool(
            self.randomize
            or self.noisy
            or self.observation_delay
            or self.actuator_latency
            or self.randomize_latency
            or self.force_limit is not None
            or self.pushes
            or self.history_actions
            or self.history_observations
        )


def _validate_randomize(value: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"randomize: expected a mapping of parameter name to (low, high), got {value!r}")
    out: dict[str, tuple[float, float]] = {}
    for name in sorted(value):
        option = f"randomize.{name}"
        if name not in RANDOMIZABLE:
            raise ConfigError(f"{option}: unknown parameter; randomizable ones are {', '.join(RANDOMIZABLE)}")
        bounds = value[name]
        if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence) or len(bounds) != 2:
            raise ConfigError(f"{option}: expected a (low, high) pair, got {bounds!r}")
        low, high = _number(option, bounds[0]), _number(option, bounds[1])
        if low > high:
            raise ConfigError(f"{option}: low {low!r} is greater than high {high!r}")
        for bound in (low, high):
            try:
                CartPoleParams(**{name: bound})
            except ValueError as exc:
                raise ConfigError(f"{option}: bound {bound!r} is not a valid value ({exc})") from None
        out[name] = (low, high)
    return out


def _validate_latency_range(value: Any, fixed: int) -> tuple[int, int]:
    option = "randomize_latency"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise ConfigError(f"{option}: expected a (low, high) pair of steps, got {value!r}")
    low, high = _steps(f"{option}.low", value[0]), _steps(f"{option}.high", value[1])
    if low > high:
        raise ConfigError(f"{option}: low {low} is greater than high {high}")
    if fixed:
        raise ConfigError(f"{option}: given with actuator_latency={fixed}; give one of them")
    return low, high


def _validate_sensor_noise(value: Any) -> tuple[float, float, float, float]:
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(STATE_COMPONENTS))
        if unknown:
            raise ConfigError(
                f"sensor_noise: unknown component(s) {', '.join(map(str, unknown))}; "
                f"known are {', '.join(STATE_COMPONENTS)}"
            )
        value = [value.get(c, 0.0) for c in STATE_COMPONENTS]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 4
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 4:
        raise ConfigError(
            f"sensor_noise: expected one number or 4 (x, x_dot, theta, theta_dot), got {value!r}"
        )
    comps = tuple(_non_negative(f"sensor_noise.{c}", v) for c, v in zip(STATE_COMPONENTS, value, strict=True))
    return comps  # type: ignore[return-value]


EFFECT_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Effects))
PARAM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CartPoleParams))


def split_options(
    params: CartPoleParams | Mapping[str, Any] | None,
    effects: Effects | Mapping[str, Any] | None,
    overrides: Mapping[str, Any],
) -> tuple[CartPoleParams, Effects]:
    """Resolve an environment's ``params=``, ``effects=`` and per-field keyword arguments.

    Per-field keywords (``pole_mass=0.2``, ``sensor_noise=0.01``, …) override the fields of
    ``params`` / ``effects``; any other keyword raises ``ValueError`` naming it.
    """
    unknown = sorted(set(overrides) - set(EFFECT_FIELDS) - set(PARAM_FIELDS))
    if unknown:
        raise ConfigError(
            f"unknown option(s) {', '.join(unknown)}; physical parameters are {', '.join(PARAM_FIELDS)}, "
            f"effects are {', '.join(EFFECT_FIELDS)}"
        )
    if params is None:
        base = CartPoleParams()
    elif isinstance(params, CartPoleParams):
        base = params
    elif isinstance(params, Mapping):
        base = CartPoleParams.from_dict(dict(params))
    else:
        raise ConfigError(f"params: expected CartPoleParams or a mapping, got {params!r}")
    param_changes = {k: v for k, v in overrides.items() if k in PARAM_FIELDS}
    if param_changes:
        base = base.replace(**param_changes)
    eff = Effects.coerce(effects)
    effect_changes = {k: v for k, v in overrides.items() if k in EFFECT_FIELDS}
    if effect_changes:
        eff = Effects.from_dict({**_fields(eff), **effect_changes})
    return base, eff


def _fields(effects: Effects) -> dict[str, Any]:
    return {f.name: getattr(effects, f.name) for f in dataclasses.fields(effects)}
