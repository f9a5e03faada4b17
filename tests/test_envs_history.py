"""The action-history observation: declared, in the single and vector envs, on the policy's side."""

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401
from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.envs import Effects
from cartpole_lab.envs.history import HistoryPolicy, history_layout, wrap_saved_policy


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_history_actions_is_validated(bad):
    with pytest.raises(ValueError, match="history_actions"):
        Effects(history_actions=bad)
    with pytest.raises(ValueError, match="history_actions"):
        gym.make("cartpole_lab/Balance-v0", history_actions=bad)


def test_declared_as_data_and_active():
    eff = Effects.from_dict({"history_actions": 3})
    assert eff.active and not eff.noisy
    assert eff.to_dict()["history_actions"] == 3
    assert Effects.from_dict(eff.to_dict()) == eff
    assert not Effects().active


@pytest.mark.parametrize(
    ("env_id", "width", "bound"),
    [
        ("cartpole_lab/Balance-v0", 4, 1.0),
        ("cartpole_lab/SwingUp-v0", 4, 1.0),
        ("cartpole_lab/BalanceContinuous-v0", 4, 1.0),
    ],
)
def test_observation_space_grows(env_id, width, bound):
    env = gym.make(env_id, history_actions=3)
    space = env.observation_space
    assert space.shape == (width + 3,)
    plain = gym.make(env_id).observation_space
    np.testing.assert_array_equal(space.low[:width], plain.low)
    np.testing.assert_array_equal(space.high[width:], bound)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (width + 3,) and space.contains(obs)
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", history_actions=3)
    assert envs.single_observation_space == space and envs.observation_space.shape == (2, width + 3)


def test_discrete_history_is_the_last_unit_forces_most_recent_first():
    env = gym.make("cartpole_lab/SwingUp-v0", history_actions=3).unwrapped  # actions -F, 0, +F
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[4:], [0, 0, 0])
    units = {0: -1.0, 1: 0.0, 2: 1.0}
    sent = []
    for a in (2, 0, 0, 1, 2):
        obs, *_ = env.step(a)
        sent.insert(0, units[a])
        expected = [*sent, 0.0, 0.0, 0.0][:3]
        np.testing.assert_array_equal(obs[4:], expected)
    obs, _ = env.reset(seed=2)
    np.testing.assert_array_equal(obs[4:], [0, 0, 0])


def test_continuous_history_is_the_commanded_force_over_force_mag():
    env = gym.make("cartpole_lab/BalanceContinuous-v0", history_actions=2, force_mag=8.0)
    env.reset(seed=0)
    env.step(np.array([2.0], dtype=np.float32))
    obs, *_ = env.step(np.array([-30.0], dtype=np.float32))  # clipped at -force_mag
    np.testing.assert_allclose(obs[4:], [-1.0, 0.25])


def test_history_holds_every_command_in_flight():
    """With latency d and history d, the oldest entry is the force applied at the next step."""
    d = 4
    env = gym.make("cartpole_lab/Balance-v0", actuator_latency=d, history_actions=d, sensor_noise=0.01)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        oldest = obs[-1]
        obs, _, term, trunc, info = env.step(int(rng.integers(2)))
        assert info["force"] == oldest * 10.0
        if term or trunc:
            break


@pytest.mark.parametrize("env_id", ["cartpole_lab/Balance-v0", "cartpole_lab/SwingUpContinuous-v0"])
def test_vector_equals_single_envs_seeded_seed_plus_i_across_autoresets(env_id):
    kwargs = {
        "actuator_latency": 2,
        "history_actions": 3,
        "history_observations": 2,
        "sensor_noise": 0.01,
        "randomize": {"force_mag": (6.0, 12.0)},
    }
    n = 3
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs, _ = envs.reset(seed=11)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=11 + i)
        assert obs[i].tobytes() == o.tobytes()
    discrete = isinstance(singles[0].action_space, gym.spaces.Discrete)
    rng = np.random.default_rng(5)
    done = np.zeros(n, dtype=bool)
    resets = 0
    for t in range(250):
        if discrete:
            actions = rng.integers(0, 2, n)
        else:
            actions = rng.uniform(-12, 12, (n, 1)).astype(np.float32)
        obs, reward, term, trunc, _ = envs.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, _ = env.reset()
                resets += 1
                width = len(o) // 3 - 1  # (1 + 2 past) * d + 3
                np.testing.assert_array_equal(o[width : width + 3], 0.0)
                np.testing.assert_array_equal(o[width + 3 :], np.tile(o[:width], 2))
            else:
                o, r, te, tr, _ = env.step(int(actions[i]) if discrete else actions[i])
                assert (reward[i], term[i], trunc[i]) == (r, te, tr)
            assert obs[i].tobytes() == o.tobytes(), (t, i)
        done = term | trunc
    assert resets >= 2


