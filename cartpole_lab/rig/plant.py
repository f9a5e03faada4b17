"""Plants: what the fixed-rate loop drives. The :class:`Plant` protocol and a simulated rig.

A plant is reset to a state, reports an observation with its timestamp (:meth:`Plant.read`),
takes a force for the next period (:meth:`Plant.apply`) and can be told to stop pushing
(:meth:`Plant.stop`, the fail-safe zero force). :class:`SimulatedPlant` is the model plus the
declared effects of the environments (:class:`~cartpole_lab.envs.options.Effects`) plus what a
real rig adds (:class:`RigEffects`: encoder quantisation, a first-order motor lag, a dead band,
a force limit). The serial rig is :class:`cartpole_lab.rig.serial_plant.SerialPlant`.

A :class:`SimulatedPlant` runs on simulated time (one ``dt`` per :meth:`~SimulatedPlant.apply`,
deterministic) or, with ``realtime=True``, on the wall clock: its physics advances in ticks of
about 1 ms as time passes, the last force acting until the next arrives, as a rig's does.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pydantic

from cartpole_lab.envs.draws import RESET_HIGH, RESET_LOW, SINGLE_NOISE_BLOCK, reset_draws
from cartpole_lab.envs.effects import ALL, EffectsPipeline, apply_pushes
from cartpole_lab.envs.options import Effects
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import SCALAR_OPS, step_components
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.validation import NonNegativeNumber, build, worded_errors


class PlantError(RuntimeError):
    """The plant failed (a broken link, a malformed answer)."""


class PlantTimeout(PlantError):
    """The plant did not answer in time."""


@dataclass(frozen=True)
class Reading:
    """One observation: ``obs`` = ``[x, x_dot, theta, theta_dot]`` (float64) at ``timestamp`` seconds.

    The timestamp is on the plant's own clock (a simulated plant: time since its reset; the
    serial rig: the time the rig stamped on its state frame).
    """

    timestamp: float
    obs: np.ndarray


@runtime_checkable
class Plant(Protocol):
    """What :func:`cartpole_lab.rig.run_loop` drives."""

    def reset(self, state: np.ndarray | None = None) -> Reading:
        """Start an episode (from ``state`` or the plant's own start) and return its first reading."""
        ...

    def read(self) -> Reading:
        """The latest observation (the state after the last applied force)."""
        ...

    def apply(self, force: float) -> float:
        """Apply ``force`` (N) for the next period; returns the force the plant applied (or ``force``)."""
        ...

    def stop(self) -> None:
        """Fail safe: zero force from now on, without advancing the episode."""
        ...

    def close(self) -> None:
        """Release the plant's resources."""
        ...


@worded_errors("rig")
@pydantic.dataclasses.dataclass(frozen=True, config=pydantic.ConfigDict(extra="forbid"))
class RigEffects:
    """What a physical rig adds to the model (all off by default).

    Parameters
    ----------
    x_resolution : float
        Cart encoder resolution, m per count: the observed ``x`` is rounded to a multiple (0: exact).
    theta_resolution : float
        Pole encoder resolution, rad per count (e.g. ``2 pi / 4096``); 0: exact.
    motor_time_constant : float
        First-order lag of the motor, s: the applied force moves towards the command by
        ``1 - exp(-dt / tau)`` of the gap every step (0: no lag).
    dead_band : float
        Commands with ``|F| <= dead_band`` (N) apply no force (static friction of the drive).
    force_limit : float
        The drive's saturation, N (0: none; :class:`Effects`' ``force_limit`` applies as well).
    """

    x_resolution: NonNegativeNumber = 0.0
    theta_resolution: NonNegativeNumber = 0.0
    motor_time_constant: NonNegativeNumber = 0.0
    dead_band: NonNegativeNumber = 0.0
    force_limit: NonNegativeNumber = 0.0

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RigEffects:
        """Build from a mapping; unknown keys raise ``ValueError`` naming them."""
        return build(cls, data, "rig")


RIG_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RigEffects))


