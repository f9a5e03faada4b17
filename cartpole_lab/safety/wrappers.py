"""A safety filter around any cartpole_lab environment, for learning and for evaluation.

:class:`SafeAction` wraps a single environment, :class:`SafeActionVector` a vector one (the
filter then acts on all ``N`` sub-environments at once). At every step the learner's action is
turned into the force it maps to (a discrete action's force, or the continuous force), the
filter replaces it by a certified one where it must, and the environment receives the action
of that force. The filter sees what the learner sees: the observation (the state part of it).

**What the learner stores.** The learner keeps *its own* action, and the reward of a step the
filter changed is lowered by ``penalty``. The wrapped environment is a Markov environment in
its own right (the filter is a deterministic function of the observation and of the commands it
has sent), so the learner's transitions ``(obs, own action, reward - penalty, next obs)`` are
true samples of it (``penalty_scale = "change"``: the penalty sized by how far the
filter moved the force, ``|dF| / force_max``, so a continuous learner is charged in proportion
to its error): no learner has to be changed, on-policy learners (PPO) keep the
probabilities of the actions they chose, and the penalty teaches the learner the actions the
filter would change, so the intervention rate falls as it learns and the learner alone becomes
safer. (Storing the filtered action instead would need every learner's replay to read it from
``info``, and would mislabel an on-policy learner's samples.) ``info["original_reward"]`` keeps
the reward before the penalty (as a shaping wrapper's does), so every return the project reports
is on the task's own reward.

Every step's ``info`` says what happened: ``safety_intervened`` (the action was changed),
``safety_fallback`` (no force could be certified: the backup acted), ``proposed_action`` and
``safe_action`` (for a discrete task: which action was changed to which), ``proposed_force``,
``safe_force``, ``safety_seconds`` (the filter's time), ``safety_violation`` (the true state
or the applied force broke a constraint) and which one: ``safety_track_violation``,
``safety_angle_violation``, ``safety_force_violation``. :attr:`SafeAction.stats` (a
:class:`~cartpole_lab.safety.measures.SafetyStats`) accumulates them over the wrapper's life.

``gymnasium.make(id, safety={...})`` and ``gymnasium.make_vec(id, n, safety={...})`` of the
cartpole_lab ids return wrapped environments (:func:`with_safety` on the registered entry
points), so a study or the command line declares a filter as an environment option:
``options = { safety = { filter = "mpsf", x_max = 1.0 } }``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from cartpole_lab.safety.base import FilterStep, SafetyFilter
from cartpole_lab.safety.factory import filter_for_env
from cartpole_lab.safety.limits import SafetyConfig
from cartpole_lab.safety.measures import VIOLATION_KINDS, SafetyStats


def observed_states(obs: np.ndarray, observation: str) -> np.ndarray:
    """The states ``(N, 4)`` in observations ``(N, d)`` of a task's layout (``"trig"``: the angle
    from cos and sin)."""
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    if observation == "trig":
        return np.stack((o[:, 0], o[:, 1], np.arctan2(o[:, 3], o[:, 2]), o[:, 4]), axis=1)
    return o[:, :4]


class _Core:
    """What both wrappers share: the filter, the action <-> force maps, the counts."""

    def __init__(
        self, env: Any, safety: SafetyConfig | Mapping[str, Any] | str, flt: SafetyFilter | None
    ) -> None:
        self.config = SafetyConfig.coerce(safety)
        self.filter = flt if flt is not None else filter_for_env(env, self.config)
        base = env.unwrapped
        self.task = base.task
        force_mag = float(base.base_params.force_mag)
        units = self.task.unit_forces
        self.action_forces = None if units is None else np.asarray(units, dtype=np.float64) * force_mag
        self.stats = SafetyStats(self.filter.limits, float(base.base_params.dt))
        self.penalty = float(self.config.penalty)
        self.penalty_by_change = self.config.penalty_scale == "change"

    def penalties(self, out: FilterStep, intervened: np.ndarray) -> np.ndarray:
        """The penalty of each loop's step ``(N,)``: ``penalty`` where the filter changed the action
        (times ``|dF| / force_max`` under ``penalty_scale = "change"``), 0 elsewhere."""
        size = (
            np.abs(out.forces - out.proposed) / self.filter.limits.force_max
            if self.penalty_by_change
            else 1.0
        )
        charged: np.ndarray = self.penalty * size * np.asarray(intervened, dtype=np.float64)
        return charged

    def proposed_forces(self, actions: np.ndarray, n: int) -> np.ndarray:
        if self.action_forces is None:
            return np.asarray(actions, dtype=np.float64).reshape(n)
        forces: np.ndarray = self.action_forces[np.asarray(actions, dtype=np.int64).reshape(n)]
        return forces

    def actions_of(self, forces: np.ndarray, proposed: Any, n: int) -> np.ndarray:
        if self.action_forces is None:
            return forces.reshape(n, 1).astype(np.float32)
        index: np.ndarray = np.abs(forces[:, None] - self.action_forces[None, :]).argmin(axis=1)
        return index

    def record(
        self,
        out: FilterStep,
        actions: np.ndarray,
        safe: np.ndarray,
        info: dict[str, Any],
        mask: np.ndarray | None,
    ) -> np.ndarray:
        """Record a step; returns where the filter intervened (masked)."""
        state = np.asarray(info["state"], dtype=np.float64)
        applied = info.get("force")
        violation = self.stats.record(state, applied, out.intervened, out.fallback, out.seconds, mask)
        intervened = out.intervened if mask is None else out.intervened & mask
        info["safety_intervened"] = intervened
        info["safety_fallback"] = out.fallback if mask is None else out.fallback & mask
        info["proposed_force"] = out.proposed
        info["safe_force"] = out.forces
        info["proposed_action"] = actions
        info["safe_action"] = safe
        info["safety_seconds"] = out.seconds
        info["safety_violation"] = violation["track"] | violation["angle"] | violation["force"]
        for kind in VIOLATION_KINDS:
            info[f"safety_{kind}_violation"] = violation[kind]
        return intervened


class SafeAction(gym.Wrapper[Any, Any, Any, Any]):
    """A safety filter between an agent and a cartpole_lab environment (see the module docstring).

    Parameters
    ----------
    env : gymnasium.Env
        A cartpole_lab environment (possibly wrapped: shaping, time limit).
    safety : SafetyConfig, mapping or str
        The filter's declaration (:class:`~cartpole_lab.safety.limits.SafetyConfig`).
    filter : SafetyFilter, optional
        A filter built already (``safety`` then only gives the ``penalty``).
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        safety: SafetyConfig | Mapping[str, Any] | str = "mpsf",
        filter: SafetyFilter | None = None,
    ) -> None:
        super().__init__(env)
        self.core = _Core(env, safety, filter)
        self.filter = self.core.filter
        self.stats = self.core.stats
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the environment and the filter (nothing in flight)."""
        obs, info = self.env.reset(**kwargs)
        self.filter.reset(1)
        self._obs = np.asarray(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Filter ``action``, step with the safe one; the reward lowered by ``penalty`` when it changed."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        core = self.core
        proposed_action = np.asarray(action)
        proposed = core.proposed_forces(proposed_action, 1)
        out = self.filter.filter_batch(observed_states(self._obs[None], self.task_observation), proposed)
        safe = core.actions_of(out.forces, proposed_action, 1)
        safe_action: Any = int(safe[0]) if core.action_forces is not None else safe[0]
        obs, reward, terminated, truncated, info = self.env.step(safe_action)
        info = dict(info)
        info.setdefault("state", np.asarray(self.state_of(), dtype=np.float64))
        info["force"] = np.atleast_1d(np.asarray(info.get("force", out.forces[0]), dtype=np.float64))
        info["state"] = np.atleast_2d(info["state"])
        intervened = core.record(out, proposed_action.reshape(1), safe, info, None)
        for key in ("state", "force"):
            info[key] = info[key][0]
        for key in (
            "safety_intervened",
            "safety_fallback",
            "safety_violation",
            *(f"safety_{kind}_violation" for kind in VIOLATION_KINDS),
            "proposed_force",
            "safe_force",
        ):
            info[key] = info[key][0].item()
        info["proposed_action"] = action
        info["safe_action"] = safe_action
        if core.penalty and intervened[0]:
            info.setdefault("original_reward", reward)
            reward = float(reward) - float(core.penalties(out, intervened)[0])
        self._obs = np.asarray(obs)
        return obs, reward, terminated, truncated, info

    def state_of(self) -> Any:
        """The environment's true state (the single env's fast path leaves it out of ``info``)."""
        base: Any = self.env.unwrapped
        return base.state

    @property
    def task_observation(self) -> str:
        """The task's observation layout."""
        return str(self.core.task.observation)


