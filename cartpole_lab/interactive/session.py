"""The simulation core of a side-by-side comparison, independent of any window or event loop.

A :class:`CompareSession` runs K policies, each in its own instance of the same environment (same
id, same options), stepped in lock-step. Every episode of the session resets all environments
with the same seed, so all panels start from the same state and draw the same sensor noise.
Disturbances are shared: a push acts on every running cart during the same step, through the
environment's push mechanism (:meth:`cartpole_lab.envs.CartPoleLabEnv.push`).

Sensor noise can be switched on and off while running. The environments are always built with
the session's noise level; with noise off a policy is given the observation of the true state
(``info["state"]``) instead of the noisy one, so the noise draws, and therefore every panel's
future, do not depend on when noise was toggled.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.envs.rendering import SceneState
from cartpole_lab.envs.single import CartPoleLabEnv
from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive.pushes import Push, coerce_pushes
from cartpole_lab.interactive.scope import ScopeTraces
from cartpole_lab.policies import policy_for_env
from cartpole_lab.safety import SafePolicy, filter_for_env, safe

DEFAULT_NOISE = 0.02
"""Standard deviation of the sensor noise (each state component) that ``n`` switches on when the
session was not given a level."""

DEFAULT_PUSH_FORCE = 20.0
"""Force of a push given with the arrow keys, N (over one step)."""

STATUSES = ("running", "fallen", "off the track")

MAX_SCOPE_S = 600.0
"""Longest scope window, seconds."""


@dataclass
class Panel:
    """One policy in its environment, and what its panel shows."""

    name: str
    policy: Policy
    env: CartPoleLabEnv
    obs: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))  # set by every reset
    state: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    noisy_obs: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    step: int = 0
    action: Any = None
    force: float = 0.0
    episode_return: float = 0.0
    status: str = "running"
    last_push: dict[str, float] | None = None
    push_age: int = 0
    traces: ScopeTraces | None = None  # the session's scope: the last seconds of x, theta, F

    @property
    def running(self) -> bool:
        """True until the episode terminates (the pole fell or the cart left the track)."""
        return self.status == "running"


def _true_state(env: CartPoleLabEnv) -> np.ndarray:
    """The env's true state (every panel's env is reset before it is stepped or shown)."""
    state = env.state
    if state is None:
        raise RuntimeError("the panel's environment was stepped before its first reset")
    return state


def _policy_name(policy: Any) -> str:
    if isinstance(policy, (str, Path)):
        path = Path(policy)
        return path.name if path.exists() else str(policy)
    return str(getattr(policy, "name", type(policy).__name__))


def _title(panel: Panel) -> str:
    """The panel's name; behind a filter, the actions it changed (``*``: at this step)."""
    policy = panel.policy
    if not isinstance(policy, SafePolicy):
        return panel.name
    now = policy.last is not None and bool(policy.last.intervened[0]) and panel.running
    return f"{panel.name} ({policy.interventions} changed){' *' if now else ''}"


def _removed_force(policy: Any) -> float | None:
    """Behind a filter: the force its last step removed (proposed minus commanded, N); else ``None``."""
    if not isinstance(policy, SafePolicy):
        return None
    last = policy.last
    return 0.0 if last is None else float(last.proposed[0] - last.forces[0])


