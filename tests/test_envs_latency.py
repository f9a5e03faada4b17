"""Randomized actuator latency: drawn per reset, per sub-env, the same in the single and vector envs."""

import gymnasium as gym
import numpy as np
import pytest

import cartpole_lab  # noqa: F401
from cartpole_lab.cli import main
from cartpole_lab.controllers.delay import delay_design_options
from cartpole_lab.envs import Effects


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ((3, 1), "low 3 is greater"),
        ((-1, 2), "randomize_latency.low"),
        ((0, 1.5), "randomize_latency.high"),
        (4, "pair"),
        ((1, 2, 3), "pair"),
    ],
)
def test_bad_ranges_raise(value, match):
    with pytest.raises(ValueError, match=match):
        Effects(randomize_latency=value)


def test_exclusive_with_a_fixed_latency():
    with pytest.raises(ValueError, match="give one of them"):
        Effects(actuator_latency=2, randomize_latency=(1, 3))
    assert Effects.from_dict(Effects(randomize_latency=[1, 3]).to_dict()).randomize_latency == (1, 3)


def test_each_reset_draws_a_latency_that_the_actuator_then_has():
    env = gym.make("cartpole_lab/Balance-v0", randomize_latency=(0, 4)).unwrapped
    plain = gym.make("cartpole_lab/Balance-v0").unwrapped
    seen = set()
    rng = np.random.default_rng(0)
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        assert obs.tobytes() == plain.reset(seed=seed)[0].tobytes()  # the start is drawn first
        latency = info["actuator_latency"]
        seen.add(latency)
        commanded = []
        for _ in range(12):
            _, _, term, _, inf = env.step(int(rng.integers(2)))
            commanded.append(inf["commanded_force"])
            k = len(commanded)
            expected = commanded[k - 1 - latency] if k > latency else 0.0
            assert inf["force"] == expected
            if term:
                break
    assert seen == {0, 1, 2, 3, 4}


def test_vector_equals_single_envs_across_autoresets():
    kwargs = {
        "randomize_latency": (0, 5),
        "randomize": {"pole_mass": (0.05, 0.2)},
        "history_actions": 5,
        "sensor_noise": 0.01,
    }
    n = 4
    env_id = "cartpole_lab/Balance-v0"
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs, info = envs.reset(seed=3)
    latencies = [env.reset(seed=3 + i)[1]["actuator_latency"] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(info["actuator_latency"], latencies)
    rng = np.random.default_rng(1)
    done = np.zeros(n, dtype=bool)
    resets = 0
    for t in range(300):
        actions = rng.integers(0, 2, n)
        obs, reward, term, trunc, info = envs.step(actions)
        for i, env in enumerate(singles):
            if done[i]:
                o, _ = env.reset()
                resets += 1
            else:
                o, r, te, tr, inf = env.step(int(actions[i]))
                assert (reward[i], term[i], trunc[i], info["force"][i]) == (r, te, tr, inf["force"])
            assert obs[i].tobytes() == o.tobytes(), (t, i)
        done = term | trunc
    assert resets >= 4


def test_lqr_delay_refuses_a_randomized_latency_and_the_cli_flag(capsys):
    with pytest.raises(ValueError, match="one latency"):
        delay_design_options(Effects(randomize_latency=(1, 3)))
    assert main(["eval", "lqr", "--env", "balance", "--episodes", "3", "--randomize-latency", "0:3"]) == 0
    capsys.readouterr()
    assert main(["eval", "lqr", "--env", "balance", "--randomize-latency", "3:x"]) == 2
    assert "--randomize-latency" in capsys.readouterr().err
    assert main(["eval", "lqr-delay", "--env", "balance", "--randomize-latency", "0:3"]) == 2


def test_the_simulated_plant_refuses_a_randomized_latency():
    from cartpole_lab.rig import SimulatedPlant

    with pytest.raises(ValueError, match="randomize_latency"):
        SimulatedPlant(effects={"randomize_latency": (1, 3)})
