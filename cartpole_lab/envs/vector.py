"""The numpy-batched vector environment: N copies of a :class:`Task` stepped as arrays.

Semantics are those of N single environments (:class:`~cartpole_lab.envs.single.CartPoleLabEnv`)
in a ``gymnasium.vector.SyncVectorEnv``: sub-environment ``i`` has its own generator (seeded with
``seed + i`` by ``reset(seed=seed)``), so it produces the same episodes, bit for bit, as a single
environment reset with ``seed + i``. Autoreset is Gymnasium's ``NEXT_STEP`` mode (as in its
``CartPoleVectorEnv``): the step after a sub-environment terminated or was truncated ignores its
action, resets it and returns the first observation of the new episode with reward 0 and
``terminated = truncated = False``.

``info`` holds arrays, never per-env dicts: ``"force"`` (the actuator force applied at this step,
N, shape ``(N,)``, 0 on an autoreset step), ``"state"`` (the true states, ``(N, 4)``) and, for the
effects that are on, ``"commanded_force"``, ``"force_noise"``, ``"saturated"``, ``"push_cart"``
(impulse, N s), ``"push_pole"`` (angular-velocity kick, rad/s), ``"sensor_noise"`` (``(N, 4)``)
``"params"`` (a dict of ``(N,)`` arrays of the randomized parameters) and, at reset with
``randomize_latency``, ``"actuator_latency"`` (``(N,)`` integers).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.envs.classic_control import utils as gym_utils
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cartpole_lab.envs.draws import RESET_HIGH, RESET_LOW, latency_from_unit, unit_doubles
from cartpole_lab.envs.effects import EffectsPipeline, apply_pushes
from cartpole_lab.envs.history import extend_space
from cartpole_lab.envs.options import Effects, split_options
from cartpole_lab.envs.rendering import CartPoleRenderer, SceneState
from cartpole_lab.envs.single import check_horizon
from cartpole_lab.envs.task import Task
from cartpole_lab.model.dynamics import step_components
from cartpole_lab.model.params import CartPoleParams

Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""The state of every sub-environment as four ``(N,)`` columns: x, x_dot, theta, theta_dot."""


class BatchParams:
    """Physical parameters with per-environment arrays for the randomized fields.

    Duck-types :class:`CartPoleParams` for :func:`cartpole_lab.model.step_components` (same field
    names and derived quantities, computed with the same operations). Each field is a float, or
    an array of one value per sub-environment when it is randomized.
    """

    cart_mass: Any
    pole_mass: Any
    pole_half_length: Any
    gravity: Any
    force_mag: Any
    dt: Any
    cart_friction: Any
    pole_friction: Any
    integrator: str

    def __init__(self, base: CartPoleParams, n: int, randomized: Sequence[str]) -> None:
        for name, value in base.to_dict().items():
            setattr(self, name, np.full(n, value) if name in randomized else value)
        self.randomized = tuple(randomized)
        self.update()

    def update(self) -> None:
        """Recompute the derived quantities after fields changed."""
        self.total_mass = self.cart_mass + self.pole_mass
        self.pole_mass_length = self.pole_mass * self.pole_half_length


