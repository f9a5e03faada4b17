"""The single (non-batched) Gymnasium environment that runs a :class:`Task` on the shared model.

The state is kept as four Python floats and stepped with
:func:`cartpole_lab.model.step_components` on :data:`~cartpole_lab.model.SCALAR_OPS`: with every
effect off, a step is that call, the task's termination and reward, and one small array for the
observation (the fast path, CartPole-v1 bit for bit). With an effect on (or a push pending), the
step runs the effects pipeline of the vector env, :class:`~cartpole_lab.envs.effects.EffectsPipeline`,
with N = 1 around the same scalar model step, so the two envs share every effect's code.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control import utils as gym_utils

from cartpole_lab.envs.draws import RESET_HIGH, RESET_LOW, SINGLE_NOISE_BLOCK, reset_draws
from cartpole_lab.envs.effects import ALL, EffectsPipeline, apply_pushes
from cartpole_lab.envs.history import extend_space
from cartpole_lab.envs.options import Effects, PushTarget, ScheduledPush, split_options
from cartpole_lab.envs.rendering import CartPoleRenderer, SceneState
from cartpole_lab.envs.task import Task
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import SCALAR_OPS, step_components
from cartpole_lab.model.params import CartPoleParams

logger = logging.getLogger(__name__)


def check_horizon(task: Task, max_episode_steps: Any) -> int:
    """The truncation horizon: ``max_episode_steps`` validated, or the task's default."""
    if max_episode_steps is None:
        return task.horizon
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)):
        raise ConfigError(f"max_episode_steps: expected a positive integer, got {max_episode_steps!r}")
    if max_episode_steps <= 0:
        raise ConfigError(f"max_episode_steps: expected a positive integer, got {max_episode_steps!r}")
    return int(max_episode_steps)


