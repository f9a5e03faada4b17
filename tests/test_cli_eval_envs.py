"""``cartpole-lab eval`` with --env and the effect flags."""

import json

import pytest

from cartpole_lab.cli import main


@pytest.mark.parametrize(
    "env", ["balance", "balance-continuous", "swingup", "cartpole_lab/SwingUpContinuous-v0"]
)
def test_eval_each_env_picks_the_adapter(env, capsys):
    assert main(["eval", "lqr", "--env", env, "--episodes", "3", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 3
    assert {"mean_control_effort", "max_abs_x", "max_abs_theta", "held_upright"} <= set(summary)


@pytest.mark.slow
def test_eval_with_effect_flags(capsys):
    argv = (
        "eval lqr --env balance --episodes 5 --json --param pole_mass=0.12 "
        "--randomize pole_half_length=0.4:0.6 --sensor-noise 0.01,0.01,0.002,0.01 "
        "--observation-delay 1 --actuator-latency 1 --force-noise 0.5 --force-limit 9 "
        "--push 100:0.5 --push 200:-0.5:pole --random-pushes 0.2:0.3:cart"
    ).split()
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["env_id"] == "cartpole_lab/Balance-v0"


def test_eval_text_output(capsys):
    assert main(["eval", "lqr", "--env", "swingup", "--episodes", "2"]) == 0
    assert "held upright in" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sensor-noise", "-1"], "sensor_noise"),
        (["--randomize", "pole_mass=0.3:0.1"], "randomize.pole_mass"),
        (["--randomize", "pole_mass"], "--randomize"),
        (["--push", "x:1"], "--push"),
        (["--env", "nowhere"], "unknown environment"),
        (["--env", "CartPole-v1", "--force-noise", "1"], "unsupported option"),
    ],
)
def test_eval_bad_flags_exit_2_with_one_line(argv, message, capsys):
    args = ["eval", "lqr", "--episodes", "2"] + (argv if "--env" in argv else ["--env", "balance", *argv])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