class CartPoleLabVectorEnv(VectorEnv):
    """``num_envs`` cart-poles of one task, stepped together with numpy.

    Parameters are those of :class:`~cartpole_lab.envs.single.CartPoleLabEnv`, plus
    ``num_envs``. ``render_mode="rgb_array"`` renders every sub-environment (a list of frames).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012  (VectorEnv's instance attribute; replaced per instance)
        "render_modes": ["rgb_array"],
        "render_fps": 50,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        task: Task,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        params: CartPoleParams | Mapping[str, Any] | None = None,
        effects: Effects | Mapping[str, Any] | None = None,
        **options: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs <= 0:
            raise ValueError(f"num_envs: expected a positive integer, got {num_envs!r}")
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode: the vector env renders 'rgb_array' only, got {render_mode!r}")
        self.task = task
        self.num_envs = n = int(num_envs)
        self.base_params, self.effects = split_options(params, effects, options)
        self.max_episode_steps = check_horizon(task, max_episode_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.base_params.dt)}

        self.single_action_space = task.action_space(self.base_params.force_mag)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = extend_space(
            task.observation_space(),
            self.effects.history_actions,
            task.unit_forces,
            self.effects.history_observations,
        )
        self.observation_space = batch_space(self.single_observation_space, n)

        eff = self.effects
        self._continuous = task.unit_forces is None
        self._effects_active = eff.active
        self.params: Any = (  # CartPoleParams, or BatchParams (the same fields) when some are randomized
            BatchParams(self.base_params, n, list(eff.randomize)) if eff.randomize else self.base_params
        )
        self._unit_forces = None if self._continuous else np.asarray(task.unit_forces, dtype=np.float64)
        self._refresh_forces()

        self._rngs: list[np.random.Generator] = []
        self._state: Columns | None = None
        self.steps = np.zeros(n, dtype=np.int64)
        self.prev_done = np.zeros(n, dtype=bool)
        self._low, self._high = RESET_LOW, RESET_HIGH
        # uniform doubles from the raw 64-bit outputs of each sub-env's generator, in blocks
        self._draws_per_reset = 4 + len(eff.randomize) + (eff.randomize_latency is not None)
        self._raw_size = 64 * self._draws_per_reset
        self._unit = np.zeros((n, self._raw_size))  # the doubles they stand for
        self._raw_ptr = np.zeros(n, dtype=np.int64)
        self._draw_offsets = np.arange(self._draws_per_reset)
        if eff.randomize:
            bounds = np.array(list(eff.randomize.values()), dtype=np.float64)
            self._rand_low, self._rand_range = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
        self._effects = EffectsPipeline(eff, n, self.params.dt)
        self._dt_randomized = "dt" in eff.randomize
        self._arange = np.arange(n)
        self._last_force = np.zeros(n)
        self._renderer: CartPoleRenderer | None = None

    # --- helpers -----------------------------------------------------------------------------
    def _refresh_forces(self) -> None:
        if self._continuous:
            self._force_table = None
            return
        f = self.params.force_mag
        self._force_table = self._unit_forces * f if np.ndim(f) == 0 else None

    @property
    def state(self) -> np.ndarray | None:
        """True states, shape ``(num_envs, 4)`` (float64)."""
        return None if self._state is None else np.stack(self._state, axis=1)

    @property
    def dt(self) -> float | np.ndarray:
        """Time step of each sub-environment, s (an array when ``dt`` is randomized)."""
        dt: float | np.ndarray = self.params.dt
        return dt

    def _draw_resets(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start states ``(k, 4)`` and randomized parameters ``(k, r)`` of sub-envs ``idx``.

        With ``randomize_latency`` the last column of the parameters is the latency's uniform.

        The same numbers as :func:`~cartpole_lab.envs.draws.reset_draws` on each sub-env's
        generator, computed from raw outputs fetched in blocks.
        """
        m = self._draws_per_reset
        ptr = self._raw_ptr[idx]
        end = ptr + m
        if end.max() > self._raw_size:
            for i in idx[end > self._raw_size]:
                left = self._unit[i, self._raw_ptr[i] :]
                raw = self._rngs[i].bit_generator.random_raw(self._raw_size - len(left))
                self._unit[i] = np.concatenate((left, unit_doubles(raw)))
                self._raw_ptr[i] = 0
            ptr = self._raw_ptr[idx]
            end = ptr + m
        u = self._unit[idx[:, None], ptr[:, None] + self._draw_offsets]
        self._raw_ptr[idx] = end
        states = self._low + (self._high - self._low) * u[:, :4]
        if self.task.start_angle:
            states[:, 2] += self.task.start_angle
        r = len(self.effects.randomize)
        if r:
            u[:, 4 : 4 + r] = self._rand_low + self._rand_range * u[:, 4 : 4 + r]
        return states, u[:, 4:]

    def _reset_envs(self, idx: np.ndarray, cols: Columns) -> None:
        """Reset sub-envs ``idx`` in place: state columns, parameters, effects."""
        eff = self.effects
        states, drawn = self._draw_resets(idx)
        for c in range(4):
            cols[c][idx] = states[:, c]
        if eff.randomize:
            for k, name in enumerate(eff.randomize):
                getattr(self.params, name)[idx] = drawn[:, k]
            self.params.update()
            self._refresh_forces()
        if self._effects_active:
            latency = None
            if eff.randomize_latency is not None:
                latency = latency_from_unit(drawn[:, -1], eff.randomize_latency)
            self._effects.reset(idx, states, self.params.dt[idx] if self._dt_randomized else None, latency)

    # --- reset -------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment; ``seed`` (int) seeds sub-env ``i`` with ``seed + i``.

        ``options`` may set Gymnasium's ``low`` / ``high`` start bounds (kept for autoresets).
        """
        n = self.num_envs
        eff = self.effects
        seeds: list[int | None] | None = None
        if seed is not None:
            seeds = [seed + i for i in range(n)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: expected an int or {n} seeds, got {len(seeds)}")
        elif not self._rngs:
            seeds = [None] * n
        if seeds is not None:
            self._rngs = [seeding.np_random(None if s is None else int(s))[0] for s in seeds]
            self._raw_ptr[:] = self._raw_size  # fetch afresh
            self._effects.seed(seeds)
        self._low, self._high = gym_utils.maybe_parse_reset_bounds(options, RESET_LOW, RESET_HIGH)
        cols: Columns = (np.empty(n), np.empty(n), np.empty(n), np.empty(n))
        self._reset_envs(self._arange, cols)
        self._state = cols
        self.steps[:] = 0
        self.prev_done[:] = False
        self._last_force = np.zeros(n)
        info: dict[str, Any] = {"state": np.stack(cols, axis=1)}
        if not self._effects_active:
            return self.task.observe_batch(*cols), info
        if eff.randomize:
            info["params"] = {k: getattr(self.params, k).copy() for k in eff.randomize}
        if eff.randomize_latency is not None:
            info["actuator_latency"] = self._effects.latencies.copy()
        self._effects.next_row()
        seen = self._effects.sense(info["state"], info)
        return self._effects.augment(self.task.observe_states(seen)), info

    # --- step --------------------------------------------------------------------------------
    def _commanded(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        n = self.num_envs
        if self._continuous:
            if a.shape not in ((n, 1), (n,)):
                raise ValueError(f"actions: expected forces of shape ({n}, 1), got shape {a.shape}")
            u = a.reshape(n).astype(np.float64)
            if not np.isfinite(u).all():
                raise ValueError("actions: expected finite forces")
            f = self.params.force_mag
            return np.clip(u, -f, f)
        if a.shape != (n,) or a.dtype.kind not in "iub":
            raise ValueError(f"actions: expected {n} integer actions, got {a.dtype} of shape {a.shape}")
        unit_forces = self._unit_forces
        assert unit_forces is not None  # a discrete task has its unit forces
        k = len(unit_forces)
        if n and (a.min() < 0 or a.max() >= k):
            raise ValueError(f"actions: expected integers in [0, {k - 1}]")
        forces: np.ndarray = (
            self._force_table[a] if self._force_table is not None else unit_forces[a] * self.params.force_mag
        )
        return forces

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-environment (NEXT_STEP autoreset)."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        force = self._commanded(actions)
        if self._effects_active:
            return self._step_effects(force)
        new = step_components(self._state, force, self.params, np)
        states, reward, terminated, truncated, force = self._advance(new, force)
        obs = self.task.observe_states(states)
        return obs, reward, terminated, truncated, {"force": force, "state": states}

    def _advance(self, new: Columns, force: np.ndarray) -> tuple[np.ndarray, ...]:
        """Termination, reward and truncation of the stepped states ``new``, then NEXT_STEP autoresets.

        Returns ``(states (N, 4), reward, terminated, truncated, force)``.
        """
        task = self.task
        x, _, theta, _ = new
        terminated = task.terminated_batch(x, theta)
        reward = task.step_reward_batch(x, theta, force, self.base_params.force_mag)
        self.steps += 1
        truncated = self.steps >= self.max_episode_steps
        if self.prev_done.any():
            force = self._autoreset(new, reward, terminated, truncated, force)
        self._state = new
        self.prev_done = terminated | truncated
        if self.render_mode is not None:
            self._last_force = force
        return np.stack(new, axis=1), reward, terminated, truncated, force

    def _autoreset(
        self,
        new: Columns,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        force: np.ndarray,
    ) -> np.ndarray:
        """Reset the sub-envs that ended at the previous step (in place); returns the forces."""
        idx = np.flatnonzero(self.prev_done)
        self._reset_envs(idx, new)
        self.steps[idx] = 0
        reward[idx] = 0.0
        terminated[idx] = False
        truncated[idx] = False
        force = force.copy()
        force[idx] = 0.0
        return force

    def _step_effects(
        self, commanded: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """:meth:`step` with effects: the stages of :class:`EffectsPipeline` around the model step."""
        effects = self._effects
        info: dict[str, Any] = {}
        effects.next_row()
        force = effects.actuate(commanded, info)
        effects.remember(commanded / self.params.force_mag)
        assert self._state is not None  # step() checked
        x, x_dot, theta, theta_dot = self._state
        total = force
        pushes = effects.pushes(self.steps, info)
        if pushes is not None:
            theta_dot, total = apply_pushes(theta_dot, force, *pushes, self.params.dt)
        new = step_components((x, x_dot, theta, theta_dot), total, self.params, np)
        states, reward, terminated, truncated, force = self._advance(new, force)
        seen = effects.observe(states, info)
        info["force"] = force
        info["state"] = states
        if self.effects.randomize:
            info["params"] = {k: getattr(self.params, k).copy() for k in self.effects.randomize}
        return effects.augment(self.task.observe_states(seen)), reward, terminated, truncated, info

    # --- rendering ---------------------------------------------------------------------------
    def render(self) -> list[np.ndarray] | None:  # type: ignore[override]  # a list, as Gymnasium's own
        """One RGB frame per sub-environment (``render_mode="rgb_array"``)."""
        if self.render_mode is None or self._state is None:
            return None

        renderer = getattr(self, "_renderer", None)
        if renderer is None:
            renderer = self._renderer = CartPoleRenderer("rgb_array", fps=self.metadata["render_fps"])
        frames: list[np.ndarray] = []
        half = self.params.pole_half_length
        for i, s in enumerate(np.stack(self._state, axis=1)):
            scene = SceneState(
                state=tuple(s.tolist()),
                x_limit=self.task.x_limit,
                pole_half_length=float(half[i]) if np.ndim(half) else half,
                force=float(self._last_force[i]),
                force_mag=self.base_params.force_mag,
                step=int(self.steps[i]),
                title=f"{self.task.name} [{i}]",
            )
            frame = renderer.render(scene)
            assert frame is not None  # an rgb_array renderer always draws
            frames.append(frame)
        return frames

    def close_extras(self, **kwargs: Any) -> None:
        """Release the renderer."""
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None