class CompareSession:
    """K policies on K copies of one environment, stepped in lock-step with shared disturbances.

    Parameters
    ----------
    policies : sequence of str, Path or Policy
        Names or paths for :func:`cartpole_lab.load_policy` (adapted to the environment's action
        space) or ready policies.
    env : str
        ``"balance"``, ``"swingup"`` (their ``-continuous`` variants) or a ``cartpole_lab/...`` id.
    seed : int
        Episode ``e`` of the session (``e = 0`` at the start, +1 at each :meth:`reset`) resets
        every environment with seed ``seed + e``.
    noise : float or 4 floats, optional
        Sensor noise level (std of x, x_dot, theta, theta_dot); given, the session starts with
        noise on; ``None``: off, at :data:`DEFAULT_NOISE` when switched on.
    pushes : str or sequence
        A push schedule (:func:`~cartpole_lab.interactive.pushes.coerce_pushes`), in seconds of
        the shared clock, which restarts at each :meth:`reset`.
    names : sequence of str, optional
        Panel titles (default: the policy names).
    safety : str or mapping, optional
        A safety filter (:class:`~cartpole_lab.safety.SafetyConfig` declaration, ``"mpsf"`` or
        ``"cbf"``): every policy is shown twice, unfiltered and behind the filter; a filtered
        panel's title counts the actions the filter changed and marks the steps it changes
        (``*``).
    scope : float, optional
        Seconds of scrolling traces each panel keeps (:class:`~cartpole_lab.interactive.scope.ScopeTraces`
        in :attr:`Panel.traces`): x, theta and the applied force at every step, and behind a
        filter the force it removed (proposed minus commanded, N); ``None``: no traces.
    **env_options
        Passed to ``gymnasium.make`` (``params=``, physical parameters, other effects).
    """

    def __init__(
        self,
        policies: Sequence[str | Path | Policy],
        env: str = "balance",
        *,
        seed: int = 0,
        noise: float | Sequence[float] | None = None,
        pushes: str | Sequence[Any] | None = None,
        names: Sequence[str] | None = None,
        safety: str | Mapping[str, Any] | None = None,
        scope: float | None = None,
        **env_options: Any,
    ) -> None:
        if scope is not None and (
            isinstance(scope, bool) or not isinstance(scope, (int, float)) or not 0 < scope <= MAX_SCOPE_S
        ):
            raise ConfigError(f"scope: expected a number of seconds in (0, {MAX_SCOPE_S:g}], got {scope!r}")
        self.scope_s = None if scope is None else float(scope)
        if isinstance(policies, (str, Path)) or not isinstance(policies, Sequence) or not policies:
            raise ConfigError(f"policies: expected a non-empty list of policies, got {policies!r}")
        if names is not None and len(names) != len(policies):
            raise ConfigError(f"names: expected {len(policies)} names, got {len(names)}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
        if "sensor_noise" in env_options:
            raise ConfigError("sensor_noise: give the level as noise= (it can be toggled while running)")
        self.env_id = resolve_env_id(env)
        if not self.env_id.startswith("cartpole_lab/"):
            raise ConfigError(
                f"env {env!r}: not a cartpole_lab environment (it cannot be pushed); "
                "use balance, swingup, balance-continuous or swingup-continuous"
            )
        self.seed = int(seed)
        self.noise_on = noise is not None
        level = DEFAULT_NOISE if noise is None else noise
        self.env_options: dict[str, Any] = {**env_options, "sensor_noise": level}
        self.schedule: tuple[Push, ...] = coerce_pushes(pushes)
        self.panels: list[Panel] = []
        try:
            for i, policy in enumerate(policies):
                environment = self._make_env()
                loaded = self._load(policy, environment) if isinstance(policy, (str, Path)) else policy
                name = names[i] if names is not None else _policy_name(policy)
                self.panels.append(Panel(name=name, policy=loaded, env=environment))
                if safety is not None:  # the same policy beside it, behind the filter
                    guarded = self._make_env()
                    flt = filter_for_env(guarded, safety)
                    twin = (
                        self._load(policy, guarded)
                        if isinstance(policy, (str, Path))
                        else copy.deepcopy(policy)
                    )
                    filtered = safe(twin, flt, observation=guarded.task.observation)
                    self.panels.append(Panel(name=f"{name} + {flt.name}", policy=filtered, env=guarded))
        except BaseException:
            self.close()
            raise
        first = self.panels[0].env
        self.dt: float = first.base_params.dt
        self.rate: int = round(1.0 / self.dt)
        self.x_limit: float = first.task.x_limit
        self._schedule_steps = self._steps_of(self.schedule)
        self._pending: float = 0.0
        self.episode = 0
        self.step_count = 0
        self._start()

    # --- construction -------------------------------------------------------------------
    def _make_env(self) -> CartPoleLabEnv:
        try:
            made = gym.make(self.env_id, disable_env_checker=True, **self.env_options)
        except TypeError as exc:
            raise ConfigError(f"env {self.env_id}: unsupported option(s) ({exc})") from None
        inner = made.unwrapped
        if not isinstance(inner, CartPoleLabEnv):
            made.close()
            raise ConfigError(f"env {self.env_id}: not a cartpole_lab environment (it cannot be pushed)")
        return inner

    def _load(self, policy: str | Path, environment: CartPoleLabEnv) -> Policy:

        # the parameters and per-field overrides, resolved; the adapter the action space needs
        return policy_for_env(policy, environment, params=environment.base_params)

    def _steps_of(self, schedule: Sequence[Push]) -> dict[int, float]:
        steps: dict[int, float] = {}
        for p in schedule:
            k = p.step(self.dt)
            steps[k] = steps.get(k, 0.0) + p.force
        return steps

    # --- episodes -----------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Seconds of the shared clock since the last :meth:`reset`."""
        return self.step_count * self.dt

    @property
    def noise_level(self) -> tuple[float, float, float, float]:
        """Sensor noise std of x, x_dot, theta, theta_dot while noise is on."""
        return self.panels[0].env.effects.sensor_noise

    def _reset_panel(self, panel: Panel) -> None:
        obs, _ = panel.env.reset(seed=self.seed + self.episode)
        reset = getattr(panel.policy, "reset", None)
        if callable(reset):
            reset(1)
        panel.noisy_obs = obs
        panel.state = _true_state(panel.env)
        panel.obs = obs if self.noise_on else panel.env.task.observe(*panel.state)
        panel.step = 0
        panel.action = None
        panel.force = 0.0
        panel.episode_return = 0.0
        panel.status = "running"
        panel.last_push = None
        panel.push_age = 0
        if self.scope_s is not None:  # the traces restart with the episode, at its initial state
            panel.traces = ScopeTraces(self.rate, self.scope_s)
            panel.traces.add(0, panel.state, 0.0, 0.0 if isinstance(panel.policy, SafePolicy) else None)

    def _start(self) -> None:
        self.step_count = 0
        self._pending = 0.0
        for panel in self.panels:
            self._reset_panel(panel)

    def reset(self) -> None:
        """All panels to a new shared initial state (the next episode's seed); the clock restarts."""
        self.episode += 1
        self._start()

    def reset_panel(self, index: int) -> None:
        """Panel ``index`` alone back to this episode's initial state (the others go on)."""
        if not 0 <= index < len(self.panels):
            raise ConfigError(f"panel: expected an index in [0, {len(self.panels) - 1}], got {index!r}")
        self._reset_panel(self.panels[index])

    # --- disturbances -------------------------------------------------------------------
    def push(self, force: float) -> None:
        """Push every cart with ``force`` newtons during the next step (the same impulse for all)."""
        if isinstance(force, bool) or not isinstance(force, (int, float)) or not math.isfinite(force):
            raise ConfigError(f"push force: expected a finite number of newtons, got {force!r}")
        self._pending += float(force)

    def toggle_noise(self) -> bool:
        """Switch sensor noise on or off for every policy; returns whether it is now on."""
        self.noise_on = not self.noise_on
        for panel in self.panels:
            if panel.state is not None:
                panel.obs = panel.noisy_obs if self.noise_on else panel.env.task.observe(*panel.state)
        return self.noise_on

    # --- stepping -----------------------------------------------------------------------
    def step(self) -> None:
        """Advance every running panel by one step (fallen ones stay as they are)."""
        force = self._pending + self._schedule_steps.get(self.step_count, 0.0)
        self._pending = 0.0
        impulse = force * self.dt
        for panel in self.panels:
            if not panel.running:
                continue
            if impulse:
                panel.env.push(impulse)
            action = panel.policy.act(panel.obs)
            obs, reward, terminated, _truncated, info = panel.env.step(action)
            state = _true_state(panel.env)
            panel.noisy_obs = obs
            panel.state = state
            panel.obs = obs if self.noise_on else panel.env.task.observe(*state)
            panel.action = action
            panel.force = float(info["force"])
            panel.episode_return += float(reward)
            panel.step += 1
            if "push" in info:
                panel.last_push, panel.push_age = info["push"], 0
            else:
                panel.push_age += 1
            if panel.traces is not None:
                panel.traces.add(panel.step, state, panel.force, _removed_force(panel.policy))
            if terminated:
                panel.status = "off the track" if abs(state[0]) > self.x_limit else "fallen"
        self.step_count += 1

    def run(self, steps: int) -> None:
        """Advance ``steps`` steps."""
        for _ in range(steps):
            self.step()

    # --- views --------------------------------------------------------------------------
    def states(self) -> np.ndarray:
        """True states of every panel, shape ``(K, 4)``."""
        return np.stack([p.state for p in self.panels])

    def scenes(self) -> list[SceneState]:
        """What each panel shows, for :func:`cartpole_lab.envs.rendering.draw_scene`."""
        out = []
        for p in self.panels:
            env = p.env
            out.append(
                SceneState(
                    state=(float(p.state[0]), float(p.state[1]), float(p.state[2]), float(p.state[3])),
                    x_limit=env.task.x_limit,
                    pole_half_length=env.params.pole_half_length,
                    force=p.force,
                    force_mag=env.base_params.force_mag,
                    push=p.last_push,
                    step=p.step,
                    action=p.action,
                    episode_return=p.episode_return,
                    status=p.status,
                    title=_title(p),
                )
            )
        return out

    def traces(self) -> list[ScopeTraces] | None:
        """Each panel's scope traces (``None`` for a session without ``scope``)."""
        if self.scope_s is None:
            return None
        return [p.traces for p in self.panels if p.traces is not None]

    def summary(self) -> list[Mapping[str, Any]]:
        """Per panel: name, status, steps, return (and, behind a filter, the actions it changed)."""
        out: list[Mapping[str, Any]] = []
        for p in self.panels:
            row: dict[str, Any] = {
                "name": p.name,
                "status": p.status,
                "steps": p.step,
                "return": p.episode_return,
            }
            if isinstance(p.policy, SafePolicy):
                row["interventions"] = p.policy.interventions
            out.append(row)
        return out

    def close(self) -> None:
        """Close the environments."""
        for panel in self.panels:
            panel.env.close()
