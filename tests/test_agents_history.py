"""Agents on the action-history observation: trained, saved with it, loaded and evaluated without flags."""

import json

import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents import DDQNConfig, read_metadata, save_model, train_ddqn, train_hill_climbing
from cartpole_lab.agents.config import HillClimbingConfig
from cartpole_lab.agents.prefill import collect_teacher_episodes
from cartpole_lab.agents.teachers import make_teacher
from cartpole_lab.cli import main
from cartpole_lab.envs.history import HistoryPolicy

PLANT = {"actuator_latency": 3, "sensor_noise": 0.01}


def test_ddqn_on_the_history_observation_saves_and_restores_it(tmp_path):
    kwargs = {**PLANT, "history_actions": 3}
    result = train_ddqn(DDQNConfig(episodes=3, evaluation={"episodes": 2}), seed=0, env_kwargs=kwargs)
    assert result.policy.sizes[0] == 4 + 3
    path = save_model(result, tmp_path / "m")
    meta = read_metadata(path)
    expected = {"history_actions": 3, "history_observations": 0, "action_values": [-1.0, 1.0]}
    assert meta["observation"] == expected
    loaded = load_policy(str(path))
    assert isinstance(loaded, HistoryPolicy) and loaded.k == 3
    plain = evaluate(loaded, "balance", episodes=10, seed=2, **PLANT)
    direct = evaluate(result.policy, "balance", episodes=10, seed=2, **kwargs)
    np.testing.assert_array_equal(plain.returns, direct.returns)


def test_models_without_history_record_none_and_load_bare(tmp_path):
    result = train_hill_climbing(HillClimbingConfig(episodes=3, eval_every=0, final_eval=False), seed=0)
    path = save_model(result, tmp_path / "hc")
    assert read_metadata(path)["observation"] is None
    assert not isinstance(load_policy(str(path)), HistoryPolicy)
    cfg = HillClimbingConfig(episodes=3, eval_every=0, final_eval=False)
    linear = train_hill_climbing(cfg, seed=0, env_kwargs={"history_actions": 2})
    loaded = load_policy(str(save_model(linear, tmp_path / "hc2")))
    assert isinstance(loaded, HistoryPolicy) and loaded.base_dim == 4


@pytest.mark.slow
def test_cli_train_with_effects_then_eval_without_the_history_flag(tmp_path, capsys):
    out = tmp_path / "latency4"
    code = main(
        [
            "train",
            "ddqn",
            "--episodes",
            "3",
            "--eval-episodes",
            "2",
            "--env",
            "balance",
            "--actuator-latency",
            "4",
            "--sensor-noise",
            "0.02",
            "--history-actions",
            "4",
            "--prefill",
            "lqr",
            "--prefill-episodes",
            "2",
            "--out",
            str(out),
            "--json",
            "--no-progress",
        ]
    )
    assert code == 0
    capsys.readouterr()
    meta = read_metadata(out)
    assert meta["env_id"] == "cartpole_lab/Balance-v0"
    assert meta["env_kwargs"] == {"actuator_latency": 4, "sensor_noise": 0.02, "history_actions": 4}
    plant = ["--env", "balance", "--actuator-latency", "4", "--sensor-noise", "0.02"]
    plant += ["--episodes", "5", "--json"]
    assert main(["eval", str(out), *plant]) == 0
    without = json.loads(capsys.readouterr().out)
    assert main(["eval", str(out), *plant, "--history-actions", "4"]) == 0
    with_flag = json.loads(capsys.readouterr().out)
    assert without["mean_return"] == with_flag["mean_return"]
    assert main(["eval", str(out), *plant, "--history-actions", "2"]) == 2
    assert "history_actions=4" in capsys.readouterr().err


def test_cli_train_refuses_effects_on_gymnasiums_cartpole(capsys):
    assert main(["train", "ddqn", "--env", "CartPole-v1", "--actuator-latency", "2", "--episodes", "1"]) == 2
    assert "cartpole_lab environment" in capsys.readouterr().err


def test_teacher_lqr_delay_is_designed_on_the_training_env_and_fitted_to_its_actions():
    delayed = {"actuator_latency": 3, "history_actions": 2}
    teacher = make_teacher("lqr-delay", seed=0, env_id="cartpole_lab/Balance-v0", env_kwargs=delayed)
    assert teacher.policy.controller.latency == 3 and teacher.env_steps == 0
    given = make_teacher(
        "lqr-delay", seed=0, env_id="cartpole_lab/Balance-v0", env_kwargs=delayed, options={"latency": 1}
    )
    assert given.policy.controller.latency == 1
    # prefill fits the adapter to the env: 6 observation entries (state first), swing-up's 3 actions
    episodes = collect_teacher_episodes(teacher.policy, "cartpole_lab/Balance-v0", 3, 0, delayed)
    assert episodes.obs.shape[1] == 6 and episodes.returns.min() == 500
    swing = make_teacher("lqr", seed=0, env_id="cartpole_lab/SwingUp-v0")
    actions = collect_teacher_episodes(swing.policy, "cartpole_lab/SwingUp-v0", 2, 0).actions
    assert set(np.unique(actions)) <= {0, 1, 2} and 2 in actions
