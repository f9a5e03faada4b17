"""``study export-best``: the best learner of a study run, shipped as a model directory."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import gymnasium as gym
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.envs import register_envs
from cartpole_lab.evaluation import evaluate
from cartpole_lab.study import load_study, run_study, store
from cartpole_lab.study.best import (
    HELD_OUT_EPISODES,
    best_run,
    held_out_seed,
    selection_evaluations,
    used_seed_ranges,
)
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


def _run_dir(root: Path, method: str, variant: str, seed: int) -> Path:
    [d] = (root / "runs" / "ship").glob(f"{method}-{variant}-s{seed}-*")
    return d


@pytest.mark.slow
def test_best_run_is_the_highest_selection_evaluation_on_the_variant(study):
    root, _, spec = study
    best = best_run(spec, "lat2", root / "runs")
    assert best.method == "ddqn" and best.variant == "lat2" and best.candidates == 3
    evaluations = [selection_evaluations(_run_dir(root, "ddqn", "lat2", seed)) for seed in range(3)]
    best_scores = [max(e["mean_return"] for e in ev) for ev in evaluations]
    assert best.score == max(best_scores)
    assert [c.score for c in best.ranking] == sorted(best_scores, reverse=True)
    assert best.ranking[0].run_id == best.run_id and "selection" in best.rule
    last = best_run(spec, "lat2", root / "runs", checkpoint="last")
    assert last.checkpoint == "last"
    assert last.score == max(ev[-1]["mean_return"] for ev in evaluations)


def _rewrite(run_dir: Path, evaluation_returns: list[float], final: float, final_best: float) -> None:
    """Give a complete run other periodic-evaluation returns and other final means, and recommit it
    (so its checksums verify): its selection and final scores become what the test needs."""
    config = store.read_json(run_dir / store.CONFIG)
    summary = store.read_json(run_dir / store.SUMMARY)
    files = store.collect_files(run_dir)
    rows = list(csv.DictReader(io.StringIO(files[store.EVALUATIONS].decode())))
    rows = [
        dict(rows[i % len(rows)], eval_index=i, env_steps=1000 * (i + 1), mean_return=v)
        for i, v in enumerate(evaluation_returns)
    ]
    files[store.EVALUATIONS] = store.csv_bytes(rows, store.EVALUATION_COLUMNS)
    summary["final"]["variant"]["mean_return"] = final
    summary["final_best"]["variant"]["mean_return"] = final_best
    finals = list(csv.DictReader(io.StringIO(files[store.FINAL].decode())))  # final.csv agrees
    for row in finals:
        if row["condition"] == "variant":
            row["return"] = final if row["checkpoint"] == "last" else final_best
    files[store.FINAL] = store.csv_bytes(finals, store.FINAL_COLUMNS)
    for key in ("checksums", "config_sha256", store.RECORD_CHECKSUM):
        summary.pop(key, None)
    store.commit_run(run_dir, store.RunOutcome(run_dir.name, config, files, summary))


@pytest.mark.slow
def test_export_best_picks_the_selection_winner_not_the_final_one(study, tmp_path, capsys):
    """Synthetic records whose final (test) and selection rankings differ: the selection winner is
    shipped, the final episodes are not used, the tie on the best evaluation goes to the earlier."""
    root, path, _ = study
    runs = tmp_path / "runs"
    shutil.copytree(root / "runs", runs)
    spec = load_study(path)
    # seed: (periodic evaluation returns, final mean of the last checkpoint, of the best)
    synthetic = {
        0: ([120.0, 500.0, 200.0, 180.0], 480.0, 90.0),  # selection winner (best 500, reached first)
        1: ([300.0, 450.0, 460.0, 470.0], 100.0, 500.0),  # final winner (best and last)
        2: ([100.0, 200.0, 500.0, 490.0], 150.0, 300.0),  # best 500 too, reached later; last winner
    }
    for seed, (evals, final, final_best) in synthetic.items():
        _rewrite(runs / "ship" / _run_dir(root, "ddqn", "lat2", seed).name, evals, final, final_best)
    best = best_run(spec, "lat2", runs)
    assert best.seed == 0 and best.score == 500.0
    assert [c.seed for c in best.ranking] == [0, 2, 1]  # ties on 500: the earlier one first
    assert best.ranking[0].at_env_steps == 2000 and best.ranking[1].at_env_steps == 3000
    assert best_run(spec, "lat2", runs, checkpoint="last").seed == 2  # last evaluation 490
    dest = tmp_path / "m"
    args = ["study", "export-best", str(path), "--variant", "lat2", "--to", str(dest)]
    args += ["--runs-dir", str(runs)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert best.run_id in out and "final episodes not used" in out and "held-out evaluation" in out
    meta = json.loads((dest / "metadata.json").read_text())
    chosen = meta["exported_from"]
    assert chosen["run_id"] == best.run_id and chosen["seed"] == 0
    selection = chosen["selection"]
    assert selection["final_episodes_used"] is False and selection["score"] == 500.0
    assert "ties: fewer env steps" in selection["rule"]
    assert [(c["seed"], c["score"]) for c in selection["candidates"]] == [(0, 500.0), (2, 500.0), (1, 470.0)]
    assert "mean_final_return" not in chosen
    # the held-out evaluation: fresh seeds, disjoint from the selection and final ones, reproducible
    held = meta["held_out"]
    assert (
        held["seed"] == 3_000_000 and held["episodes"] == HELD_OUT_EPISODES and held["checkpoint"] == "best"
    )
    assert held["disjoint_from"] == {"final": [1_000_000, 1_000_099], "selection": [2_000_000, 2_000_001]}
    assert str(held["mean_return"]) in out or f"{held['mean_return']:.1f}" in out
    register_envs()
    again = evaluate(
        load_policy(dest), "cartpole_lab/Balance-v0", 100, 3_000_000, actuator_latency=2, history_actions=2
    )
    assert again.summary()["mean_return"] == pytest.approx(held["mean_return"])


def test_held_out_seeds_avoid_every_used_range():
    ev = {"seed": 1_000_000, "final_episodes": 100, "selection_seed": 2_000_000, "episodes": 10}
    config = {"evaluation": ev}
    used = used_seed_ranges(config)
    assert used == {"final": range(1_000_000, 1_000_100), "selection": range(2_000_000, 2_000_010)}
    assert held_out_seed(used) == 3_000_000
    # a final range reaching past a multiple of the stride pushes the held-out seeds beyond it
    used = {"final": range(2_999_950, 3_000_050), "selection": range(10, 20)}
    first = held_out_seed(used)
    assert first == 4_000_000 and all(not (first <= s < first + 100) for r in used.values() for s in r)
    assert held_out_seed({}) == 1_000_000


@pytest.mark.slow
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
    final_best = _summary(root, best.run_id)["final_best"]["variant"]["mean_return"]
    assert out["mean_return"] == pytest.approx(final_best)


@pytest.mark.slow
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


@pytest.mark.slow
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
    assert best.candidates == 6  # ddqn, prefill, dqfd, jsrl, dqfd-keep, jsrl-keep (not the randomised one)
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
    assert json.loads(capsys.readouterr().out)["mean_return"] == pytest.approx(
        json.loads((runs / "_quick" / "beat_the_teacher" / best.run_id / "summary.json").read_text())[
            "final_best"
        ]["variant"]["mean_return"]
    )
    held = json.loads((dest / "metadata.json").read_text())["held_out"]
    assert held["episodes"] == 100 and held["seed"] not in range(1_000_000, 1_000_000 + 100)
