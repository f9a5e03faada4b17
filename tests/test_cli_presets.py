"""``cartpole-lab train ddqn --preset NAME`` and ``--prefill TEACHER`` with budgets that count the teacher."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.agents.presets import get_preset
from cartpole_lab.cli import main

QUICK = ["--eval-episodes", "2", "--no-progress", "--json"]


def _train(tmp_path: Path, capsys, *argv: str) -> tuple[dict, dict]:
    out = tmp_path / "m"
    assert main(["train", "ddqn", *argv, *QUICK, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    return summary, json.loads((out / "metadata.json").read_text())


def test_preset_is_the_base_and_explicit_flags_override_it(tmp_path, capsys):
    _, meta = _train(tmp_path, capsys, "--preset", "fast-reach", "--episodes", "2", "--lr", "0.0005")
    config = meta["config"]
    stable = DDQNConfig.preset("fast-reach").to_dict()
    assert config["lr"] == 0.0005 != stable["lr"]  # the flag wins
    for key in get_preset("fast-reach").config:  # every other preset value is what ran
        if key != "lr":
            assert config[key] == stable[key], key
    assert config["episodes"] == 2 and config["loss"] == "huber" != DDQNConfig().loss
    assert meta["preset"] == "fast-reach"


def test_dqfd_preset_with_a_teacher_uses_its_prefill_and_charges_the_teacher(tmp_path, capsys):
    summary, _ = _train(
        tmp_path, capsys, "--preset", "dqfd", "--prefill", "lqr", "--pretrain-steps", "20", "--episodes", "1"
    )
    n = get_preset("dqfd").config["prefill_episodes"]
    assert summary["teacher_steps"] == 500 * n  # the preset's demo episodes, not the CLI's 50
    assert summary["env_steps"] > summary["teacher_steps"]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (
            ["--preset", "nope"],
            "--preset: unknown preset 'nope' (known: dqfd, dqfd-1demo-mirror-freeze, dqfd-6demo-freeze, "
            "fast-reach, jsrl, nstep5-ema, seed-report; "
            "deprecated: stable",
        ),
        (["--preset", "jsrl"], "--preset jsrl: needs a teacher (--prefill TEACHER"),
        (["--guided-steps", "10"], "--guided-steps: needs a teacher"),
        (["--preset", "fast-reach", "--grad-clip-norm", "-1"], "--grad-clip-norm:"),
    ],
)
def test_preset_errors_are_one_line(tmp_path, capsys, argv, words):
    code = main(["train", "ddqn", "--episodes", "1", *argv, "--out", str(tmp_path / "m"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and words in err[0], err


def test_hill_climbing_has_no_preset(tmp_path, capsys):
    assert main(["train", "hill-climbing", "--preset", "fast-reach", "--out", str(tmp_path / "m")]) == 2
    assert "--preset" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("teacher", ["pid", "energy-lqr", "saved-model"])
def test_prefill_takes_any_named_teacher(tmp_path, capsys, teacher):
    if teacher == "saved-model":
        model = tmp_path / "teacher"
        assert main(["train", "hill-climbing", "--episodes", "5", "--out", str(model), "--no-progress"]) == 0
        capsys.readouterr()
        teacher = str(model)
    argv = ["--prefill", teacher, "--prefill-episodes", "1", "--episodes", "1"]
    summary, meta = _train(tmp_path, capsys, *argv)
    assert summary["teacher_steps"] > 0 and meta["teacher"] == teacher
    assert summary["env_steps"] > summary["teacher_steps"]


@pytest.mark.slow
def test_a_trained_teacher_is_charged_to_the_budget(tmp_path, capsys):
    """hill-climbing trained in the run: its steps count in env_steps, teacher_steps and the budget."""
    options = "--prefill hill-climbing --teacher-option episodes=10 --prefill-episodes 1"
    summary, meta = _train(tmp_path, capsys, *options.split(), *"--episodes 100 --max-env-steps 300".split())
    trained = meta["teacher_training"]["env_steps"]
    assert trained > 0 and summary["teacher_steps"] >= trained
    assert summary["env_steps"] >= 300  # the budget stopped it...
    assert summary["episodes"] < 100  # ...not the episodes
