"""The agents' trainers as study methods (a package that fails to import fails these tests)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.study import check_study, load_study, run_study
from tests.study_helpers import write_study

STUDY = """
name = "learners"
seeds = 2
[training]
episodes = 12
[evaluation]
every = 6
episodes = 3
final_episodes = 100
[[methods]]
name = "hc"
kind = "agent"
trainer = "hill-climbing"
[[methods]]
name = "ddqn-hc"
kind = "agent"
trainer = "ddqn"
teacher = "hill-climbing"
prefill_episodes = 3
teacher_options = { episodes = 20 }
[[variants]]
name = "v1"
"""


@pytest.mark.slow
def test_hill_climbing_and_prefilled_ddqn_run_as_study_methods(tmp_path: Path) -> None:
    spec = load_study(write_study(tmp_path, STUDY, "learners"))
    assert check_study(spec) == []
    result = run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    assert len(result.completed) == 4 and not result.failed
    run = next(r for r in result.runs if r.method == "ddqn-hc")
    run_dir = tmp_path / "runs" / "learners" / run.run_id
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["training"]["episodes"] == 12 and summary["training"]["teacher_steps"] > 0
    episodes = (run_dir / "episodes.csv").read_text().splitlines()
    assert len(episodes) == 13 and "teacher_steps" in episodes[0]
    evaluations = (run_dir / "evaluations.csv").read_text().splitlines()
    assert len(evaluations) == 4  # header, episode 0 (after the prefill), 2 periodic evaluations
    header = evaluations[0].split(",")
    assert evaluations[1].split(",")[header.index("train_episode")] == "0"
    policy = load_policy(run_dir / "model")  # the saved model reproduces the final evaluation
    again = evaluate(policy, "CartPole-v1", episodes=100, seed=1_000_000)
    assert again.summary()["mean_return"] == summary["final"]["variant"]["mean_return"]


def test_agent_hyper_parameters_are_checked_before_running(tmp_path: Path) -> None:
    text = STUDY.replace(
        'trainer = "hill-climbing"\n',
        'trainer = "hill-climbing"\ninitial_noise = "fast"\neval_every = 3\n',
        1,
    )
    text = text.replace("prefill_episodes = 3\n", "prefill_episodes = 3\nlr = -1.0\nlrr = 1\n")
    problems = check_study(load_study(write_study(tmp_path, text, "learners")))
    assert problems == [
        "methods[0].eval_every: set by the study's [evaluation] every, not by the method",
        "methods[1].lrr: unknown key",
    ]
    text = text.replace('initial_noise = "fast"\neval_every = 3\n', 'initial_noise = "fast"\n').replace(
        "lrr = 1\n", ""
    )
    problems = check_study(load_study(write_study(tmp_path, text, "learners")))
    assert problems == [
        'methods[0].initial_noise: expected a number, got "fast"',
        "methods[1].lr: expected a positive number, got -1.0",
    ]