class SafeActionVector(VectorWrapper):
    """:class:`SafeAction` for a cartpole_lab vector environment: one filter over its ``N`` sub-envs.

    Sub-environments that autoreset (the step after they ended ignores its action) restart their
    filter's record there and are not counted.
    """

    def __init__(
        self,
        env: VectorEnv,
        safety: SafetyConfig | Mapping[str, Any] | str = "mpsf",
        filter: SafetyFilter | None = None,
    ) -> None:
        super().__init__(env)
        self.core = _Core(env, safety, filter)
        self.filter = self.core.filter
        self.stats = self.core.stats
        self._obs: np.ndarray | None = None
        self._done = np.zeros(self.num_envs, dtype=bool)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset every sub-env and the filter."""
        obs, info = self.env.reset(**kwargs)
        self.filter.reset(self.num_envs)
        self._obs = np.asarray(obs)
        self._done[:] = False
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter the actions of every sub-env, step with the safe ones."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        core, n = self.core, self.num_envs
        if self._done.any():
            self.filter.reset(n, self._done)
        proposed_actions = np.asarray(actions)
        proposed = core.proposed_forces(proposed_actions, n)
        out = self.filter.filter_batch(observed_states(self._obs, str(core.task.observation)), proposed)
        safe = core.actions_of(out.forces, proposed_actions, n)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        info = dict(info)
        live = ~self._done
        intervened = core.record(out, proposed_actions, safe, info, live)
        if core.penalty and intervened.any():
            info.setdefault("original_reward", np.asarray(reward, dtype=np.float64).copy())
            reward = np.asarray(reward, dtype=np.float64) - core.penalties(out, intervened)
        self._obs = np.asarray(obs)
        self._done = np.asarray(terminated) | np.asarray(truncated)
        return obs, reward, terminated, truncated, info


def safety_filter_name(env: Any) -> str | None:
    """The name of the filter wrapping ``env`` (``"mpsf"``, ``"cbf"``, ``"none"``: measured only),
    or ``None`` when no safety wrapper is on it (looked up through the wrappers around it)."""
    while env is not None:
        if isinstance(env, (SafeAction, SafeActionVector)):
            return str(env.filter.name)
        env = getattr(env, "env", None)
    return None


def apply_safety(env: Any, safety: SafetyConfig | Mapping[str, Any] | str | None) -> Any:
    """``env`` wrapped in :class:`SafeAction` / :class:`SafeActionVector`; ``None``: ``env`` itself."""
    if safety is None:
        return env
    if isinstance(env, VectorEnv):
        return SafeActionVector(env, safety)
    return SafeAction(env, safety)


def with_safety(env_factory: Callable[..., Any]) -> Callable[..., Any]:
    """An env constructor that also takes ``safety=`` (a :class:`SafetyConfig` declaration).

    Register the result as an ``entry_point`` / ``vector_entry_point``, so that
    ``gymnasium.make(id, safety=...)`` returns a filtered environment. The filter is the
    outermost wrapper of the factory's env (around a shaping wrapper: the penalty is on the
    shaped reward, ``original_reward`` stays the task's).
    """

    def make(*args: Any, safety: Any = None, **kwargs: Any) -> Any:
        return apply_safety(env_factory(*args, **kwargs), safety)

    make.__name__ = make.__qualname__ = f"safe_{getattr(env_factory, '__name__', 'env')}"
    make.__doc__ = f"{getattr(env_factory, '__name__', 'env')} with ``safety=``."
    make.metadata = getattr(env_factory, "metadata", {})  # type: ignore[attr-defined]
    return make