class CartPoleLabEnv(gym.Env):
    """A cart-pole task on the shared model, with optional real-world effects.

    Parameters
    ----------
    task : Task
        What to do (balance, swing-up).
    render_mode : {"human", "rgb_array"} or None
        Rendering.
    params : CartPoleParams or mapping, optional
        Physical parameters (CartPole-v1's by default).
    effects : Effects or mapping, optional
        Real-world effects (none by default).
    max_episode_steps : int, optional
        Truncation: ``truncated`` is true once this many steps were taken; the task's horizon by
        default. ``gymnasium.make`` additionally wraps the env in a
        ``TimeLimit`` of the registered horizon, which then agrees with this one.
    **options
        Any field of :class:`CartPoleParams` or :class:`Effects` (e.g. ``pole_mass=0.2``,
        ``sensor_noise=0.01``), overriding ``params`` / ``effects``.
    """

    # an instance attribute of gymnasium.Env (each env sets its own render_fps), hence no ClassVar
    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        task: Task,
        render_mode: str | None = None,
        params: CartPoleParams | Mapping[str, Any] | None = None,
        effects: Effects | Mapping[str, Any] | None = None,
        max_episode_steps: int | None = None,
        **options: Any,
    ) -> None:
        self.task = task
        self.base_params, self.effects = split_options(params, effects, options)
        self.params = self.base_params
        self.max_episode_steps = check_horizon(task, max_episode_steps)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode: expected one of human, rgb_array or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.base_params.dt)}

        self.action_space = task.action_space(self.base_params.force_mag)
        self.observation_space = extend_space(
            task.observation_space(),
            self.effects.history_actions,
            task.unit_forces,
            self.effects.history_observations,
        )
        self._continuous = task.unit_forces is None
        self._effects_active = self.effects.active
        self._dt_randomized = "dt" in self.effects.randomize
        self._pipeline = EffectsPipeline(self.effects, 1, self.base_params.dt, block=SINGLE_NOISE_BLOCK)
        # inputs of the pipeline (it copies what it keeps, so they are reused)
        self._step_index = np.zeros(1, dtype=np.int64)
        self._commanded = np.zeros(1)
        self._states = np.zeros((1, 4))
        self._set_forces()
        self._state: tuple[float, float, float, float] | None = None
        self._elapsed = 0
        self._steps_beyond_terminated: int | None = None
        self._drawn: dict[str, float] = {}
        self._renderer: Any = None
        self._last: dict[str, Any] = {}
        self._pending_push: tuple[float, float] | None = None

    # --- public state ----------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray | None:
        """The true state ``[x, x_dot, theta, theta_dot]`` (float64), ``None`` before reset."""
        return None if self._state is None else np.array(self._state)

    @property
    def elapsed_steps(self) -> int:
        """Steps taken since the last reset."""
        return self._elapsed

    def _set_forces(self) -> None:
        f = self.params.force_mag
        self._force_mag = f
        units = self.task.unit_forces
        self._forces: tuple[float, ...] = () if units is None else tuple(u * f for u in units)

    # --- reset -------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` may set Gymnasium's ``low`` / ``high`` start bounds."""
        super().reset(seed=seed)
        eff = self.effects
        low, high = gym_utils.maybe_parse_reset_bounds(options, RESET_LOW, RESET_HIGH)
        state, drawn, latency = reset_draws(self.np_random, eff, low, high)
        if self.task.start_angle:
            state[2] += self.task.start_angle
        self._state = (float(state[0]), float(state[1]), float(state[2]), float(state[3]))
        self._elapsed = 0
        self._steps_beyond_terminated = None
        self._return = 0.0
        self._pending_push = None
        info: dict[str, Any] = {}
        if self._effects_active:
            if drawn:
                self.params = self.base_params.replace(**drawn)
                self._set_forces()
                self._drawn = drawn
                info["params"] = dict(drawn)
            pipeline = self._pipeline
            if seed is not None or not pipeline.seeded:
                pipeline.seed([seed])
            states = np.array((self._state,))
            pipeline.reset(ALL, states, self.params.dt if self._dt_randomized else None, latency)
            if latency is not None:
                info["actuator_latency"] = latency
            pipeline.next_row()
            raw: dict[str, Any] = {}
            obs = pipeline.augment(self.task.observe_states(pipeline.sense(states, raw)))[0]
            info["state"] = self._state
            if "sensor_noise" in raw:
                info["sensor_noise"] = tuple(raw["sensor_noise"][0].tolist())
        else:
            obs = self.task.observe(*self._state)
        self._last = {"action": None, "force": 0.0, "push": None, "status": "running"}
        if self.render_mode == "human":
            self.render()
        return obs, info

    # --- step --------------------------------------------------------------------------------
    def _command(self, action: Any) -> float:
        if self._continuous:
            try:
                a = (
                    float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
                    if not isinstance(action, (int, float))
                    else float(action)
                )
            except (TypeError, ValueError, IndexError):
                raise ValueError(f"action: expected a force of shape (1,), got {action!r}") from None
            if not math.isfinite(a):
                raise ValueError(f"action: expected a finite force, got {action!r}")
            f = self._force_mag
            return -f if a < -f else (f if a > f else a)
        try:
            if action < 0:
                raise IndexError
            force: float = self._forces[action]
            return force
        except (IndexError, TypeError):
            raise ConfigError(
                f"action: expected an integer in [0, {len(self._forces) - 1}], got {action!r}"
            ) from None

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one time step ``dt``."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        force = self._command(action)
        if self._effects_active or self._pending_push is not None:
            return self._step_effects(action, force, self._state)
        x, _, theta, _ = self._state = step_components(self._state, force, self.params, SCALAR_OPS)
        task = self.task
        terminated = task.terminated(x, theta)
        reward = self._reward(x, theta, force, terminated)
        self._elapsed += 1
        truncated = self._elapsed >= self.max_episode_steps
        if self.render_mode is not None:
            self._record(action, force, None, reward, terminated, truncated)
        return task.observe(*self._state), reward, terminated, truncated, {"force": force}

    def _reward(self, x: float, theta: float, force: float, terminated: bool) -> float:
        if not terminated:
            return self.task.step_reward(x, theta, force, self.base_params.force_mag)
        if self._steps_beyond_terminated is None:
            self._steps_beyond_terminated = 0
            return self.task.step_reward(x, theta, force, self.base_params.force_mag)
        if self._steps_beyond_terminated == 0:
            logger.warning("step() called after the episode terminated; call reset() (reward is 0)")
        self._steps_beyond_terminated += 1
        return 0.0

    def _step_effects(
        self, action: Any, commanded: float, state: tuple[float, float, float, float]
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """:meth:`step` through the effects pipeline with N = 1 (as the vector env's sub-envs)."""
        pipeline = self._pipeline
        params = self.params
        raw: dict[str, Any] = {}
        pipeline.next_row()
        self._commanded[0] = commanded
        force = pipeline.actuate(self._commanded, raw).item()
        pipeline.remember(self._commanded / self._force_mag)
        self._step_index[0] = self._elapsed
        pushes = pipeline.pushes(self._step_index, raw, self._pending_push)
        self._pending_push = None
        x, x_dot, theta, theta_dot = state
        total = force
        push = None
        if pushes is not None:
            cart, pole = pushes[0].item(), pushes[1].item()
            if cart or pole:
                push = {"cart": cart, "pole": pole}
            theta_dot, total = apply_pushes(theta_dot, force, cart, pole, params.dt)
        self._state = step_components((x, x_dot, theta, theta_dot), total, params, SCALAR_OPS)
        x, _, theta, _ = self._state
        terminated = self.task.terminated(x, theta)
        reward = self._reward(x, theta, force, terminated)
        self._elapsed += 1
        truncated = self._elapsed >= self.max_episode_steps
        self._states[0] = self._state
        obs = pipeline.augment(self.task.observe_states(pipeline.observe(self._states, raw)))[0]
        info: dict[str, Any] = {}
        if "commanded_force" in raw:
            info["commanded_force"] = commanded
        if "force_noise" in raw:
            info["force_noise"] = raw["force_noise"].item()
        if "saturated" in raw:
            info["saturated"] = bool(raw["saturated"][0])
        if push is not None:
            info["push"] = push
        if "sensor_noise" in raw:
            info["sensor_noise"] = tuple(raw["sensor_noise"][0].tolist())
        info["force"] = force
        info["state"] = self._state
        if self._drawn:
            info["params"] = dict(self._drawn)
        if self.render_mode is not None:
            self._record(action, force, push, reward, terminated, truncated)
        return obs, reward, terminated, truncated, info

    # --- external pushes ---------------------------------------------------------------------
    def push(self, magnitude: float, target: PushTarget = "cart") -> None:
        """Push during the next :meth:`step`, exactly as a :class:`ScheduledPush` at that step would.

        ``magnitude`` is a cart impulse in N s (``target="cart"``, applied as the force
        ``magnitude / dt`` over the step) or a kick of the pole's angular velocity in rad/s
        (``target="pole"``). Pushes requested before one step add up; the step reports them in
        ``info["push"]``; ``reset()`` discards a pending push. Bad values raise ``ValueError``.
        A step that carries a push takes the effects path even when no effect is on (with every
        effect off, that path is the plain step plus the push).
        """
        p = ScheduledPush(step=self._elapsed, magnitude=magnitude, target=target)
        cart, pole = self._pending_push or (0.0, 0.0)
        if p.target == "cart":
            cart += p.magnitude
        else:
            pole += p.magnitude
        self._pending_push = (cart, pole)

    # --- rendering ---------------------------------------------------------------------------
    def _record(
        self, action: Any, force: float, push: Any, reward: float, terminated: bool, truncated: bool
    ) -> None:
        self._return += reward
        status = "terminated" if terminated else ("truncated" if truncated else "running")
        self._last = {"action": action, "force": force, "push": push, "status": status}
        if self.render_mode == "human":
            self.render()

    def render(self) -> np.ndarray | None:
        """An RGB frame (``"rgb_array"``) or a window update (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._state is None:
            return None

        if self._renderer is None:
            self._renderer = CartPoleRenderer(self.render_mode, fps=self.metadata["render_fps"])
        scene = SceneState(
            state=self._state,
            x_limit=self.task.x_limit,
            pole_half_length=self.params.pole_half_length,
            force=float(self._last.get("force", 0.0)),
            force_mag=self.base_params.force_mag,
            push=self._last.get("push"),
            step=self._elapsed,
            action=self._last.get("action"),
            episode_return=self._return,
            status=self._last.get("status", "running"),
            title=self.spec.id if self.spec is not None else self.task.name,
        )
        frame: np.ndarray | None = self._renderer.render(scene)
        return frame

    def close(self) -> None:
        """Close the window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
