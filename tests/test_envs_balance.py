"""Balance-v0 with defaults is Gymnasium's CartPole-v1, step by step, bit for bit."""

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401  (registers the environments)
from cartpole_lab import load_policy


def _wrapper_stack(env):
    names = []
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    return names


def test_registered_like_cartpole_v1():
    ours, theirs = gym.spec("cartpole_lab/Balance-v0"), gym.spec("CartPole-v1")
    assert ours.max_episode_steps == theirs.max_episode_steps == 500
    assert ours.reward_threshold == theirs.reward_threshold
    assert ours.vector_entry_point is not None
    a, b = gym.make("cartpole_lab/Balance-v0"), gym.make("CartPole-v1")
    assert _wrapper_stack(a) == _wrapper_stack(b) == ["TimeLimit", "OrderEnforcing", "PassiveEnvChecker"]
    assert a.action_space == b.action_space
    assert a.observation_space == b.observation_space
    assert a.unwrapped.max_episode_steps == 500


def _policies():
    lqr = load_policy("lqr")
    return {
        "random": lambda obs, rng: int(rng.integers(2)),
        "lqr": lambda obs, rng: lqr.act(obs),
        "lqr-with-mistakes": lambda obs, rng: lqr.act(obs) ^ int(rng.random() < 0.2),
    }


@pytest.mark.slow
@pytest.mark.parametrize("policy_name", ["random", "lqr", "lqr-with-mistakes"])
@pytest.mark.parametrize("unwrapped", [False, True])
def test_whole_episodes_equal_cartpole_v1(policy_name, unwrapped):
    policy = _policies()[policy_name]
    ours, theirs = gym.make("cartpole_lab/Balance-v0"), gym.make("CartPole-v1")
    if unwrapped:  # the env's own truncation, without gym.make's TimeLimit
        ours = ours.unwrapped
    endings = set()
    for seed in range(6):
        rng = np.random.default_rng(seed)
        o1, _ = ours.reset(seed=seed)
        o2, _ = theirs.reset(seed=seed)
        assert o1.dtype == o2.dtype == np.float32
        np.testing.assert_array_equal(o1, o2)
        for _ in range(600):
            a = policy(o1, rng)
            o1, r1, te1, tr1, _ = ours.step(a)
            o2, r2, te2, tr2, _ = theirs.step(a)
            np.testing.assert_array_equal(o1, o2)
            assert (r1, te1, tr1) == (r2, te2, tr2)
            if te1 or tr1:
                endings.add("terminated" if te1 else "truncated")
                break
        else:
            pytest.fail("episode did not end within 600 steps")
    if policy_name == "lqr":
        assert endings == {"truncated"}
    if policy_name == "random":
        assert endings == {"terminated"}


def test_reset_bounds_option_like_gymnasium():
    ours, theirs = gym.make("cartpole_lab/Balance-v0"), gym.make("CartPole-v1")
    opts = {"low": -0.2, "high": 0.1}
    np.testing.assert_array_equal(ours.reset(seed=5, options=opts)[0], theirs.reset(seed=5, options=opts)[0])


def test_unseeded_resets_continue_the_generator_like_gymnasium():
    ours, theirs = gym.make("cartpole_lab/Balance-v0"), gym.make("CartPole-v1")
    ours.reset(seed=11)
    theirs.reset(seed=11)
    for _ in range(3):
        np.testing.assert_array_equal(ours.reset()[0], theirs.reset()[0])


def test_invalid_discrete_action_is_rejected():
    env = gym.make("cartpole_lab/Balance-v0").unwrapped
    env.reset(seed=0)
    for bad in (2, -1, 0.5, "1"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    env.step(np.int64(1))  # numpy integers are fine
