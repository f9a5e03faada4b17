"""Effects as declared options: validation, and each effect visible when it acts."""

import math

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401
from cartpole_lab.envs import Effects
from cartpole_lab.model import CartPoleParams


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"sensor_noise": -0.1}, "sensor_noise.x"),
        ({"sensor_noise": [0, 0, -1, 0]}, "sensor_noise.theta"),
        ({"sensor_noise": [0, 0]}, "sensor_noise"),
        ({"force_noise": -1.0}, "force_noise"),
        ({"randomize": {"pole_mass": (0.3, 0.1)}}, "randomize.pole_mass"),
        ({"randomize": {"pole_mass": (-0.1, 0.1)}}, "randomize.pole_mass"),
        ({"randomize": {"colour": (0, 1)}}, "randomize.colour"),
        ({"randomize": {"integrator": (0, 1)}}, "randomize.integrator"),
        ({"observation_delay": -1}, "observation_delay"),
        ({"actuator_latency": 1.5}, "actuator_latency"),
        ({"force_limit": 0.0}, "force_limit"),
        ({"pushes": [{"step": 3, "magnitude": 1.0, "target": "wheel"}]}, r"pushes\[0\]\.target"),
        ({"pushes": [{"step": -3, "magnitude": 1.0}]}, r"pushes\[0\]\.step"),
        ({"pushes": [{"when": 3, "magnitude": 1.0}]}, r"pushes\[0\]\.when: unknown key"),
        ({"random_pushes": {"rate": -1.0, "magnitude": 1.0}}, "random_pushes.rate"),
        ({"random_pushes": {"rate": 1.0, "magnitude": 1.0, "every": 2}}, r"random_pushes\.every: unknown"),
        ({"wind": 3.0}, "unknown option.*wind"),
        ({"pole_mass": -1.0}, "pole_mass"),
        ({"effects": {"noise": 1.0}}, r"effects\.noise: unknown key"),
        ({"params": {"mass": 1.0}}, r"params\.mass: unknown key"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
    ],
)
@pytest.mark.parametrize("vector", [False, True])
def test_invalid_options_raise_value_error_naming_them(options, named, vector):
    with pytest.raises(ValueError, match=named):
        if vector:
            gym.make_vec("cartpole_lab/Balance-v0", 2, vectorization_mode="vector_entry_point", **options)
        else:
            gym.make("cartpole_lab/Balance-v0", **options)


def test_options_are_data():
    eff = Effects.from_dict({"sensor_noise": 0.1, "pushes": [{"step": 4, "magnitude": 1.0}]})
    assert eff.sensor_noise == (0.1, 0.1, 0.1, 0.1)
    assert Effects.from_dict(eff.to_dict()) == eff
    assert not Effects().active and eff.active
    params = CartPoleParams(pole_mass=0.2)
    env = gym.make("cartpole_lab/Balance-v0", effects=eff, force_noise=0.2, params=params)
    assert env.unwrapped.effects.force_noise == 0.2 and env.unwrapped.effects.sensor_noise[0] == 0.1
    assert env.unwrapped.params.pole_mass == 0.2


def _env(**kwargs):
    env = gym.make("cartpole_lab/Balance-v0", **kwargs).unwrapped
    obs, info = env.reset(seed=0)
    return env, obs, info


def test_no_effect_no_extra_info():
    env, _, info = _env()
    assert info == {}
    assert set(env.step(1)[4]) == {"force"}


def test_domain_randomization_drawn_at_reset_and_reported():
    ranges = {"pole_mass": (0.05, 0.5), "pole_half_length": (0.3, 0.7)}
    env = gym.make("cartpole_lab/Balance-v0", randomize=ranges).unwrapped
    drawn = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        for name, (lo, hi) in ranges.items():
            assert lo <= info["params"][name] <= hi
            assert getattr(env.params, name) == info["params"][name]
        drawn.append(info["params"]["pole_mass"])
        assert env.step(0)[4]["params"] == info["params"]
    assert len(set(drawn)) == 5
    _, info = env.reset(seed=0)
    assert info["params"]["pole_mass"] == drawn[0]  # from the env's seeded generator


