"""The ``sb3`` method kind: spec, expansion and preflight without SB3; training and records with it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents import peers
from cartpole_lab.study import check_study, load_study, run_study
from cartpole_lab.study.expand import expand
from cartpole_lab.study.spec import StudySpecError, parse_study
from tests.study_helpers import write_study

STUDY = """
name = "peers-mini"
seeds = 2
[training]
episodes = 100000
[evaluation]
every = 100000
episodes = 3
final_episodes = 100
[[methods]]
name = "a2c"
kind = "sb3"
algo = "A2C"
eval_every_steps = 200
training = { max_env_steps = 400 }
[[methods]]
name = "hc"
kind = "agent"
trainer = "hill-climbing"
training = { episodes = 4 }
evaluation = { every = 2 }
[[variants]]
name = "v1"
[quick]
seeds = [0]
evaluation = { final_episodes = 20 }
[quick.overrides]
a2c = { training = { max_env_steps = 80 } }
"""


def _spec(text: str = STUDY) -> object:
    import tomllib

    return parse_study(tomllib.loads(text), source="peers-mini.toml")


# --- without SB3 ----------------------------------------------------------------------------------


def test_an_sb3_method_expands_to_runs_with_its_algorithm_budget_and_options() -> None:
    runs = {(r.method, r.seed): r for r in expand(_spec())}
    a2c = runs[("a2c", 0)]
    assert a2c.kind == "sb3" and not a2c.ensemble
    assert a2c.config["algo"] == "A2C" and "trainer" not in a2c.config
    assert a2c.config["training"]["max_env_steps"] == 400
    assert a2c.config["options"] == {"eval_every_steps": 200}
    assert runs[("hc", 0)].config["evaluation"]["every"] == 2  # the method's own every
    assert a2c.config["evaluation"]["every"] == 100000
    changed = _spec(STUDY.replace("eval_every_steps = 200", "eval_every_steps = 200\nlearning_rate = 0.01"))
    ids = {r.run_id for r in runs.values() if r.method == "a2c"}
    assert {r.run_id for r in expand(changed) if r.method == "a2c"}.isdisjoint(ids)  # a new run


def test_quick_overrides_reach_an_sb3_methods_budget() -> None:
    quick = _spec().resolved(quick=True)
    (a2c,) = [r for r in expand(quick) if r.method == "a2c"]
    assert a2c.config["training"]["max_env_steps"] == 80


def test_an_unknown_algorithm_is_refused_naming_the_key() -> None:
    with pytest.raises(StudySpecError) as err:
        _spec(STUDY.replace('algo = "A2C"', 'algo = "DDPG"'))
    assert "methods[0].algo" in str(err.value) and "DQN" in str(err.value)


def test_study_check_names_a_missing_package_and_its_install_command(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setattr(peers, "_installed", lambda module: module != "sb3_contrib")
    spec = load_study(write_study(tmp_path, STUDY.replace('algo = "A2C"', 'algo = "QRDQN"'), "m"))
    problems = check_study(spec)
    assert problems == [
        "methods[0].algo: SB3 QRDQN needs the package sb3-contrib, not installed: "
        'pip install -c constraints.txt -e ".[peers]"'
    ]
    monkeypatch.setattr(peers, "_installed", lambda module: False)
    assert "stable-baselines3, sb3-contrib" in check_study(spec)[0]
    with pytest.raises(ImportError, match=r"\.\[peers\]"):
        peers.algorithm_class("PPO")


def test_study_check_wants_a_step_budget_and_a_positive_interval(monkeypatch) -> None:
    monkeypatch.setattr(peers, "_installed", lambda module: False)  # the keys are checked first
    text = STUDY.replace("training = { max_env_steps = 400 }\n", "").replace(
        "eval_every_steps = 200", "eval_every_steps = 0"
    )
    problems = check_study(_spec(text))
    assert problems[0].startswith("methods[0].training.max_env_steps: an sb3 method needs")
    assert problems[1] == "methods[0].eval_every_steps: expected a positive integer, got 0"


def test_the_zoos_linear_schedule_goes_from_its_value_to_zero() -> None:
    schedule = peers._schedule("learning_rate", "lin_0.001")
    assert schedule(1.0) == pytest.approx(0.001) and schedule(0.25) == pytest.approx(0.00025)
    with pytest.raises(ValueError, match="learning_rate: expected a number or a schedule"):
        peers._schedule("learning_rate", "fast")


# --- with SB3 -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_hyper_parameters_are_checked_against_the_algorithm() -> None:
    pytest.importorskip("stable_baselines3")
    assert peers.resolve_hyperparams("PPO", {"n_epochs": 3})["n_epochs"] == 3
    assert peers.resolve_hyperparams("PPO")["n_envs"] == 8  # the zoo's
    with pytest.raises(ValueError, match=r"^lerning_rate: unknown hyper-parameter of SB3 DQN \(known: .*"):
        peers.resolve_hyperparams("DQN", {"lerning_rate": 0.1})
    with pytest.raises(ValueError, match=r"seed: unknown .*set by the trainer"):
        peers.resolve_hyperparams("DQN", {"seed": 3})
    with pytest.raises(ValueError, match="n_envs: expected a positive integer"):
        peers.resolve_hyperparams("A2C", {"n_envs": 0})
    typo = STUDY.replace("eval_every_steps = 200", "eval_every_steps = 200\nnsteps = 4")
    problems = check_study(_spec(typo))
    assert len(problems) == 1
    assert problems[0].startswith("methods[0].nsteps: unknown hyper-parameter of SB3 A2C")


@pytest.mark.slow
def test_train_sb3_counts_the_steps_of_every_env_copy_and_is_deterministic(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    kwargs = {"budget_steps": 400, "eval_every_steps": 200, "eval_episodes": 3, "hyperparams": {"n_envs": 4}}
    a = peers.train_sb3("A2C", seed=3, **kwargs)
    assert a.model.num_timesteps == 400  # stopped at the budget, 4 copies counted
    assert [e.env_steps for e in a.evaluations] == [0, 200, 400]
    assert all(e.teacher_steps == 0 for e in a.evaluations)
    steps = [e.env_steps for e in a.episodes]
    assert steps == sorted(steps) and steps[-1] <= 400
    assert [e.episode for e in a.episodes] == list(range(1, len(a.episodes) + 1))
    b = peers.train_sb3("A2C", seed=3, **kwargs)
    assert [e.mean_return for e in a.evaluations] == [e.mean_return for e in b.evaluations]
    assert a.returns == b.returns
    # the best checkpoint is the best evaluation's weights: it scores that evaluation again
    best = a.best_evaluation
    assert best.mean_return == max(e.mean_return for e in a.evaluations)
    again = evaluate(a.best_policy, "CartPole-v1", episodes=3, seed=best.seed)
    assert again.returns.mean() == best.mean_return
    # saved without pickle; load_policy reads both checkpoints back
    path = peers.save_sb3_model(a, tmp_path / "model")
    obs = np.random.default_rng(0).normal(0.0, 0.1, size=(64, 4))
    for checkpoint, policy in (("last", a.policy), ("best", a.best_policy)):
        loaded = load_policy(path, checkpoint=checkpoint)
        assert np.array_equal(loaded.act_batch(obs), policy.act_batch(obs))


@pytest.mark.slow
def test_an_sb3_study_writes_the_agents_records(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    # quick: 1 seed, 20 final episodes (the 400-step budget kept)
    quick = STUDY.replace("a2c = { training = { max_env_steps = 80 } }", "")
    spec = load_study(write_study(tmp_path, quick, "peers-mini"), quick=True)
    assert check_study(spec) == []
    result = run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    assert len(result.completed) == 2 and not result.failed
    run = next(r for r in result.runs if r.method == "a2c")
    (run_dir,) = (tmp_path / "runs").rglob(run.run_id)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["kind"] == "sb3" and summary["training"]["algo"] == "A2C"
    assert summary["training"]["env_steps_total"] == 400
    assert summary["timing"]["training_seconds"] > 0
    with (run_dir / "evaluations.csv").open() as f:
        evaluations = list(csv.DictReader(f))
    assert [int(e["env_steps"]) for e in evaluations] == [0, 200, 400]
    assert {e["teacher_steps"] for e in evaluations} == {"0"}
    with (run_dir / "final.csv").open() as f:
        final = list(csv.DictReader(f))
    assert {r["checkpoint"] for r in final} == {"last", "best"} and len(final) == 40
    policy = load_policy(run_dir / "model", checkpoint="best")  # the saved model gives the final score
    again = evaluate(policy, "CartPole-v1", episodes=20, seed=1_000_000)
    assert again.summary()["mean_return"] == summary["final_best"]["variant"]["mean_return"]


@pytest.mark.slow
def test_training_on_a_shaped_reward_records_the_original_return() -> None:
    pytest.importorskip("stable_baselines3")
    from cartpole_lab.study.environment import shaping_kwargs

    shaped = shaping_kwargs({"name": "lyapunov"}, gamma=0.99)
    result = peers.train_sb3(
        "A2C",
        seed=0,
        env_id="cartpole_lab/Balance-v0",
        env_kwargs=shaped,
        eval_env_kwargs={},
        budget_steps=160,
        eval_every_steps=0,
        hyperparams={"n_envs": 2},
    )
    assert result.episodes and not result.evaluations
    assert all(e.episode_return == e.length for e in result.episodes)  # +1 a step, not the shaped reward
