"""``demo_mirror``: the teacher's episodes reflected through the cart-pole's left-right symmetry are
real transitions of the plant, stored beside the originals, and cost no teacher step."""

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.agents import DDQNConfig, collect_teacher_episodes
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.prefill import mirror_episodes, with_mirror
from cartpole_lab.errors import ConfigError

LQR = load_policy("lqr")
QUIET = {"evaluation": {"every": 0, "final": False}, "stop_on_solved": False}


def test_mirrored_transitions_are_transitions_of_the_plant():
    data = collect_teacher_episodes(LQR, "CartPole-v1", episodes=2, seed=3)
    mirror = mirror_episodes(data, n_actions=2)
    assert np.array_equal(mirror.actions, 1 - data.actions) and mirror.steps == data.steps
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    # from a mirrored state, the mirrored action reaches the mirrored next state
    for t in range(0, data.steps, 37):
        env.unwrapped.state = mirror.obs[t].astype(np.float64)
        next_obs, reward, terminated, _, _ = env.step(int(mirror.actions[t]))
        np.testing.assert_allclose(next_obs, mirror.next_obs[t], atol=1e-5)
        assert reward == mirror.rewards[t] and terminated == mirror.terminated[t]
    env.close()


def test_with_mirror_appends_the_reflection_after_the_episodes():
    data = collect_teacher_episodes(LQR, "CartPole-v1", episodes=1, seed=5)
    both = with_mirror(data, n_actions=2)
    n = data.steps
    assert both.steps == 2 * n and list(both.lengths) == [n, n]
    np.testing.assert_array_equal(both.obs[:n], data.obs)
    np.testing.assert_array_equal(both.obs[n:], -data.obs)
    np.testing.assert_array_equal(both.actions[n:], 1 - data.actions)
    np.testing.assert_array_equal(both.truncated[n:], data.truncated)


@pytest.mark.parametrize("n_step", [1, 3])
def test_the_trainer_stores_twice_the_demos_and_charges_only_the_teachers_steps(n_step):
    cfg = DDQNConfig.preset("dqfd", prefill_episodes=1, pretrain_steps=2, n_step=n_step, **QUIET)
    plain = DDQNTrainer(cfg, [0, 1], "CartPole-v1", teacher=LQR)
    mirrored = DDQNTrainer(cfg.replace(demo_mirror=True), [0, 1], "CartPole-v1", teacher=LQR)
    plain.before_training()
    mirrored.before_training()
    assert [s.teacher_steps for s in mirrored.seeds] == [s.teacher_steps for s in plain.seeds]
    assert [s.env_steps for s in mirrored.seeds] == [plain.assist.demo_steps(i) for i in range(2)]
    assert list(mirrored.buffers.demo_sizes()) == [2 * int(n) for n in plain.buffers.demo_sizes()]
    held = mirrored.buffers.demos
    assert held is not None
    size = int(plain.buffers.demo_sizes()[0])
    # the second half of seed 0's demo memory is the first half reflected
    np.testing.assert_allclose(held.obs[0, size : 2 * size], -held.obs[0, :size])
    np.testing.assert_array_equal(held.actions[0, size : 2 * size], 1 - held.actions[0, :size])


def test_off_by_default_and_left_out_of_the_saved_form():
    assert DDQNConfig().demo_mirror is False
    assert "demo_mirror" not in DDQNConfig.preset("dqfd").to_dict()
    saved = DDQNConfig.preset("dqfd", demo_mirror=True).to_dict()
    assert saved["demo_mirror"] is True and DDQNConfig.from_dict(saved).demo_mirror is True


def test_refused_without_demos_or_on_a_history_observation():
    with pytest.raises(ConfigError, match="demo_mirror: needs prefill_episodes"):
        DDQNTrainer(DDQNConfig(demo_mirror=True, **QUIET), [0], "CartPole-v1", teacher=LQR)
    cfg = DDQNConfig(prefill_episodes=1, demo_mirror=True, **QUIET)
    with pytest.raises(ConfigError, match="demo_mirror: needs the bare 4-entry cart-pole state"):
        DDQNTrainer(
            cfg,
            [0],
            "cartpole_lab/Balance-v0",
            env_kwargs={"actuator_latency": 2, "history_actions": 2},
            teacher=LQR,
        )
