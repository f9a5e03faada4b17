"""The effects pipeline on arrays: each stage per sub-env, resets of some sub-envs mid-batch."""

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401
from cartpole_lab.envs import Effects
from cartpole_lab.envs.effects import ALL, EffectsPipeline, apply_pushes


def _pipeline(n, dt=0.02, **effects):
    return EffectsPipeline(Effects.from_dict(effects), n, dt)


def test_latency_ring_per_sub_env_with_a_reset_in_the_middle_of_the_batch():
    n, latency = 4, 3
    fx = _pipeline(n, actuator_latency=latency)
    fx.reset(ALL, np.zeros((n, 4)))
    queues = [deque([0.0] * latency) for _ in range(n)]  # the reference: one queue per sub-env
    rng = np.random.default_rng(0)
    returned, expected_all = [], []
    for t in range(40):
        if t in (7, 19):  # sub-envs 1 and 3, as an index array
            fx.reset(np.array([1, 3]), np.zeros((2, 4)))
            queues[1], queues[3] = deque([0.0] * latency), deque([0.0] * latency)
        if t == 20:  # sub-env 0, as a mask
            fx.reset(np.arange(n) == 0, np.zeros((1, 4)))
            queues[0] = deque([0.0] * latency)
        commanded = rng.uniform(-10, 10, size=n)
        info = {}
        force = fx.actuate(commanded, info)
        expected = []
        for q, c in zip(queues, commanded, strict=True):
            q.append(c)
            expected.append(q.popleft())
        np.testing.assert_array_equal(force, expected)
        np.testing.assert_array_equal(info["commanded_force"], commanded)
        returned.append(force)
        expected_all.append(expected)
    np.testing.assert_array_equal(returned, expected_all)  # later steps did not overwrite them


def test_observation_delay_ring_with_a_reset_of_some_sub_envs():
    n, delay = 3, 2
    fx = _pipeline(n, observation_delay=delay)
    start = np.arange(n * 4, dtype=float).reshape(n, 4)
    fx.reset(ALL, start)
    history = [start]
    for t in range(1, 9):
        states = start + 100.0 * t
        if t == 5:  # sub-env 2 is reset to a new start: it sees that start for `delay` steps
            fx.reset(np.array([2]), -np.ones((1, 4)))
        seen = fx.observe(states, {})
        history.append(states)
        expected = history[max(t - delay, 0)].copy()
        if 5 <= t < 5 + delay:
            expected[2] = -1.0
        np.testing.assert_array_equal(seen, expected)


def test_scheduled_pushes_table_by_step_index():
    fx = _pipeline(
        3,
        pushes=[
            {"step": 2, "magnitude": 0.5},
            {"step": 2, "magnitude": 0.25},
            {"step": 4, "magnitude": -1.0, "target": "pole"},
        ],
    )
    info = {}
    cart, pole = fx.pushes(np.array([2, 4, 9]), info)
    np.testing.assert_array_equal(cart, [0.75, 0.0, 0.0])
    np.testing.assert_array_equal(pole, [0.0, -1.0, 0.0])
    assert info["push_cart"] is cart and info["push_pole"] is pole
    cart, pole = fx.pushes(np.array([2, 4, 9]), {}, external=(0.1, 0.2))
    np.testing.assert_array_equal(cart, [0.75 + 0.1, 0.1, 0.1])
    np.testing.assert_array_equal(pole, [0.2, -1.0 + 0.2, 0.2])
    assert _pipeline(3).pushes(np.zeros(3, dtype=np.int64), {}) is None


def test_apply_pushes_on_floats_and_arrays():
    assert apply_pushes(1.0, 10.0, 0.2, -0.5, 0.02) == (0.5, 10.0 + 0.2 / 0.02)
    theta_dot, force = apply_pushes(
        np.ones(2), np.full(2, 3.0), np.array([0.0, 0.1]), np.array([0.5, 0.0]), 0.02
    )
    np.testing.assert_array_equal(theta_dot, [1.5, 1.0])
    np.testing.assert_array_equal(force, [3.0, 3.0 + 0.1 / 0.02])


def test_random_push_probability_follows_a_reset_dt_for_the_rows_still_to_come():
    # rate * dt: about 1e-8 (never a push) at dt = 1e-9 s, 1e3 (a push at every step) at dt = 100 s
    n = 4
    fx = _pipeline(n, dt=1e-9, random_pushes={"rate": 10.0, "magnitude": 0.3})
    fx.seed(range(n))
    for t in range(20):
        fx.next_row()
        if t == 5:  # mid-block: sub-envs 1 and 2 reset with a long time step
            fx.reset(np.array([1, 2]), np.zeros((2, 4)), dt=np.array([100.0, 100.0]))
        cart, _ = fx.pushes(np.zeros(n, dtype=np.int64), {})
        pushed = cart != 0.0
        np.testing.assert_array_equal(pushed, [False, t > 5, t > 5, False])
    assert set(np.abs(cart[1:3])) == {0.3}


def test_stages_pass_through_with_no_effect():
    fx = _pipeline(2)
    commanded = np.array([1.0, -2.0])
    info = {}
    fx.next_row()
    assert fx.actuate(commanded, info) is commanded
    states = np.ones((2, 4))
    assert fx.observe(states, info) is states
    assert info == {}


@pytest.mark.parametrize("env_id", ["cartpole_lab/Balance-v0", "cartpole_lab/SwingUpContinuous-v0"])
def test_vector_latency_and_delay_across_an_autoreset_in_the_middle_of_the_batch(env_id):
    """Sub-env 0 falls (and is autoreset) while the others run on: each equals its single env."""
    kwargs = {"actuator_latency": 2, "observation_delay": 3, "sensor_noise": 0.01, "force_noise": 0.3}
    n = 3
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs, _ = envs.reset(seed=21)
    for i, env in enumerate(singles):
        env.reset(seed=21 + i)
    discrete = isinstance(singles[0].action_space, gym.spaces.Discrete)
    done = np.zeros(n, dtype=bool)
    resets_of_0 = 0
    since_reset = None
    for t in range(300):
        # sub-env 0: always full force right (it leaves the track); the others: balance on what they see
        push_right = obs[:, 2] + 0.5 * obs[:, 3] > 0
        push_right[0] = True
        if discrete:
            actions = np.where(push_right, 1 if env_id.endswith("Balance-v0") else 2, 0)
        else:
            actions = np.where(push_right, 10.0, -10.0).astype(np.float32)[:, None]
        obs, reward, term, trunc, info = envs.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, _ = env.reset()
                assert obs[i].tobytes() == o.tobytes()
                continue
            o, r, te, tr, inf = env.step(actions[i] if not discrete else int(actions[i]))
            assert obs[i].tobytes() == o.tobytes(), (t, i)
            assert (reward[i], term[i], trunc[i], info["force"][i]) == (r, te, tr, inf["force"])
        if done[0]:
            resets_of_0 += int(not done[1:].any())  # a reset in the middle of the batch
            since_reset = 0
        elif since_reset is not None:
            since_reset += 1
            if since_reset <= 2:  # latency: 0 N commanded before the reset, plus the force noise
                assert abs(info["force"][0]) < 2.0 < abs(info["commanded_force"][0])
        done = term | trunc
    assert resets_of_0 >= 2
