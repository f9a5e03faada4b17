"""``cartpole-lab train ... --shaping NAME``."""

from __future__ import annotations

import json

import pytest

from cartpole_lab.cli import main


def test_train_ddqn_with_a_shaping_records_it_and_reports_the_original_return(tmp_path, capsys) -> None:
    out = tmp_path / "m"
    argv = "train ddqn --episodes 3 --gamma 0.95 --shaping lyapunov --shaping-option scale=0.5".split()
    code = main([*argv, "--out", str(out), "--json", "--no-progress"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata["env_kwargs"] == {"shaping": "lyapunov", "shaping_options": {"scale": 0.5, "gamma": 0.95}}
    # returns are episode lengths: the original +1-per-step reward, not the shaped one
    assert all(float(r).is_integer() for r in [summary["mean_return_last_100"] * 3])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "hill-climbing", "--shaping", "barrier"], "hill climbing scores"),
        (["train", "ddqn", "--env", "CartPole-v1", "--shaping", "barrier"], "takes no shaping"),
        (["train", "ddqn", "--shaping-option", "scale=2"], "without --shaping"),
        (["train", "ddqn", "--shaping", "barrier", "--shaping-option", "sharp=2"], "unknown option(s) sharp"),
        (["train", "ddqn", "--shaping", "barrier", "--shaping-option", "scale"], "KEY=VALUE"),
    ],
)
def test_train_refuses_a_bad_shaping(argv: list[str], message: str, capsys) -> None:
    assert main([*argv, "--episodes", "1", "--no-progress"]) == 2
    assert message in capsys.readouterr().err
