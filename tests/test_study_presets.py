"""Study ``ddqn`` methods: ``preset = NAME``, ``[evaluation] every_steps``, budgets counting the teacher."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.cli import main
from cartpole_lab.study import check_study, expand, load_study, run_study
from tests.study_helpers import write_study

STUDY = """
name = "presets"
seeds = 1
[training]
episodes = 6
[evaluation]
every = 3
episodes = 2
final_episodes = 100
[[methods]]
name = "stable"
kind = "agent"
trainer = "ddqn"
preset = "fast-reach"
lr = 0.0005
learning_starts = 64
batch_size = 32
[[variants]]
name = "v1"
"""


@pytest.mark.slow
def test_a_preset_is_resolved_into_the_run_config_and_its_keys_override(tmp_path: Path) -> None:
    spec = load_study(write_study(tmp_path, STUDY, "presets"))
    assert check_study(spec) == []
    (run,) = expand(spec)
    options = run.config["options"]
    stable = DDQNConfig.preset("fast-reach")
    # the renamed preset's runs record its old name (this release's saved form: run ids unchanged)
    assert options["preset"] == "stable" and options["lr"] == 0.0005 and options["learning_starts"] == 64
    assert options["lr_schedule"] == stable.lr_schedule and options["lr_final"] == stable.lr_final
    result = run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    assert len(result.completed) == 1 and not result.failed
    run_dir = tmp_path / "runs" / "presets" / run.run_id
    saved = json.loads((run_dir / "config.json").read_text())["options"]
    assert saved == options  # the record holds what ran
    ran = json.loads((run_dir / "model" / "metadata.json").read_text())["config"]
    assert ran["lr"] == 0.0005 and ran["lr_schedule"] == stable.lr_schedule
    assert ran["lr_final"] == stable.lr_final and ran["stop_on_solved"] is False


def test_an_unknown_preset_fails_preflight_naming_the_known_ones(tmp_path: Path, capsys) -> None:
    path = write_study(tmp_path, STUDY.replace('preset = "fast-reach"', 'preset = "stabel"'), "presets")
    problems = check_study(load_study(path))
    assert len(problems) == 1 and problems[0].startswith("methods[0].preset: ")
    assert "unknown preset 'stabel'" in problems[0] and "stable" in problems[0]
    assert main(["study", "check", str(path)]) == 2
    good = write_study(tmp_path, STUDY, "presets")
    capsys.readouterr()
    assert main(["study", "check", str(good)]) == 0
    out = capsys.readouterr().out
    assert "stable: preset 'fast-reach'" in out and "lr=0.0005" in out


def test_a_preset_that_needs_a_teacher_says_so(tmp_path: Path) -> None:
    path = write_study(tmp_path, STUDY.replace('preset = "fast-reach"', 'preset = "dqfd"'), "presets")
    (problem,) = check_study(load_study(path))
    assert problem.startswith("methods[0].teacher") and "prefill_episodes" in problem


@pytest.mark.slow
def test_every_steps_evaluates_by_steps_and_only_then_enters_the_run_config(tmp_path: Path) -> None:
    assert (
        "every_steps"
        not in expand(load_study(write_study(tmp_path, STUDY, "presets")))[0].config["evaluation"]
    )
    text = STUDY.replace("every = 3\n", "every = 3\nevery_steps = 100\n").replace(
        "episodes = 6", "episodes = 12"
    )
    spec = load_study(write_study(tmp_path, text, "presets"))
    (run,) = expand(spec)
    assert run.config["evaluation"]["every_steps"] == 100
    run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    rows = (tmp_path / "runs" / "presets" / run.run_id / "evaluations.csv").read_text().splitlines()
    header = rows[0].split(",")
    steps = [int(r.split(",")[header.index("env_steps")]) for r in rows[1:]]
    assert steps[0] == 0 and len(steps) >= 2
    assert all(b // 100 > a // 100 for a, b in itertools.pairwise(steps))  # by steps, not every 3


@pytest.mark.slow
def test_a_trained_teacher_spends_the_study_budget(tmp_path: Path) -> None:
    text = STUDY.replace(
        'preset = "fast-reach"\nlr = 0.0005\nlearning_starts = 64\n',
        ('teacher = "hill-climbing"\nprefill_episodes = 1\nteacher_options = { episodes = 10 }\n'),
    ).replace("episodes = 6", "episodes = 200\nmax_env_steps = 400")
    spec = load_study(write_study(tmp_path, text, "presets"))
    assert check_study(spec) == []
    run_study(spec, runs_dir=tmp_path / "runs", jobs=1)
    (run,) = expand(spec)
    summary = json.loads((tmp_path / "runs" / "presets" / run.run_id / "summary.json").read_text())
    training = summary["training"]
    trained = training["teacher_training"]["env_steps"]
    assert trained > 0 and training["teacher_steps"] >= trained
    assert training["env_steps"] >= 400 and training["episodes"] < 200
