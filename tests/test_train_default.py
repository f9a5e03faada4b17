"""``cartpole-lab train ddqn --seed N`` with no other flag: the step-budget protocol, both
checkpoints saved, the last printed first with the selection returns each was judged on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.agents.build import SELECTION_SEED, TRAIN_STEPS, cli_protocol
from cartpole_lab.agents.results import EvaluationRecord, TrainingResult
from cartpole_lab.cli import build_parser, main
from cartpole_lab.cli.train_cmd import build, checkpoint_lines, checkpoints


def _config(*argv: str):
    return build(build_parser().parse_args(["train", *argv])).config


def test_no_flag_is_the_step_budget_protocol():
    cfg = _config("ddqn", "--seed", "3")
    assert cfg.max_env_steps == TRAIN_STEPS == 50_000 and cfg.episodes >= TRAIN_STEPS
    assert cfg.stop_on_solved is False  # not the seed report's 195-over-100 rule
    ev = cfg.evaluation
    assert (ev.every, ev.every_steps, ev.episodes, ev.final) == (0, 1_000, 20, True)
    assert ev.seed == SELECTION_SEED == 1_000_000  # selection episodes, not eval's default 0-99
    assert ev.stop_threshold == 500.0  # CartPole-v1's maximum: every selection episode at 500
    # every other hyper-parameter is the seed report's (the DDQNConfig defaults)
    keys = set(cli_protocol(500.0)) | {"evaluation"}
    same = {k: v for k, v in cfg.to_dict().items() if k not in keys and not k.startswith(("eval_", "final_"))}
    assert same == {k: v for k, v in DDQNConfig().to_dict().items() if k in same}


def test_flags_override_their_part_and_episodes_restores_the_config_defaults():
    assert _config("ddqn", "--episodes", "300") == DDQNConfig()  # the old default, on request
    assert _config("ddqn", "--max-env-steps", "20000").max_env_steps == 20_000
    cfg = _config("ddqn", "--eval-every-steps", "500", "--eval-episodes", "5", "--stop-on-solved")
    assert (cfg.evaluation.every_steps, cfg.evaluation.episodes, cfg.stop_on_solved) == (500, 5, True)
    assert _config("ddqn", "--eval-stop-threshold", "none").evaluation.stop_threshold is None
    preset = _config("ddqn", "--preset", "dqfd", "--prefill", "lqr")
    assert preset.max_env_steps == TRAIN_STEPS and preset.demo_buffer  # the preset over the protocol
    swingup = _config("ddqn", "--env", "swingup")
    assert swingup.max_env_steps == TRAIN_STEPS  # its own maximum return as the stop
    assert swingup.evaluation.stop_threshold is not None and swingup.evaluation.stop_threshold != 500.0


def _ev(steps: int, ret: float) -> EvaluationRecord:
    return EvaluationRecord(steps // 100, steps, 0, ret, 0.0, ret, ret, 20, SELECTION_SEED, 1.0)


def _result(evaluations, best, env_steps) -> TrainingResult:
    from cartpole_lab.agents.results import EpisodeRecord

    episode = EpisodeRecord(1, env_steps, 0, 10.0, 10, True, False, 0.1, 0.5, 1.0)
    return TrainingResult(
        "ddqn",
        0,
        {},
        "CartPole-v1",
        {},
        policy=None,
        episodes=[episode],  # type: ignore[arg-type]
        evaluations=evaluations,
        best_evaluation=best,
    )


def test_checkpoints_name_what_each_was_judged_on():
    best = _ev(3_000, 500.0)
    r = _result([_ev(0, 9.0), best, _ev(5_012, 180.5)], best, 5_012)
    saved = checkpoints(r)
    assert saved["default"] == "last"
    assert saved["last"]["judged"]["selection_return"] == 180.5 and saved["last"]["env_steps"] == 5_012
    assert saved["best"]["judged"]["selection_return"] == 500.0 and saved["best"]["env_steps"] == 3_000
    last_line, best_line = checkpoint_lines(saved, Path("models/m"))
    assert last_line.startswith(
        "last checkpoint (the default: cartpole-lab eval models/m): selection return 180.5"
    )
    assert "over 20 episodes (seeds 1,000,000-1,000,019) at 5,012 env steps" in last_line
    assert best_line.startswith(
        "best checkpoint (cartpole-lab eval models/m --checkpoint best): selection return 500.0"
    )
    assert "(the last one)" not in best_line
    # stopped at the evaluation that was the best: the same checkpoint, said so
    same = checkpoints(_result([_ev(0, 9.0), best], best, 3_000))
    assert checkpoint_lines(same, Path("m"))[1].endswith("(the last one)")
    # the run ended after its last evaluation (no final one): the last was not judged
    unjudged = checkpoints(_result([_ev(0, 9.0), best], best, 3_400))
    assert unjudged["last"]["judged"] is None
    assert "not judged on the selection episodes" in checkpoint_lines(unjudged, Path("m"))[0]


@pytest.mark.slow
def test_train_prints_the_last_then_the_best_and_saves_both(tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["train", "ddqn", "--max-env-steps", "300", "--eval-every-steps", "100", "--eval-episodes", "2"]
    assert main([*argv, "--hidden", "8", "--no-progress", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("ddqn seed 0: ") and f"saved to {out}" in lines[0]
    assert lines[1].strip().startswith("last checkpoint (the default")
    assert lines[2].strip().startswith("best checkpoint")
    meta = json.loads((out / "metadata.json").read_text())
    best = meta["best"]["evaluation"]
    assert f"selection return {best['mean_return']:.1f} over 2 episodes" in lines[2]
    assert meta["config"]["max_env_steps"] == 300 and meta["config"]["eval_seed"] == SELECTION_SEED
    assert main(["eval", str(out), "--episodes", "2", "--json"]) == 0  # the default: the last
    assert main(["eval", str(out), "--episodes", "2", "--checkpoint", "best", "--json"]) == 0
    capsys.readouterr()
    assert main([*argv, "--hidden", "8", "--no-progress", "--out", str(tmp_path / "j"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    saved = summary["checkpoints"]
    assert saved["default"] == "last"
    assert saved["last"]["judged"]["selection_return"] == summary["final_eval_mean_return"]
    assert saved["best"]["judged"]["selection_return"] == summary["best_eval_mean_return"]