class SimulatedPlant:
    """The model as a plant, one ``params.dt`` per :meth:`apply`, with declared and rig effects.

    The declared effects run on the environments' own pipeline,
    :class:`~cartpole_lab.envs.effects.EffectsPipeline` with N = 1, so a plant and an environment
    with the same effects and seed compute the same numbers (tested against ``BalanceEnv``). The
    force of one step goes: actuator latency, force noise, :class:`Effects`' ``force_limit`` (the
    pipeline), then the rig's dead band, motor lag and force limit; scheduled and random pushes
    (the pipeline) are added and the model integrates one step (:func:`cartpole_lab.model.step`'s
    equations). The observation is the state ``observation_delay`` steps ago plus Gaussian
    ``sensor_noise`` (the pipeline), with ``x`` and ``theta`` then rounded to the encoder
    resolutions (velocities are reported as the model's, with their noise). The start state and
    randomized parameters are drawn at each reset as the single env draws them
    (:func:`~cartpole_lab.envs.draws.reset_draws`); the noise follows the env's counter-based
    stream keyed by ``seed``, continued across resets.

    Parameters
    ----------
    params : CartPoleParams, optional
        The plant's physics (CartPole-v1's by default); ``params.dt`` is the period of one step.
    effects : Effects or mapping, optional
        The environments' declared effects.
    rig : RigEffects or mapping, optional
        Encoder, motor and drive effects.
    seed : int
        Seed of the plant: its generator (start states, randomization: as ``env.reset(seed=seed)``)
        and its noise stream (sensor and force noise, random pushes).
    realtime : bool
        ``False`` (default): each :meth:`apply` holds its force for exactly one ``dt`` and the
        plant waits between calls (deterministic simulated time). ``True``: the plant lives on
        ``clock``: from :meth:`reset` on, its state advances with the wall clock in ticks of
        ``dt / ceil(dt / tick)`` (the model's integrator with that step), whatever the caller
        does; :meth:`read` reports the state now, :meth:`apply` first lets the previous force act
        until now and then applies the new one, so a slow controller or a stalled link costs what
        it costs a rig. In real time the effects act per call: latency counts commands, the
        observation delay counts reads, the motor lag runs per tick, a cart push acts over one tick.
    clock : callable
        Seconds (``time.perf_counter``), for ``realtime=True``.
    tick : float
        The longest physics step in real time, s (1 ms).
    """

    def __init__(
        self,
        params: CartPoleParams | None = None,
        effects: Effects | Mapping[str, Any] | None = None,
        rig: RigEffects | Mapping[str, Any] | None = None,
        seed: int = 0,
        *,
        realtime: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        tick: float = 0.001,
    ) -> None:
        self.base_params = params or CartPoleParams()
        self.params = self.base_params
        self.effects = Effects.coerce(effects)
        if self.effects.randomize_latency is not None:
            raise ConfigError("randomize_latency: the simulated plant has a fixed actuator_latency")
        self.rig = rig if isinstance(rig, RigEffects) else RigEffects.from_dict(rig or {})
        self.rng = np.random.default_rng(seed)
        self._pipeline = EffectsPipeline(self.effects, 1, self.base_params.dt, block=SINGLE_NOISE_BLOCK)
        self._pipeline.seed([seed])
        self._dt_randomized = "dt" in self.effects.randomize
        self._commanded = np.zeros(1)
        self._step_index = np.zeros(1, dtype=np.int64)
        self._states = np.zeros((1, 4))
        self._state: tuple[float, float, float, float] | None = None
        self._steps = 0
        self._applied = 0.0
        self._reading: Reading | None = None
        if not (math.isfinite(tick) and tick > 0):
            raise ConfigError(f"tick: expected a positive time, s, got {tick!r}")
        self.realtime = bool(realtime)
        self.clock = clock
        self.tick = float(tick)
        self._tick_params = self.params
        self._t0 = 0.0
        self._ticks = 0
        self._target = 0.0  # real time: the force the motor is driven towards
        self._impulse = 0.0  # real time: a cart push's impulse, N s, for the next tick

    @property
    def dt(self) -> float:
        """Period of one step, s."""
        return self.base_params.dt

    @property
    def state(self) -> np.ndarray:
        """The true state (float64), before any sensor effect."""
        if self._state is None:
            raise PlantError("the plant has not been reset")
        return np.array(self._state)

    def reset(self, state: np.ndarray | None = None) -> Reading:
        """Start from ``state`` (default: uniform in ``+-0.05``, as CartPole-v1) and read it."""
        # the latency draw is None: randomize_latency is refused in __init__
        drawn_state, drawn, _ = reset_draws(self.rng, self.effects, RESET_LOW, RESET_HIGH)
        self.params = self.base_params.replace(**drawn) if drawn else self.base_params
        start = drawn_state if state is None else np.asarray(state, dtype=np.float64).reshape(4)
        self._state = tuple(float(v) for v in start)  # type: ignore[assignment]
        self._steps = 0
        self._applied = 0.0
        self._states[0] = self._state
        pipeline = self._pipeline
        pipeline.reset(ALL, self._states, self.params.dt if self._dt_randomized else None)
        pipeline.next_row()
        if self.realtime:
            n_ticks = max(1, math.ceil(self.params.dt / self.tick - 1e-9))
            self._tick_params = self.params.replace(dt=self.params.dt / n_ticks)
            self._ticks = 0
            self._target = self._impulse = 0.0
            self._t0 = self.clock()
        self._reading = self._quantised(pipeline.sense(self._states, {})[0])
        return self._reading

    def _advance(self) -> None:
        """Real time: integrate, tick by tick, from the last event until now (the held force acting)."""
        assert self._state is not None
        h = self._tick_params.dt
        due = int((self.clock() - self._t0) / h + 1e-6)  # a tick due now, not lost to rounding
        if due <= self._ticks:
            return
        rig = self.rig
        alpha = -math.expm1(-h / rig.motor_time_constant) if rig.motor_time_constant else 1.0
        state = self._state
        for _ in range(due - self._ticks):
            self._applied += alpha * (self._target - self._applied)
            total = self._applied + self._impulse / h
            self._impulse = 0.0
            state = step_components(state, total, self._tick_params, SCALAR_OPS)
        self._state = state
        self._ticks = due

    def read(self) -> Reading:
        """The observation of the current state (simulated time: the same until the next :meth:`apply`;
        real time: of the state now)."""
        if self._reading is None:
            raise PlantError("the plant has not been reset")
        if self.realtime:
            self._advance()
            self._states[0] = self._state
            self._reading = self._quantised(self._pipeline.observe(self._states, {})[0])
        return self._reading

    def _rig_force(self, force: float) -> float:
        rig = self.rig
        if rig.dead_band and abs(force) <= rig.dead_band:
            force = 0.0
        if rig.motor_time_constant and not self.realtime:  # real time: per tick, in _advance
            alpha = -math.expm1(-self.params.dt / rig.motor_time_constant)
            force = self._applied + alpha * (force - self._applied)
        if rig.force_limit:
            force = min(max(force, -rig.force_limit), rig.force_limit)
        return force

    def apply(self, force: float) -> float:
        """Hold ``force`` for one step ``dt`` (through the effects); returns the applied force."""
        if self._state is None:
            raise PlantError("the plant has not been reset")
        if not math.isfinite(force):
            raise PlantError(f"force: expected a finite number, got {force!r}")
        if self.realtime:
            return self._apply_now(force)
        pipeline = self._pipeline
        info: dict[str, Any] = {}
        pipeline.next_row()
        self._commanded[0] = force
        applied = self._rig_force(pipeline.actuate(self._commanded, info).item())
        self._applied = applied
        self._step_index[0] = self._steps
        x, x_dot, theta, theta_dot = self._state
        total = applied
        pushes = pipeline.pushes(self._step_index, info)
        if pushes is not None:
            theta_dot, total = apply_pushes(
                theta_dot, applied, pushes[0].item(), pushes[1].item(), self.params.dt
            )
        self._state = step_components((x, x_dot, theta, theta_dot), total, self.params, SCALAR_OPS)
        self._steps += 1
        self._states[0] = self._state
        self._reading = self._quantised(pipeline.observe(self._states, info)[0])
        return applied

    def _apply_now(self, force: float) -> float:
        """Real time: the previous force acts until now, then ``force`` (through the effects) from now."""
        self._advance()
        pipeline = self._pipeline
        info: dict[str, Any] = {}
        pipeline.next_row()
        self._commanded[0] = force
        self._target = self._rig_force(pipeline.actuate(self._commanded, info).item())
        if not self.rig.motor_time_constant:
            self._applied = self._target
        self._step_index[0] = self._steps
        pushes = pipeline.pushes(self._step_index, info)
        if pushes is not None:
            assert self._state is not None
            x, x_dot, theta, theta_dot = self._state
            self._state = (x, x_dot, theta, theta_dot + pushes[1].item())
            self._impulse += pushes[0].item()
        self._steps += 1
        return self._target

    def stop(self) -> None:
        """Zero force: the motor is switched off (no lag, nothing queued)."""
        if self.realtime and self._state is not None:
            self._advance()
        self._applied = 0.0
        self._target = 0.0
        self._pipeline.clear_actuator()

    def close(self) -> None:
        """Nothing to release."""

    def _quantised(self, observed: np.ndarray) -> Reading:
        obs = np.array(observed, dtype=np.float64)
        rig = self.rig
        if rig.x_resolution:
            obs[0] = round(obs[0] / rig.x_resolution) * rig.x_resolution
        if rig.theta_resolution:
            obs[2] = round(obs[2] / rig.theta_resolution) * rig.theta_resolution
        if self.realtime:
            return Reading(self._ticks * self._tick_params.dt, obs)
        return Reading(self._steps * self.params.dt, obs)
