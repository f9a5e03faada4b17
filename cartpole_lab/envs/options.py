"""Real-world effects of the environments, declared as validated data.

An :class:`Effects` value says which effects act on an environment: domain randomization of the
physical parameters, sensor noise, observation delay, actuator latency, force noise and
saturation, pushes, and the history of commanded actions appended to the observation. It is plain
data (build it from a ``dict`` with :meth:`Effects.from_dict`): a pydantic dataclass, whose field
types are the validation in Python, in a study's ``options`` and on the command line alike. A bad
option raises :class:`~cartpole_lab.validation.InvalidValueError` (a ``ValueError``) naming it,
``sensor_noise.theta: expected a non-negative number, got -1``. All effects are off by default,
and an environment with every effect off runs its plain fast path.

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
from typing import Annotated, Any, Literal, NamedTuple, get_args

from pydantic import (
    AfterValidator,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    field_validator,
    model_validator,
)
from pydantic.dataclasses import dataclass

from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.validation import (
    DelaySteps,
    FiniteNumber,
    InvalidValueError,
    NonNegativeNumber,
    PositiveNumber,
    Steps,
    attach_field,
    build,
    worded_errors,
)

PushTarget = Literal["cart", "pole"]
PUSH_TARGETS: tuple[str, ...] = get_args(PushTarget)
"""What a push acts on: ``"cart"`` (an impulse, N s) or ``"pole"`` (a kick of angular velocity, rad/s)."""

RANDOMIZABLE: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(CartPoleParams) if f.name != "integrator"
)
"""Physical parameters that domain randomization may draw (every numeric field of CartPoleParams)."""

STATE_COMPONENTS: tuple[str, ...] = ("x", "x_dot", "theta", "theta_dot")

_CONFIG = ConfigDict(extra="forbid")


def _fields_of(names: Sequence[str], what: str, broadcast: bool = False) -> BeforeValidator:
    """Read a sequence (or, with ``broadcast``, one number) as the mapping ``{name: value}``, so
    that an error names the component (``sensor_noise.theta``) rather than its index."""

    def named(value: Any) -> Any:
        if broadcast and isinstance(value, (int, float)) and not isinstance(value, bool):
            return dict.fromkeys(names, value)
        if isinstance(value, Mapping):
            return value
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != len(names):
            raise ValueError(f"expected {what}, got {value!r}")
        return dict(zip(names, value, strict=True))

    return BeforeValidator(named)


MAX_SENSOR_NOISE = 1_000.0
"""Largest standard deviation of a sensor-noise component (in its own unit: m, m/s, rad, rad/s);
beyond it an observation says nothing of the state, and a controller's force overflows."""
NoiseStd = Annotated[float, Strict(), Field(ge=0, le=MAX_SENSOR_NOISE, allow_inf_nan=False)]


class SensorNoise(NamedTuple):
    """Standard deviations of the noise on each observed state component (a tuple of 4), each at
    most :data:`MAX_SENSOR_NOISE`."""

    x: NoiseStd = 0.0
    x_dot: NoiseStd = 0.0
    theta: NoiseStd = 0.0
    theta_dot: NoiseStd = 0.0


class ParameterRange(NamedTuple):
    """The ``(low, high)`` range a randomized physical parameter is drawn from."""

    low: FiniteNumber
    high: FiniteNumber


class LatencyRange(NamedTuple):
    """The ``(low, high)`` range (steps, both included) a randomized actuator latency is drawn from."""

    low: DelaySteps
    high: DelaySteps


def _ordered_latency(value: LatencyRange) -> LatencyRange:
    if value.low > value.high:
        raise ValueError(f"low {value.low} is greater than high {value.high}")
    return value


def _by_step(pushes: tuple[ScheduledPush, ...]) -> tuple[ScheduledPush, ...]:
    return tuple(sorted(pushes, key=lambda push: push.step))


SensorNoiseOption = Annotated[
    SensorNoise, _fields_of(STATE_COMPONENTS, "one number or 4 (x, x_dot, theta, theta_dot)", broadcast=True)
]
RandomizeOption = dict[str, Annotated[ParameterRange, _fields_of(("low", "high"), "a (low, high) pair")]]
LatencyRangeOption = Annotated[
    LatencyRange, _fields_of(("low", "high"), "a (low, high) pair of steps"), AfterValidator(_ordered_latency)
]


@worded_errors("pushes")
@dataclass(frozen=True, config=_CONFIG)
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

    step: Steps
    magnitude: FiniteNumber
    target: PushTarget = "cart"


