"""SAC / TD3 (SB3) with teachers: demonstration share, BC schedule, saving, reproducibility, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from cartpole_lab.agents.continuous import Teaching, demonstration_returns, train_continuous
from cartpole_lab.agents.peers import load_sb3, save_sb3_model, train_sb3
from cartpole_lab.agents.prefill import TeacherEpisodes
from cartpole_lab.cli import main
from cartpole_lab.errors import ConfigError, PolicyMismatchError
from cartpole_lab.policies import load_policy
from cartpole_lab.study.sb3_trainer import method_problems

BALANCE = "cartpole_lab/BalanceContinuous-v0"
TINY = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 32, "learning_starts": 20}


def _records(result):
    """Every record without its wall clock (what a seeded rerun must repeat exactly)."""
    out = []
    for record in [*result.episodes, *result.evaluations]:
        row = record.to_dict()
        row.pop("wall_seconds")
        out.append(row)
    return out


# ----- the teaching's keys and schedule (fast) -----


def test_bc_weight_schedules() -> None:
    linear = Teaching(teacher="lqr", prefill_episodes=1, bc_weight=0.4, bc_decay_steps=1000)
    assert [linear.bc_weight_at(t) for t in (0, 500, 1000, 5000)] == pytest.approx([0.4, 0.2, 0.0, 0.0])
    halving = Teaching(
        teacher="lqr", prefill_episodes=1, bc_weight=1.0, bc_schedule="exponential", bc_decay_steps=100
    )
    assert [halving.bc_weight_at(t) for t in (0, 100, 200)] == pytest.approx([1.0, 0.5, 0.25])
    assert Teaching().bc_weight_at(0) == 0.0


def test_the_bc_weight_stays_at_its_floor() -> None:
    floored = Teaching(teacher="lqr", prefill_episodes=1, bc_weight=10.0, bc_decay_steps=100, bc_floor=2.0)
    assert [floored.bc_weight_at(t) for t in (0, 50, 80, 100, 10_000)] == pytest.approx([10, 5, 2, 2, 2])
    halving = Teaching(
        teacher="lqr", prefill_episodes=1, bc_weight=8.0, bc_schedule="exponential", bc_floor=1.0
    )
    assert halving.bc_weight_at(10**6) == 1.0


def test_the_later_teaching_keys_are_recorded_only_where_set() -> None:
    plain = Teaching(teacher="lqr", prefill_episodes=1).to_dict()
    assert not {"bc_floor", "pretrain_steps", "prefill_horizon"} & set(plain)  # old runs' records unchanged
    taught = Teaching(teacher="lqr", prefill_episodes=1, pretrain_steps=5, prefill_horizon=20).to_dict()
    assert (taught["pretrain_steps"], taught["prefill_horizon"]) == (5, 20) and "bc_floor" not in taught


def _episodes(rewards: list[list[float]], terminated: list[bool]) -> TeacherEpisodes:
    flat = np.asarray([r for ep in rewards for r in ep], dtype=np.float32)
    ends = np.cumsum([len(ep) for ep in rewards]) - 1
    term = np.zeros(len(flat), dtype=bool)
    trunc = np.zeros(len(flat), dtype=bool)
    for end, ended in zip(ends, terminated, strict=True):
        term[end], trunc[end] = ended, not ended
    obs = np.zeros((len(flat), 4), dtype=np.float32)
    return TeacherEpisodes(
        obs=obs,
        actions=np.zeros((len(flat), 1), dtype=np.float32),
        rewards=flat,
        next_obs=obs,
        terminated=term,
        truncated=trunc,
        lengths=np.asarray([len(ep) for ep in rewards]),
        returns=np.asarray([sum(ep) for ep in rewards]),
    )


def test_demonstration_returns_end_at_termination_and_go_on_past_the_time_limit() -> None:
    demos = _episodes([[1.0, 1.0, 1.0], [2.0, 4.0]], terminated=[True, False])
    # the first ends (0 after its last step), the second is cut: its last reward goes on for ever
    expected = [1 + 0.5 + 0.25, 1 + 0.5, 1, 2 + 0.5 * 8, 4 / (1 - 0.5)]
    assert demonstration_returns(demos, 0.5) == pytest.approx(expected)
    with pytest.raises(ConfigError, match="gamma"):
        demonstration_returns(demos, 1.0)


@pytest.mark.parametrize(
    ("keys", "names"),
    [
        ({"prefill_episodes": 2}, "prefill_episodes: needs a teacher"),
        ({"teacher": "lqr", "pretrain_steps": 10}, "pretrain_steps: needs prefill_episodes"),
        ({"teacher": "lqr", "prefill_horizon": 10}, "prefill_horizon: needs prefill_episodes"),
        (
            {"teacher": "lqr", "prefill_episodes": 1, "bc_weight": 1.0, "bc_floor": 2.0},
            "bc_floor: expected at most",
        ),
        ({"teacher": "lqr", "bc_weight": 0.4}, "bc_weight: needs prefill_episodes"),
        ({"teacher": "lqr", "demo_buffer": True}, "demo_buffer: needs prefill_episodes"),
        ({"teacher": "lqr", "prefill_episodes": 1, "demo_fraction": 1.5}, "demo_fraction"),
    ],
)
def test_teaching_refuses_incomplete_keys(keys: dict, names: str) -> None:
    with pytest.raises(ValueError, match=names):
        Teaching(**keys)


def test_sac_on_a_discrete_env_is_refused_naming_both_sides() -> None:
    with pytest.raises(
        ConfigError, match=r"SAC is a continuous-action learner; cartpole_lab/Balance-v0 has Discrete"
    ):
        train_sb3("SAC", env_id="cartpole_lab/Balance-v0", budget_steps=10)


def test_dqn_on_a_continuous_env_is_refused_naming_both_sides() -> None:
    with pytest.raises(
        ConfigError, match=r"DQN is a discrete-action learner; .*BalanceContinuous-v0 has Box"
    ):
        train_sb3("DQN", env_id=BALANCE, budget_steps=10)


def test_a_discrete_teacher_is_refused_naming_both_sides() -> None:
    with pytest.raises(PolicyMismatchError, match=r"teacher hill-climbing .*discrete.*continuous"):
        train_continuous("SAC", env_id=BALANCE, teaching={"teacher": "hill-climbing", "prefill_episodes": 1})


@pytest.mark.slow
def test_a_discrete_saved_model_as_teacher_is_refused(tmp_path) -> None:
    discrete = train_sb3(
        "PPO",
        env_id="cartpole_lab/Balance-v0",
        budget_steps=64,
        eval_every_steps=0,
        hyperparams={"n_envs": 1, "n_steps": 64, "batch_size": 64, "n_epochs": 1},
    )
    path = save_sb3_model(discrete, tmp_path / "ppo")
    with pytest.raises(
        PolicyMismatchError, match=r"teacher .*ppo was trained on 2 actions.*continuous force"
    ):
        train_continuous("SAC", env_id=BALANCE, teaching={"teacher": str(path), "prefill_episodes": 1})


def test_the_cli_refuses_a_continuous_learner_on_a_discrete_env(capsys) -> None:
    assert main(["train", "sac", "--env", "balance", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "SAC is a continuous-action learner" in err and "Discrete(2)" in err


def test_the_cli_refuses_ddqn_flags_for_sac_and_bc_for_ddqn(capsys) -> None:
    assert main(["train", "sac", "--lr", "0.001"]) == 2
    assert "--lr: a ddqn hyper-parameter" in capsys.readouterr().err
    assert main(["train", "ddqn", "--bc-weight", "0.4"]) == 2
    assert "--bc-weight: a flag of train sac / td3" in capsys.readouterr().err
    assert main(["train", "ddqn", "--prefill-horizon", "50"]) == 2
    assert "--prefill-horizon: a flag of train sac / td3" in capsys.readouterr().err


def test_study_preflight_names_the_variant_a_learner_cannot_act_on() -> None:
    actions = {"variants[0]": ("cartpole_lab/Balance-v0", "discrete"), "variants[1]": (BALANCE, "continuous")}
    problems = method_problems("SAC", {}, 2000, actions)
    assert problems == [
        "algo: SB3 SAC is a continuous-action learner; variants[0] (cartpole_lab/Balance-v0) "
        "has discrete actions"
    ]
    assert method_problems("PPO", {"teacher": "lqr", "prefill_episodes": 1}, 2000) == [
        "teacher: SB3 PPO cannot be taught here (SAC and TD3 can)"
    ]
    assert any("needs a teacher" in p for p in method_problems("SAC", {"guided_steps": 5}, 2000))


# ----- training (slow) -----


@pytest.mark.slow
def test_the_first_update_draws_the_configured_demonstration_share() -> None:
    teaching = Teaching(teacher="lqr", prefill_episodes=1, demo_buffer=True, demo_fraction=0.25)
    # 500 prefill steps (LQR balances a whole episode), then 22 own steps: one update, after step 21
    result = train_continuous(
        "SAC", env_id=BALANCE, teaching=teaching, hyperparams=TINY, budget_steps=522, eval_every_steps=0
    )
    assert result.model.assist.prefill_steps == 500
    buffer = result.model.replay_buffer
    assert buffer.draws == [(24, 8)]  # round(0.25 * 32) demonstration rows, the rest own
    assert buffer.demos.size() == 500 and buffer.size() == 21  # the demos are apart from the own steps


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["SAC", "TD3"])
def test_pretraining_clones_the_teacher_and_fits_the_critics_before_the_first_own_step(algo: str) -> None:
    # returns of about 2 (gamma 0.5): a target the critics reach in a few hundred steps
    hp = {"policy_kwargs": {"net_arch": [64, 64]}, "batch_size": 64, "learning_starts": 20, "gamma": 0.5}

    def pretrained(steps: int):
        teaching = Teaching(
            teacher="lqr", prefill_episodes=4, prefill_horizon=30, demo_buffer=True, pretrain_steps=steps
        )
        model = train_continuous(
            algo, env_id=BALANCE, teaching=teaching, hyperparams=hp, budget_steps=130, eval_every_steps=0
        ).model
        demos = model.assist.demos
        obs = torch.as_tensor(demos.obs)
        teacher = torch.as_tensor(model.policy.scale_action(demos.actions))
        with torch.no_grad():
            action_error = (model.greedy_actions(obs) - teacher).abs().max().item()
            q = torch.cat(model.critic(obs, teacher), dim=1).numpy()
        value_error = np.abs(q - demonstration_returns(demos, 0.5)[:, None]).max()
        return model, action_error, value_error

    model, action_error, value_error = pretrained(1000)
    demos = model.assist.demos
    assert list(demos.lengths) == [30] * 4 and demos.truncated[29] and not demos.terminated.any()
    assert model.num_timesteps == 10 and model.assist.teacher_steps() == 120  # no own update yet
    assert len(model.assist.pretrain_losses) == 1000 and model.assist.bc_log == []
    assert action_error < 0.02 and value_error < 0.2  # the teacher's forces within 0.2 N, the returns
    untrained = pretrained(0)
    assert untrained[1] > 0.1 and untrained[2] > 1.0  # what the tolerances would catch
    critic, target = model.critic.state_dict(), model.critic_target.state_dict()
    assert all(torch.equal(critic[k], target[k]) for k in critic)  # the targets start from the fit
    if algo == "TD3":
        actor, actor_target = model.actor.state_dict(), model.actor_target.state_dict()
        assert all(torch.equal(actor[k], actor_target[k]) for k in actor)


@pytest.mark.slow
def test_the_bc_weight_follows_its_schedule_and_is_charged() -> None:
    teaching = Teaching(teacher="lqr", prefill_episodes=1, bc_weight=0.4, bc_decay_steps=40)
    result = train_continuous(
        "SAC", env_id=BALANCE, teaching=teaching, hyperparams=TINY, budget_steps=580, eval_every_steps=40
    )
    log = result.model.assist.bc_log
    steps = [t for t, _ in log]
    assert steps == list(range(21, 80))  # one actor update per own step after learning_starts
    assert [w for _, w in log] == [teaching.bc_weight_at(t) for t in steps]
    assert log[0][1] > 0 and log[-1][1] == 0.0
    first = result.evaluations[0]
    assert (first.env_steps, first.teacher_steps) == (500, 500)  # the prefill is charged first
    assert all(e.mean_abs_force is not None and e.mean_abs_force >= 0 for e in result.evaluations)
    assert result.evaluations[-1].env_steps == 580  # the last checkpoint is judged too


@pytest.mark.slow
def test_a_saved_sac_model_reloads_and_acts_identically(tmp_path) -> None:
    result = train_sb3("SAC", env_id=BALANCE, hyperparams=TINY, budget_steps=60, eval_every_steps=30)
    path = save_sb3_model(result, tmp_path / "sac")
    obs = np.random.default_rng(0).normal(scale=0.1, size=(64, 4)).astype(np.float32)
    loaded = load_sb3(path)
    assert np.array_equal(loaded.act_batch(obs), result.policy.act_batch(obs))
    best = load_policy(str(path), checkpoint="best")
    assert np.array_equal(best.act_batch(obs), result.best_policy.act_batch(obs))
    meta = json.loads((path / "metadata.json").read_text())
    assert meta["algo"] == "SAC" and meta["env_id"] == BALANCE
    assert main(["eval", str(path), "--env", "balance-continuous", "--episodes", "2", "--json"]) == 0


@pytest.mark.slow
def test_a_seeded_2000_step_taught_run_is_reproducible_bit_for_bit() -> None:
    teaching = Teaching(
        teacher="lqr", prefill_episodes=1, demo_buffer=True, bc_weight=0.4, guided_steps=20, guided_episodes=5
    )
    hp = {**TINY, "train_freq": 8}

    def run():
        return train_continuous(
            "SAC",
            seed=3,
            env_id=BALANCE,
            teaching=teaching,
            hyperparams=hp,
            budget_steps=2000,
            eval_every_steps=500,
        )

    first, second = run(), run()
    assert _records(first) == _records(second)
    assert first.teacher_steps > 500  # the guided steps are charged beside the prefill
    a, b = first.model.policy.state_dict(), second.model.policy.state_dict()
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert all(math.isfinite(e.mean_return) for e in first.evaluations)


@pytest.mark.slow
def test_train_td3_from_the_cli_saves_an_evaluable_model(tmp_path, capsys) -> None:
    out = tmp_path / "td3"
    argv = [
        "train",
        "td3",
        "--prefill",
        "lqr",
        "--prefill-episodes",
        "5",
        "--prefill-horizon",
        "100",
        "--pretrain-steps",
        "20",
        "--guided-steps",
        "10",
        "--max-env-steps",
        "560",
        "--eval-every-steps",
        "30",
        "--no-progress",
        "--json",
        "--out",
        str(out),
        "--hyperparam",
        'policy_kwargs={"net_arch": [16, 16]}',
        "--hyperparam",
        "learning_starts=20",
        "--hyperparam",
        "batch_size=32",
    ]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["teacher_steps"] >= 500 and summary["env_steps"] == 560
    assert summary["checkpoints"]["last"]["judged"]["env_steps"] == 560
    teaching = json.loads((out / "metadata.json").read_text())["config"]["teaching"]
    recorded = (teaching["prefill_horizon"], teaching["pretrain_steps"], teaching["prefill_steps"])
    assert recorded == (100, 20, 500)  # 5 teacher episodes cut at 100 steps, charged
    assert main(["eval", str(out), "--env", "balance-continuous", "--episodes", "2"]) == 0
