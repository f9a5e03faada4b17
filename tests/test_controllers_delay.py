"""lqr-delay: LQR on the delay-augmented model, against nominal LQR on delayed plants."""

from collections import deque

import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.cli import main
from cartpole_lab.controllers import DelayLQRController, LQRController
from cartpole_lab.controllers.delay import augmented_model, delay_design_options
from cartpole_lab.envs import Effects


def test_augmented_model_is_the_delayed_plant():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 4)) * 0.3, rng.normal(size=(4, 1))
    d = 3
    aa, ba = augmented_model(a, b, d)
    assert aa.shape == (7, 7) and ba.shape == (7, 1)
    s = rng.normal(size=4)
    queue = deque([0.0] * d)
    z = np.concatenate((s, np.zeros(d)))
    for _ in range(10):
        c = float(rng.normal())
        queue.append(c)
        s = a @ s + b[:, 0] * queue.popleft()
        z = aa @ z + ba[:, 0] * c
        np.testing.assert_allclose(z[:4], s, atol=1e-12)
        np.testing.assert_allclose(z[4:], list(queue), atol=1e-12)


def test_zero_latency_is_lqr():
    delayed, lqr = DelayLQRController(latency=0), LQRController()
    np.testing.assert_allclose(delayed.K, lqr.K, rtol=1e-9)
    obs = np.random.default_rng(1).normal(size=(50, 4)) * 0.05
    np.testing.assert_allclose(delayed.force_batch(obs), lqr.force_batch(obs))


def test_gain_shape_and_stable_augmented_loop():
    c = DelayLQRController(latency=5)
    assert c.K.shape == (1, 9)
    assert np.all(np.abs(c.poles) < 1)


@pytest.mark.parametrize("bad", [{"latency": -1}, {"latency": 1.5}, {"r": 0}, {"force_limit": 0}])
def test_bad_options_raise(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        DelayLQRController(**bad)


def test_buffer_records_the_forces_actually_sent():
    policy = load_policy("lqr-delay", latency=3)  # discrete adapter: +-10 N
    policy.reset(2)
    obs = np.array([[0.0, 0.0, 0.01, 0.0], [0.0, 0.0, -0.01, 0.0]])
    sent = []
    for _ in range(4):
        a = policy.act_batch(obs)
        sent.append(np.where(a == 1, 10.0, -10.0))
    np.testing.assert_array_equal(policy.controller.pending, np.stack(sent[-3:], axis=1))
    policy.reset(2)
    np.testing.assert_array_equal(policy.controller.pending, 0.0)
    limited = DelayLQRController(latency=2, force_limit=4.0).discrete()
    limited.act_batch(obs)
    assert np.abs(limited.controller.pending).max() == 4.0


def test_design_options_from_the_effects():
    assert delay_design_options(None) == {"latency": 0}
    eff = Effects(actuator_latency=4, observation_delay=1, force_limit=5.0)
    assert delay_design_options(eff) == {"latency": 5, "force_limit": 5.0}
    assert delay_design_options({"actuator_latency": 2, "params": {"pole_mass": 0.2}}) == {"latency": 2}


@pytest.mark.parametrize("latency", [4, 5])
def test_keeps_500_where_nominal_lqr_falls(latency):
    """Measured on 30 seeded episodes with sensor noise 0.02 (docs/controllers.md has 100)."""
    options = {"actuator_latency": latency, "sensor_noise": 0.02}
    nominal = evaluate(load_policy("lqr"), "balance", episodes=30, seed=7, **options)
    delayed = evaluate(load_policy("lqr-delay", latency=latency), "balance", episodes=30, seed=7, **options)
    assert nominal.returns.mean() < 300
    assert delayed.returns.min() == 500


def test_cli_eval_designs_lqr_delay_on_the_envs_latency(capsys):
    args = [
        "eval",
        "lqr-delay",
        "--env",
        "balance",
        "--episodes",
        "20",
        "--seed",
        "7",
        "--actuator-latency",
        "5",
        "--json",
    ]
    assert main(args) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    assert summary["min_return"] == 500
    assert main(["eval", "lqr", *args[2:]]) == 0
    assert json.loads(capsys.readouterr().out)["mean_return"] < 300


def test_studies_design_lqr_delay_on_each_variants_delay():
    from cartpole_lab.study.methods import make_controller

    env = {
        "id": "cartpole_lab/Balance-v0",
        "params": {},
        "design_params": {},
        "options": {"actuator_latency": 5, "observation_delay": 1},
    }
    config = {"policy": "lqr-delay", "action": "auto", "options": {}, "env": env}
    assert make_controller(config).controller.latency == 6
    assert make_controller({**config, "options": {"latency": 2}}).controller.latency == 2
    assert make_controller({**config, "policy": "lqr"}).controller.K.shape == (1, 4)
