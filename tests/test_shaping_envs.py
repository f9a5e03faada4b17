"""Shaping through the project's own environments: ``gymnasium.make(id, shaping=...)``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab.shaping import ShapedReward, ShapedRewardVector

IDS = (
    "cartpole_lab/Balance-v0",
    "cartpole_lab/BalanceContinuous-v0",
    "cartpole_lab/SwingUp-v0",
    "cartpole_lab/SwingUpContinuous-v0",
)


def _shaped_layer(env: gym.Env) -> ShapedReward:
    inner = env
    while not isinstance(inner, ShapedReward):
        inner = inner.env
    return inner


@pytest.mark.parametrize("env_id", IDS)
def test_make_and_make_vec_take_a_shaping(env_id: str) -> None:
    env = gym.make(env_id, shaping="barrier", shaping_options={"gamma": 0.95})
    layer = _shaped_layer(env)
    assert layer.shaping.gamma == 0.95
    swing_up = "SwingUp" in env_id
    # the limits come from the task: swing-up has no angle limit, a longer track
    assert (layer.shaping.potential.limits.size == 1) == swing_up
    env.reset(seed=0)
    env.action_space.seed(0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == pytest.approx(info["original_reward"] + info["shaping"])

    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", shaping="energy")
    assert isinstance(venv, ShapedRewardVector)
    venv.reset(seed=0)
    venv.action_space.seed(0)
    _, rewards, _, _, info = venv.step(venv.action_space.sample())
    np.testing.assert_allclose(rewards, info["original_reward"] + info["shaping"])


def test_plain_make_is_unshaped() -> None:
    env = gym.make("cartpole_lab/Balance-v0")
    env.reset(seed=0)
    assert "original_reward" not in env.step(0)[4]


@pytest.mark.parametrize("name", ["energy", "lyapunov", "barrier"])
def test_swing_up_returns_telescope(name: str) -> None:
    env = gym.make(
        "cartpole_lab/SwingUp-v0", max_episode_steps=40, shaping=name, shaping_options={"gamma": 1.0}
    )
    potential = _shaped_layer(env).shaping.potential
    env.action_space.seed(1)
    for k in range(3):
        obs, _ = env.reset(seed=k)
        s0, shaped, original = obs.copy(), 0.0, 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            shaped += reward
            original += info["original_reward"]
            if terminated or truncated:
                break
        end = 0.0 if terminated else potential.one(obs)
        assert shaped == pytest.approx(original + end - potential.one(s0), abs=1e-9)


def test_evaluate_reports_the_original_reward_of_a_shaped_env() -> None:
    from cartpole_lab import evaluate
    from cartpole_lab.controllers import LQRController

    policy = LQRController().discrete()
    plain = evaluate(policy, "cartpole_lab/Balance-v0", episodes=4, seed=0, max_episode_steps=50)
    shaped = evaluate(
        policy, "cartpole_lab/Balance-v0", episodes=4, seed=0, max_episode_steps=50, shaping="upright-centred"
    )
    np.testing.assert_array_equal(shaped.returns, plain.returns)
    np.testing.assert_array_equal(shaped.lengths, plain.lengths)