def _random_network(inputs, seed=0):
    rng = np.random.default_rng(seed)
    w = [rng.normal(size=(inputs, 16)), rng.normal(size=16), rng.normal(size=(16, 2)), rng.normal(size=2)]
    return QNetworkPolicy([x.astype(np.float32) for x in w])


def test_policy_side_history_equals_the_envs():
    """A history-trained network acts the same on a plain env (its own history) as on a history env."""
    net = _random_network(4 + 2, seed=3)
    kwargs = {"actuator_latency": 2, "sensor_noise": 0.005}
    with_env = evaluate(net, "balance", episodes=20, seed=4, history_actions=2, **kwargs)
    wrapped = HistoryPolicy(net, 2)
    on_plain = evaluate(wrapped, "balance", episodes=20, seed=4, **kwargs)
    on_history = evaluate(wrapped, "balance", episodes=20, seed=4, history_actions=2, **kwargs)
    assert len(set(with_env.returns.tolist())) > 1  # the episodes differ: a comparison that can fail
    np.testing.assert_array_equal(on_plain.returns, with_env.returns)
    np.testing.assert_array_equal(on_history.returns, with_env.returns)
    with pytest.raises(ValueError, match="history_actions=2"):
        wrapped.act_batch(np.zeros((3, 5)))


def test_observation_history_is_the_previous_observations_most_recent_first():
    env = gym.make("cartpole_lab/Balance-v0", history_observations=2, sensor_noise=0.01).unwrapped
    first, _ = env.reset(seed=0)
    assert env.observation_space.shape == (12,) and env.observation_space.contains(first)
    np.testing.assert_array_equal(first[4:], np.tile(first[:4], 2))  # the first one repeated
    seen = [first[:4]]
    for a in (1, 0, 1, 1):
        obs, *_ = env.step(a)
        np.testing.assert_array_equal(obs[4:8], seen[-1])
        np.testing.assert_array_equal(obs[8:], seen[-2] if len(seen) > 1 else seen[-1])
        seen.append(obs[:4])


def test_policy_side_history_with_past_observations_equals_the_envs():
    net = _random_network(4 + 1 + 2 * 4, seed=7)
    kwargs = {"actuator_latency": 1, "sensor_noise": 0.01}
    history = {"history_actions": 1, "history_observations": 2}
    with_env = evaluate(net, "balance", episodes=20, seed=1, **history, **kwargs)
    on_plain = evaluate(HistoryPolicy(net, 1, past=2), "balance", episodes=20, seed=1, **kwargs)
    assert len(set(with_env.returns.tolist())) > 1
    np.testing.assert_array_equal(on_plain.returns, with_env.returns)
    meta = {"observation": {"history_actions": 1, "history_observations": 2, "action_values": [-1, 1]}}
    wrapped = wrap_saved_policy(net, meta)
    assert (wrapped.base_dim, wrapped.k, wrapped.past, wrapped.width) == (4, 1, 2, 13)


def test_wrap_saved_policy_from_metadata():
    net = _random_network(4 + 3)
    assert wrap_saved_policy(net, {"observation": None}) is net
    wrapped = wrap_saved_policy(net, {"observation": {"history_actions": 3, "action_values": [-1.0, 1.0]}})
    assert isinstance(wrapped, HistoryPolicy) and wrapped.base_dim == 4 and wrapped.k == 3


@pytest.mark.slow
def test_controllers_read_the_state_columns_of_a_history_observation():
    lqr = load_policy("lqr")
    plain = evaluate(lqr, "balance", episodes=10, seed=0, actuator_latency=3)
    history = evaluate(lqr, "balance", episodes=10, seed=0, actuator_latency=3, history_actions=5)
    np.testing.assert_array_equal(plain.returns, history.returns)
    pid = evaluate(
        load_policy("pid", action="continuous"), "balance-continuous", episodes=5, seed=0, history_actions=2
    )
    assert pid.returns.min() == 500


def test_history_layout_names_every_entry_of_the_observation():
    env = gym.make("cartpole_lab/Balance-v0", history_actions=2, history_observations=1)
    names = history_layout(("x", "x_dot", "theta", "theta_dot"), 2, 1)
    assert len(names) == env.observation_space.shape[0]
    assert names[4:7] == ("a(t-1)", "a(t-2)", "x(t-1)") and names[-1] == "theta_dot(t-1)"