@worded_errors("random_pushes")
@dataclass(frozen=True, config=_CONFIG)
class RandomPushes:
    """Pushes at random times: a Poisson process of ``rate`` pushes per second.

    Each step carries a push with probability ``1 - exp(-rate * dt)``; its sign is random (equally
    likely), its size ``magnitude`` (same units as :class:`ScheduledPush`).
    """

    rate: NonNegativeNumber
    magnitude: NonNegativeNumber
    target: PushTarget = "cart"

    def probability(self, dt: float) -> float:
        """Probability that one step of length ``dt`` carries a push."""
        return -math.expm1(-self.rate * dt)


@worded_errors()
@dataclass(frozen=True, config=_CONFIG)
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

    randomize: RandomizeOption = Field(default_factory=dict)
    sensor_noise: SensorNoiseOption = SensorNoise()
    observation_delay: DelaySteps = 0
    actuator_latency: DelaySteps = 0
    randomize_latency: LatencyRangeOption | None = None
    force_noise: NonNegativeNumber = 0.0
    force_limit: PositiveNumber | None = None
    pushes: Annotated[tuple[ScheduledPush, ...], AfterValidator(_by_step)] = ()
    random_pushes: RandomPushes | None = None
    history_actions: DelaySteps = 0
    history_observations: DelaySteps = 0

    @field_validator("randomize")
    @classmethod
    def _valid_ranges(cls, value: dict[str, ParameterRange]) -> dict[str, ParameterRange]:
        """Known parameters, ``low <= high``, both valid values of the parameter; sorted by name
        (the order of the draws)."""
        for name, (low, high) in value.items():
            if name not in RANDOMIZABLE:
                raise ValueError(
                    f"{name}: unknown parameter; randomizable ones are {', '.join(RANDOMIZABLE)}"
                )
            if low > high:
                raise ValueError(f"{name}: low {low!r} is greater than high {high!r}")
            for bound in (low, high):
                try:
                    build(CartPoleParams, {name: bound}, "CartPoleParams")
                except InvalidValueError as exc:
                    problem = attach_field("", exc.problems[0])[1]
                    raise ValueError(f"{name}: bound {bound!r} is not a valid value ({problem})") from None
        return {name: value[name] for name in sorted(value)}

    @model_validator(mode="after")
    def _one_latency(self) -> Effects:
        if self.randomize_latency is not None and self.actuator_latency:
            raise ValueError(
                f"randomize_latency: given with actuator_latency={self.actuator_latency}; give one of them"
            )
        return self

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Effects:
        """Build from a mapping; an unknown key raises ``ValueError`` naming it."""
        return build(cls, data)

    @classmethod
    def coerce(cls, value: Effects | Mapping[str, Any] | None) -> Effects:
        """An :class:`Effects` from an instance, a mapping or ``None`` (no effect)."""
        if value is None:
            return cls()
        return build(cls, value)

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


EFFECT_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Effects))
PARAM_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CartPoleParams))


def split_options(
    params: CartPoleParams | Mapping[str, Any] | None,
    effects: Effects | Mapping[str, Any] | None,
    overrides: Mapping[str, Any],
) -> tuple[CartPoleParams, Effects]:
    """Resolve an environment's ``params=``, ``effects=`` and per-field keyword arguments.

    Per-field keywords (``pole_mass=0.2``, ``sensor_noise=0.01``, …) override the fields of
    ``params`` / ``effects``; any other keyword, or a bad value, raises
    :class:`~cartpole_lab.validation.InvalidValueError` naming it.
    """
    unknown = sorted(set(overrides) - set(EFFECT_FIELDS) - set(PARAM_FIELDS))
    if unknown:
        raise InvalidValueError(
            [
                f"unknown option(s) {', '.join(unknown)}; physical parameters are {', '.join(PARAM_FIELDS)}, "
                f"effects are {', '.join(EFFECT_FIELDS)}"
            ]
        )
    base = CartPoleParams() if params is None else build(CartPoleParams, params, "params")
    param_changes = {k: v for k, v in overrides.items() if k in PARAM_FIELDS}
    if param_changes:
        base = base.replace(**param_changes)
    eff = Effects() if effects is None else build(Effects, effects, "effects")
    effect_changes = {k: v for k, v in overrides.items() if k in EFFECT_FIELDS}
    if effect_changes:
        eff = build(Effects, {**_fields(eff), **effect_changes})
    return base, eff


def _fields(effects: Effects) -> dict[str, Any]:
    return {f.name: getattr(effects, f.name) for f in dataclasses.fields(effects)}
