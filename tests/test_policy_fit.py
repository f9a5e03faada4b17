"""A policy never acts on an environment it does not fit: controllers adapt, models are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.cli import main
from cartpole_lab.controllers.base import STATE_OBSERVATION, TRIG_OBSERVATION
from cartpole_lab.policies import (
    PolicyLoadError,
    PolicyMismatchError,
    env_interface,
    fit_policy,
    policy_for_env,
)
from cartpole_lab.policies_builtin import RandomPolicy
from cartpole_lab.study import StudySpecError, load_study
from cartpole_lab.study.preflight import preflight
from tests.study_helpers import write_study

ROOT = Path(__file__).resolve().parent.parent
DDQN = ROOT / "models" / "ddqn-seed0"
HC = ROOT / "models" / "hc-seed0"
HISTORY = ROOT / "models" / "beat-the-teacher-latency4"  # trained with history_actions=6


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "env_id"),
    [
        ("energy-lqr", "cartpole_lab/SwingUpContinuous-v0"),
        ("lqr", "cartpole_lab/BalanceContinuous-v0"),
        ("energy-lqr", "cartpole_lab/SwingUp-v0"),
    ],
)
def test_a_controller_adapts_to_the_env_it_is_given(name: str, env_id: str) -> None:
    given = evaluate(load_policy(name), env_id, episodes=3, seed=0)  # the default discrete adapter
    env = gym.make(env_id)
    right = policy_for_env(name, env)
    env.close()
    expected = evaluate(right, env_id, episodes=3, seed=0)
    assert np.array_equal(given.returns, expected.returns)
    threshold = 400 if "Balance" in env_id else 800
    assert given.returns.mean() > threshold  # it really controls (not 0 N / 1 N)


@pytest.mark.parametrize("model", [DDQN, HC, HISTORY])
@pytest.mark.parametrize(
    ("env_id", "words"),
    [
        ("cartpole_lab/SwingUp-v0", "3 actions {-10 N, 0 N, +10 N}"),
        ("cartpole_lab/BalanceContinuous-v0", "a continuous force in [-10, 10] N"),
    ],
)
def test_a_trained_model_is_refused_naming_both_sides(model: Path, env_id: str, words: str) -> None:
    with pytest.raises(PolicyMismatchError) as info:
        evaluate(load_policy(model), env_id, episodes=2)
    message = str(info.value)
    assert str(model) in message and "2 actions {-10 N, +10 N}" in message
    assert env_id in message and words in message
    assert "[x, x_dot, theta, theta_dot]" in message


def test_a_controller_refuses_a_trig_observation() -> None:
    with pytest.raises(PolicyMismatchError, match=r"cos theta"):
        evaluate(load_policy("lqr"), "cartpole_lab/SwingUp-v0", episodes=2, observation="trig")


def test_interfaces_of_envs() -> None:
    trig = gym.make("cartpole_lab/SwingUp-v0", observation="trig")
    assert env_interface(trig).observation == TRIG_OBSERVATION
    cartpole = gym.make("CartPole-v1")
    assert env_interface(cartpole).forces == (-10.0, 10.0)
    assert env_interface(cartpole).observation == STATE_OBSERVATION
    for env in (trig, cartpole):
        env.close()


def test_in_memory_policies_are_checked_by_shape() -> None:
    rng = np.random.default_rng(0)
    net = QNetworkPolicy([rng.normal(size=(5, 8)), np.zeros(8), rng.normal(size=(8, 2)), np.zeros(2)])
    env = gym.make("cartpole_lab/Balance-v0")
    with pytest.raises(PolicyMismatchError, match=r"cos theta"):
        fit_policy(net, env)
    with pytest.raises(PolicyMismatchError, match="3 actions"):
        evaluate(RandomPolicy(2), "cartpole_lab/SwingUp-v0", episodes=1)
    assert evaluate(RandomPolicy(3), "cartpole_lab/SwingUp-v0", episodes=1).episodes == 1
    env.close()


def test_asking_a_model_for_a_continuous_action_is_refused() -> None:
    with pytest.raises(PolicyMismatchError, match="asked for a continuous force"):
        load_policy(DDQN, action="continuous")


def test_cli_eval_of_a_model_on_the_wrong_env_is_one_line(capsys) -> None:
    assert main(["eval", str(DDQN), "--env", "swingup", "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "was trained on 2 actions" in err


def _copy_model(tmp_path: Path, source: Path = HC) -> Path:
    out = tmp_path / source.name
    shutil.copytree(source, out)
    return out


def _rewrite(model: Path, file: str, data: bytes) -> None:
    import hashlib

    (model / file).write_bytes(data)
    meta = json.loads((model / "metadata.json").read_text())
    meta["sha256"] = hashlib.sha256(data).hexdigest()
    (model / "metadata.json").write_text(json.dumps(meta))


def test_non_finite_weights_are_refused(tmp_path: Path) -> None:
    model = _copy_model(tmp_path)
    w = json.loads((model / "weights.json").read_text())["W"]
    w[0][0] = float("nan")
    _rewrite(model, "weights.json", json.dumps({"W": w}).encode())
    with pytest.raises(PolicyLoadError, match="NaN or infinite"):
        load_policy(model)


def test_a_ddqn_with_infinite_weights_is_refused(tmp_path: Path) -> None:
    from safetensors.numpy import load_file, save

    model = _copy_model(tmp_path, DDQN)
    tensors = load_file(str(model / "model.safetensors"))
    tensors["W0"][0, 0] = np.inf
    _rewrite(model, "model.safetensors", save(tensors))
    with pytest.raises(PolicyLoadError, match="NaN or infinite"):
        load_policy(model)


@pytest.mark.parametrize("architecture", ["bad", [1, 2], {"shape": "4x2"}, {"shape": [4.5, 2]}])
def test_a_malformed_architecture_is_a_load_error(tmp_path: Path, architecture: object) -> None:
    model = _copy_model(tmp_path)
    meta = json.loads((model / "metadata.json").read_text())
    meta["architecture"] = architecture
    (model / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyLoadError, match="architecture"):
        load_policy(model)


STUDY = """
name = "fit"
seeds = 1
[evaluation]
final_episodes = 100
[[methods]]
name = "ctl"
kind = "controller"
policy = "lqr"
action = "{action}"
[[variants]]
name = "v"
env = "{env}"
"""


def test_the_preflight_refuses_a_declared_action_that_does_not_fit(tmp_path: Path) -> None:
    study = write_study(tmp_path, STUDY.format(action="discrete", env="cartpole_lab/BalanceContinuous-v0"))
    with pytest.raises(StudySpecError) as info:
        preflight(load_study(study, allow_import=True))
    assert "methods[0]" in str(info.value) and "continuous force" in str(info.value)
    ok = write_study(tmp_path, STUDY.format(action="auto", env="cartpole_lab/BalanceContinuous-v0"), "ok")
    preflight(load_study(ok, allow_import=True))


def test_the_preflight_refuses_a_condition_an_agent_cannot_act_on(tmp_path: Path) -> None:
    text = """