def test_randomized_dynamics_differ_from_nominal():
    a, _, _ = _env()
    b, _, _ = _env(randomize={"pole_mass": (0.5, 0.5)})
    sa, sb = a.step(1)[0], b.step(1)[0]
    assert not np.array_equal(sa, sb)


def test_sensor_noise_acts_on_the_observation_only():
    env, obs, info = _env(sensor_noise=[0.1, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(obs[0], info["state"][0] + info["sensor_noise"][0], rtol=1e-6)
    assert obs[1] == np.float32(info["state"][1])
    noises = []
    for _ in range(200):
        obs, _, term, _, info = env.step(int(obs[2] > 0))
        noises.append(info["sensor_noise"][0])
        if term:
            env.reset()
    assert 0.08 < np.std(noises) < 0.12


def test_observation_delay():
    env, obs0, info = _env(observation_delay=2)
    states = [info["state"]]
    observations = []
    for _ in range(6):
        obs, _, _, _, info = env.step(1)
        states.append(info["state"])
        observations.append(obs)
    np.testing.assert_array_equal(observations[0], obs0)
    np.testing.assert_array_equal(observations[1], obs0)
    for k in range(2, 6):
        np.testing.assert_array_equal(observations[k], np.asarray(states[k - 1], dtype=np.float32))


def test_actuator_latency():
    env, _, _ = _env(actuator_latency=2)
    infos = [env.step(a)[4] for a in (1, 0, 0, 1, 1)]
    assert [i["commanded_force"] for i in infos] == [10.0, -10.0, -10.0, 10.0, 10.0]
    assert [i["force"] for i in infos] == [0.0, 0.0, 10.0, -10.0, -10.0]


def test_force_noise_and_saturation():
    env, _, _ = _env(force_noise=2.0, force_limit=9.0)
    forces = []
    for _ in range(100):
        _, _, term, _, info = env.step(1)
        assert info["force"] == min(9.0, 10.0 + info["force_noise"])
        assert info["saturated"] == (10.0 + info["force_noise"] > 9.0)
        forces.append(info["force"])
        if term:
            env.reset()
    assert max(forces) == 9.0 and min(forces) < 9.0


def test_scheduled_pushes_act_at_their_step():
    env, _, _ = _env(pushes=[{"step": 2, "magnitude": 0.2}, {"step": 4, "magnitude": -1.0, "target": "pole"}])
    ref, _, _ = _env()
    for k in range(6):
        _, _, _, _, info = env.step(1)
        ref.step(1)
        if k == 2:
            assert info["push"] == {"cart": 0.2, "pole": 0.0}
        elif k == 4:
            assert info["push"] == {"cart": 0.0, "pole": -1.0}
        else:
            assert "push" not in info
    assert not np.array_equal(env.state, ref.state)


def test_cart_push_is_an_impulse_through_the_model():
    from cartpole_lab.model import step

    env, _, info = _env(pushes=[{"step": 0, "magnitude": 0.1}])
    s0 = info["state"]
    env.step(1)
    np.testing.assert_array_equal(env.state, step(s0, 10.0 + 0.1 / 0.02, env.params))


def test_random_pushes_rate():
    env, _, _ = _env(random_pushes={"rate": 5.0, "magnitude": 0.05})
    pushes = []
    for _ in range(2000):
        _, _, term, trunc, info = env.step(env.np_random.integers(2))
        if "push" in info:
            pushes.append(info["push"]["cart"])
        if term or trunc:
            env.reset()
    expected = 2000 * -math.expm1(-5.0 * 0.02)
    assert abs(len(pushes) - expected) < 4 * math.sqrt(expected)
    assert set(np.abs(pushes)) == {0.05} and min(pushes) < 0 < max(pushes)
