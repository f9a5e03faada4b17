"""The numpy-batched vector env: same episodes as the single env, NEXT_STEP autoreset."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cartpole_lab  # noqa: F401
from cartpole_lab.envs import ENV_IDS

from .test_envs_semantics import ALL_EFFECTS


def _make_vec(env_id, n, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def test_make_vec_uses_the_batched_env_with_the_registered_horizon():
    for env_id in ENV_IDS.values():
        envs = _make_vec(env_id, 3)
        assert type(envs).__module__.startswith("cartpole_lab.envs")
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert envs.max_episode_steps == gym.spec(env_id).max_episode_steps
        assert envs.single_action_space == gym.make(env_id).action_space
        assert envs.single_observation_space == gym.make(env_id).observation_space


@pytest.mark.slow
def test_balance_vector_equals_gymnasium_sync_cartpole_v1_with_autoresets():
    n = 6
    ours = _make_vec("cartpole_lab/Balance-v0", n)
    theirs = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync")
    o1, _ = ours.reset(seed=3)
    o2, _ = theirs.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(700):
        a = (o1[:, 2] + 0.3 * o1[:, 3] > 0).astype(np.int64)
        a[rng.random(n) < 0.45] ^= 1
        r1, r2 = ours.step(a), theirs.step(a)
        for k in range(4):
            np.testing.assert_array_equal(r1[k], r2[k])
        o1 = r1[0]
        ends += int((r1[2] | r1[3]).sum())
    assert ends > n  # autoresets happened


def _policy(space, n):
    if isinstance(space, gym.spaces.Discrete):
        return lambda obs, t: (np.arange(n) + t // 7 + (obs[:, 0] > 0)) % space.n
    return lambda obs, t: (10.0 * np.sin(np.arange(n) + 0.1 * t + obs[:, 0]))[:, None].astype(np.float32)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
@pytest.mark.parametrize("effects", [False, True])
def test_vector_env_equals_single_envs_bit_for_bit(env_id, effects):
    kwargs = ALL_EFFECTS if effects else {}
    n, steps = 5, 400
    envs = _make_vec(env_id, n, **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs, info = envs.reset(seed=7)
    for i, env in enumerate(singles):
        o, inf = env.reset(seed=7 + i)
        assert obs[i].tobytes() == o.tobytes()
        if effects:
            assert info["params"]["pole_mass"][i] == inf["params"]["pole_mass"]
    policy = _policy(singles[0].action_space, n)
    done = np.zeros(n, dtype=bool)
    episodes = 0
    for t in range(steps):
        actions = policy(obs, t)
        obs, reward, term, trunc, info = envs.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: this step reset sub-env i
                o, _ = env.reset()
                assert obs[i].tobytes() == o.tobytes()
                assert reward[i] == 0.0 and not term[i] and not trunc[i] and info["force"][i] == 0.0
                continue
            o, r, te, tr, inf = env.step(actions[i])
            assert obs[i].tobytes() == o.tobytes(), (t, i)
            assert (reward[i], term[i], trunc[i]) == (r, te, tr)
            assert info["force"][i] == inf["force"]
            np.testing.assert_array_equal(info["state"][i], env.state)
            if effects:
                assert info["push_cart"][i] == (inf["push"]["cart"] if "push" in inf else 0.0)
                assert info["commanded_force"][i] == inf["commanded_force"]
        done = term | trunc
        episodes += int(done.sum())
    assert episodes > 0


def test_vector_seed_list_and_unseeded_reset():
    envs = _make_vec("cartpole_lab/Balance-v0", 3)
    a, _ = envs.reset(seed=[5, 6, 7])
    b, _ = envs.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    c, _ = envs.reset()
    assert not np.array_equal(b, c)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2])


def test_vector_rejects_bad_actions():
    envs = _make_vec("cartpole_lab/SwingUp-v0", 2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.array([0, 3]))
    with pytest.raises(ValueError, match="actions"):
        envs.step(np.array([0.0, 1.0]))
    cont = _make_vec("cartpole_lab/SwingUpContinuous-v0", 2)
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        cont.step(np.zeros((2, 2), dtype=np.float32))
    _, _, _, _, info = cont.step(np.array([[50.0], [-1.0]], dtype=np.float32))
    np.testing.assert_array_equal(info["force"], [10.0, -1.0])


def test_vector_truncates_at_its_horizon():
    envs = _make_vec("cartpole_lab/Balance-v0", 2, max_episode_steps=5)
    obs, _ = envs.reset(seed=0)
    for t in range(1, 7):
        obs, reward, term, trunc, _ = envs.step((obs[:, 2] > 0).astype(np.int64))
        assert not term.any()
        assert trunc.all() == (t == 5)
        if t == 6:
            assert (reward == 0.0).all()  # the autoreset step


def test_vector_rgb_array_render():
    envs = _make_vec("cartpole_lab/Balance-v0", 2, render_mode="rgb_array")
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and frames[0].shape == (400, 600, 3)
    envs.close()


def test_vector_trig_observation_and_reset_bounds_match_single_envs():
    kwargs = {"observation": "trig", "sensor_noise": 0.05, "random_pushes": {"rate": 3.0, "magnitude": 0.5}}
    n = 3
    envs = _make_vec("cartpole_lab/SwingUp-v0", n, **kwargs)
    singles = [gym.make("cartpole_lab/SwingUp-v0", **kwargs).unwrapped for _ in range(n)]
    bounds = {"low": -0.3, "high": 0.3}
    obs, _ = envs.reset(seed=11, options=bounds)
    assert obs.shape == (n, 5)
    for i, env in enumerate(singles):
        assert obs[i].tobytes() == env.reset(seed=11 + i, options=bounds)[0].tobytes()
    for t in range(150):
        actions = np.full(n, t % 3)
        obs, _, _, _, info = envs.step(actions)
        for i, env in enumerate(singles):
            o, _, _, _, inf = env.step(int(actions[i]))
            assert obs[i].tobytes() == o.tobytes()
            assert info["push_cart"][i] == (inf["push"]["cart"] if "push" in inf else 0.0)


def test_vector_info_without_effects_is_force_and_state_only():
    envs = _make_vec("cartpole_lab/Balance-v0", 4)
    _, info = envs.reset(seed=0)
    assert set(info) == {"state"}
    _, _, _, _, info = envs.step(np.array([0, 1, 0, 1]))
    assert set(info) == {"force", "state"}
    np.testing.assert_array_equal(info["force"], [-10.0, 10.0, -10.0, 10.0])