name = "cond"
seeds = 1
[training]
episodes = 2
[evaluation]
final_episodes = 100
[[evaluation.conditions]]
name = "swing"
env = "cartpole_lab/SwingUp-v0"
[[methods]]
name = "search"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
[[variants]]
name = "v"
env = "cartpole_lab/Balance-v0"
"""
    with pytest.raises(StudySpecError) as info:
        preflight(load_study(write_study(tmp_path, text), allow_import=True))
    assert "evaluation.conditions[0]" in str(info.value) and "3 actions" in str(info.value)


@pytest.mark.parametrize(
    ("options", "fits"),
    [
        ({}, True),  # it builds the history itself from its own actions
        ({"history_actions": 6, "actuator_latency": 4}, True),  # the env's history, as trained
        ({"history_actions": 3}, False),  # another history length
        ({"history_observations": 2}, False),
    ],
)
def test_a_history_model_fits_the_plain_and_its_own_history_observation_only(options, fits) -> None:
    env = gym.make("cartpole_lab/Balance-v0", **options)
    try:
        if fits:
            assert policy_for_env(str(HISTORY), env) is not None
        else:
            with pytest.raises(PolicyMismatchError) as info:
                policy_for_env(str(HISTORY), env)
            message = str(info.value)
            assert (
                str(HISTORY) in message and "a(t-6)" in message and "cartpole_lab/Balance-v0 has" in message
            )
    finally:
        env.close()


@pytest.mark.slow
def test_cli_eval_of_a_history_model_on_the_wrong_task_is_refused(capsys) -> None:
    for env in ("balance-continuous", "swingup"):
        assert main(["eval", str(HISTORY), "--env", env, "--episodes", "2"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "2 actions {-10 N, +10 N}" in err


@pytest.mark.slow
def test_a_loaded_sb3_model_declares_its_training_env(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from cartpole_lab.agents import peers

    result = peers.train_sb3("A2C", seed=0, budget_steps=64, eval_every_steps=64, eval_episodes=1)
    path = peers.save_sb3_model(result, tmp_path / "model")
    policy = load_policy(path)
    assert env_interface(gym.make("CartPole-v1")).mismatch(policy.interface) is None
    for env_id, words in (
        ("cartpole_lab/BalanceContinuous-v0", "a continuous force"),
        ("cartpole_lab/SwingUp-v0", "3 actions"),
    ):
        with pytest.raises(PolicyMismatchError, match="was trained on 2 actions") as info:
            evaluate(policy, env_id, episodes=1)
        assert str(path) in str(info.value) and words in str(info.value)


@pytest.mark.slow
def test_a_continuous_sb3_actor_is_refused_on_a_discrete_task(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from cartpole_lab.agents import peers

    result = peers.train_sb3(
        "A2C",
        seed=0,
        env_id="cartpole_lab/BalanceContinuous-v0",
        budget_steps=64,
        eval_every_steps=64,
        eval_episodes=1,
    )
    path = peers.save_sb3_model(result, tmp_path / "actor")
    policy = load_policy(path)
    assert policy.interface is not None and policy.interface.action == "continuous"
    evaluate(policy, "cartpole_lab/BalanceContinuous-v0", episodes=1)  # its own task: fits
    for env_id in ("CartPole-v1", "cartpole_lab/SwingUp-v0"):
        with pytest.raises(PolicyMismatchError, match="was trained on") as info:
            evaluate(policy, env_id, episodes=1)
        assert str(path) in str(info.value) and "continuous" in str(info.value)
