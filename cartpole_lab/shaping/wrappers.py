"""Gymnasium wrappers that add a shaping term to the reward and keep the original in ``info``.

Every shaped step reports ``info["original_reward"]`` (the environment's reward, what every
metric uses) and ``info["shaping"]`` (the term added); in a vector environment both are arrays
of shape ``(num_envs,)`` with the usual ``"_original_reward"`` / ``"_shaping"`` masks.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from cartpole_lab.shaping.base import Shaping


class ShapedReward(gym.Wrapper):
    """Adds ``shaping``'s term to the reward of a single environment.

    The potential restarts at every :meth:`reset` from the episode's first observation. Put it
    inside a ``TimeLimit`` or outside, either works: truncation is not terminal, so it changes
    nothing in the term.

    Parameters
    ----------
    env : gymnasium.Env
        The environment (observations of shape ``(4,)``).
    shaping : Shaping
        The shaping.
    """

    def __init__(self, env: gym.Env, shaping: Shaping) -> None:
        super().__init__(env)
        self.shaping = shaping
        self._carried = 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the environment and the carried potential."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._carried = self.shaping.start_one(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step; the reward is ``original + shaping``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        shaping, self._carried = self.shaping.term_one(self._carried, obs, bool(terminated))
        original = float(reward)
        info = dict(info)
        info["original_reward"] = original
        info["shaping"] = shaping
        return obs, original + shaping, terminated, truncated, info


class ShapedRewardVector(VectorWrapper):
    """Adds ``shaping``'s term to the rewards of a vector environment, all envs at once.

    Handles the three autoreset modes of Gymnasium vector environments:

    - ``NEXT_STEP`` (the default of ``CartPoleVectorEnv`` and of this project's envs): the step
      after an episode's end returns the new episode's first observation with reward 0; its
      shaping term is 0 too and the potential restarts from that observation.
    - ``SAME_STEP``: the ending step returns the new first observation and puts the last one in
      ``info["final_obs"]``; the term uses the last observation and the potential restarts from
      the returned one.
    - ``DISABLED``: the caller resets ended episodes with ``reset(options={"reset_mask": m})``;
      the potential restarts for the masked environments only.

    Parameters
    ----------
    env : gymnasium.vector.VectorEnv
        The vector environment (observations of shape ``(num_envs, 4)``).
    shaping : Shaping
        The shaping.
    """

    def __init__(self, env: VectorEnv, shaping: Shaping) -> None:
        super().__init__(env)
        self.shaping = shaping
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = AutoresetMode(mode) if isinstance(mode, str) else mode
        n = env.num_envs
        self._carried = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset (all, or the environments of ``options["reset_mask"]``) and their potentials."""
        # a list of seeds is what gymnasium's vector envs take, though VectorEnv.reset is annotated int
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        start = self.shaping.start(np.asarray(obs))
        mask = None if options is None else options.get("reset_mask")
        if mask is None:
            self._carried = start
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask, dtype=bool)
            self._carried[mask] = start[mask]
            self._autoreset[mask] = False
        return obs, info

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step all environments; the rewards are ``original + shaping``."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        obs_arr = np.asarray(obs)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        original = np.asarray(reward, dtype=np.float64)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            done = terminated | truncated
            if done.any() and "final_obs" in info:
                last = obs_arr.astype(np.float64, copy=True)
                last[done] = np.stack([np.asarray(o) for o in info["final_obs"][done]])
                term, carried = self.shaping.term(self._carried, last, terminated)
                carried[done] = self.shaping.start(obs_arr[done])
            else:
                term, carried = self.shaping.term(self._carried, obs_arr, terminated)
        else:
            term, carried = self.shaping.term(self._carried, obs_arr, terminated)
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                # the reset step: the carried value is already start(obs) by contract
                term[self._autoreset] = 0.0
                self._autoreset = terminated | truncated
        self._carried = carried
        info = dict(info)
        info["original_reward"] = original
        info["_original_reward"] = np.ones(self.num_envs, dtype=bool)
        info["shaping"] = term
        info["_shaping"] = np.ones(self.num_envs, dtype=bool)
        return obs, original + term, terminated, truncated, info


def original_reward(reward: Any, info: dict[str, Any]) -> Any:
    """The environment's original reward of a step: ``info["original_reward"]`` if shaped, else ``reward``.

    Agents and metrics call this so that they work on shaped and unshaped environments alike.
    """
    return info.get("original_reward", reward)
