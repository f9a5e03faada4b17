"""``study export-best``: the best learner of a study run, shipped as a model directory."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.envs import register_envs
from cartpole_lab.study import load_study, run_study
from cartpole_lab.study.best import best_run
from tests.study_helpers import write_study

STUDY = """
name = "ship"
seeds = 3
[training]
episodes = 4
[evaluation]
every = 2
episodes = 2
final_episodes = 100
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[methods]]
name = "ddqn"
kind = "agent"
trainer = "ddqn"
stop_on_solved = false
batch_size = 8
learning_starts = 8
[[variants]]
name = "lat2"
env = "cartpole_lab/Balance-v0"
options = { actuator_latency = 2, history_actions = 2 }
[[variants]]
name = "plain"
env = "cartpole_lab/Balance-v0"
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("ship")
    path = write_study(root, STUDY, "ship")
    spec = load_study(path)
    result = run_study(spec, runs_dir=root / "runs", jobs=1)
    assert not result.failed
    return root, path, spec


def _summary(root: Path, run_id: str) -> dict:
    return json.loads((root / "runs" / "ship" / run_id / "summary.json").read_text())


def test_best_run_is_the_highest_best_checkpoint_on_the_variant(study):
    root, _, spec = study
    best = best_run(spec, "lat2", root / "runs")
    assert best.method == "ddqn" and best.variant == "lat2" and best.candidates == 3
    scores = []
    for seed in range(3):
        [d] = (root / "runs" / "ship").glob(f"ddqn-lat2-s{seed}-*")
        scores.append(_summary(root, d.name)["final_best"]["variant"]["mean_return"])
    assert best.score == max(scores) and best.seed == int(np.argmax(scores))
    last = best_run(spec, "lat2", root / "runs", checkpoint="last")
    assert last.checkpoint == "last"
    assert last.score == _summary(root, last.run_id)["final"]["variant"]["mean_return"]


def test_exported_model_uses_the_best_weights_and_restores_the_history(study, tmp_path, capsys):
    root, path, spec = study
    dest = tmp_path / "models" / "ship-lat2"
    code = main(
        [
            "study",
            "export-best",
            str(path),
            "--variant",
            "lat2",
            "--to",
            str(dest),
            "--runs-dir",
            str(root / "runs"),
        ]
    )
    assert code == 0
    best = best_run(spec, "lat2", root / "runs")
    assert best.run_id in capsys.readouterr().out
    meta = json.loads((dest / "metadata.json").read_text())
    assert meta["exported_from"]["run_id"] == best.run_id and meta["exported_from"]["checkpoint"] == "best"
    assert meta["observation"]["history_actions"] == 2
    # the default weights are the run's best checkpoint
    register_envs()
    env = gym.make("cartpole_lab/Balance-v0", actuator_latency=2)
    shipped, original = load_policy(dest), load_policy(best.model_dir, checkpoint="best")
    shipped.reset()
    original.reset()
    obs, _ = env.reset(seed=3)
    for _ in range(50):
        a, b = shipped.act(obs), original.act(obs)
        assert a == b
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    # evaluable on the plain latency plant without history flags, and the score is reproduced
    assert (
        main(
            [
                "eval",
                str(dest),
                "--env",
                "balance",
                "--actuator-latency",
                "2",
                "--episodes",
                "100",
                "--seed",
                "1000000",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["mean_return"] == pytest.approx(best.score)


def test_export_best_errors_are_one_line(study, tmp_path, capsys):
    root, path, _ = study

    def export(variant: str, to: Path, *extra: str, runs: Path = root / "runs") -> int:
        args = ["study", "export-best", str(path), "--variant", variant, "--to", str(to)]
        return main([*args, *extra, "--runs-dir", str(runs)])

    assert export("nope", tmp_path / "m") == 2
    assert "unknown variant 'nope'" in capsys.readouterr().err
    assert export("lat2", tmp_path / "m", "--method", "lqr") == 2
    assert "no agent method 'lqr'" in capsys.readouterr().err
    dest = tmp_path / "m"
    assert export("plain", dest) == 0
    assert export("plain", dest) == 2
    assert "--force" in capsys.readouterr().err
    assert export("plain", dest, "--force") == 0
    other = tmp_path / "notamodel"
    other.mkdir()
    assert export("plain", other, "--force") == 2
    assert "not a saved model directory" in capsys.readouterr().err
    assert export("lat2", tmp_path / "x", runs=tmp_path / "empty-runs") == 2
    assert "run the study first" in capsys.readouterr().err


def test_the_beat_the_teacher_quick_run_ships_its_best_learner(tmp_path, capsys):
    spec_path = Path(__file__).resolve().parents[1] / "studies" / "beat_the_teacher.toml"
    runs, dest = tmp_path / "runs", tmp_path / "models" / "beat-the-teacher-latency4"
    spec = load_study(spec_path, quick=True)
    assert not run_study(spec, runs_dir=runs, jobs=1).failed
    assert (
        main(
            [
                "study",
                "export-best",
                str(spec_path),
                "--quick",
                "--variant",
                "lat4-noise",
                "--to",
                str(dest),
                "--runs-dir",
                str(runs),
            ]
        )
        == 0
    )
    best = best_run(spec, "lat4-noise", runs)
    assert best.candidates == 4  # ddqn, prefill, dqfd, jsrl (the randomised learner trains elsewhere)
    capsys.readouterr()
    # no history flag: the model's metadata restores its 6-action history
    assert (
        main(
            [
                "eval",
                str(dest),
                "--env",
                "balance",
                "--actuator-latency",
                "4",
                "--sensor-noise",
                "0.02",
                "--episodes",
                "10",
                "--seed",
                "1000000",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["mean_return"] == pytest.approx(best.score)
