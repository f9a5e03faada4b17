"""The evaluation harness on the cartpole_lab environments and on Gymnasium's CartPole-v1."""

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401
from cartpole_lab import evaluate, load_policy
from cartpole_lab.evaluation import UPRIGHT_ANGLE


def test_cartpole_v1_still_works_with_effort_from_the_actions():
    result = evaluate(load_policy("lqr"), "CartPole-v1", episodes=20, seed=0)
    assert (result.returns == 500).all() and result.truncated.all()
    np.testing.assert_allclose(result.control_effort, 500 * 10.0 * 0.02)  # bang-bang at 10 N
    assert (result.max_abs_theta < 0.2).all()


def test_short_names_and_our_vector_env():
    result = evaluate(load_policy("lqr"), "balance", episodes=10, seed=0)
    assert result.env_id == "cartpole_lab/Balance-v0"
    np.testing.assert_allclose(result.control_effort, 100.0)


def _replay(env_id, policy, seed, **kwargs):
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    dt = env.unwrapped.params.dt
    states = [env.unwrapped.state]
    ret = effort = 0.0
    while True:
        obs, r, term, trunc, info = env.step(policy.act(obs))
        ret += r
        effort += abs(info["force"]) * dt
        states.append(env.unwrapped.state)
        if term or trunc:
            return ret, effort, np.array(states), dt


def test_episode_i_is_the_single_env_seeded_seed_plus_i():
    policy = load_policy("lqr", action="continuous")
    kwargs = {"sensor_noise": 0.01, "random_pushes": {"rate": 1.0, "magnitude": 0.5}, "actuator_latency": 1}
    result = evaluate(policy, "balance-continuous", episodes=4, seed=10, **kwargs)
    for i in range(4):
        ret, effort, states, _ = _replay("cartpole_lab/BalanceContinuous-v0", policy, 10 + i, **kwargs)
        assert result.returns[i] == ret
        np.testing.assert_allclose(result.control_effort[i], effort, rtol=1e-12)
        assert result.max_abs_x[i] == np.abs(states[:, 0]).max()


@pytest.mark.slow
def test_time_to_upright_on_swingup():
    forces = (-10.0, 0.0, 10.0)
    policy = load_policy("lqr", forces=forces)
    result = evaluate(policy, "swingup", episodes=10, seed=0)
    assert np.isfinite(result.time_to_upright).any()  # LQR on the wrapped angle swings some up
    for i in range(10):
        _, _, states, dt = _replay("cartpole_lab/SwingUp-v0", policy, i)
        up = np.abs((states[:, 2] + np.pi) % (2 * np.pi) - np.pi) < UPRIGHT_ANGLE
        hold = int(np.ceil(1.0 / dt - 1e-9))
        starts = [k for k in range(len(up) - hold + 1) if up[k : k + hold].all()]
        expected = starts[0] * dt if starts else np.nan
        np.testing.assert_allclose(result.time_to_upright[i], expected)
    summary = result.summary()
    assert summary["held_upright"] == int(np.isfinite(result.time_to_upright).sum())
