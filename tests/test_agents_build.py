"""One run builder: ``cartpole-lab train`` and a study's agent methods build the same run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cartpole_lab.agents.build import (
    CLI_FLAGS,
    DEFAULT_PREFILL_EPISODES,
    TRAINERS,
    AgentRun,
    RunSpecError,
    build_run,
    merge_preset,
)
from cartpole_lab.agents.presets import preset_config
from cartpole_lab.cli import build_parser
from cartpole_lab.cli.train_cmd import build
from cartpole_lab.study import RunContext, expand, load_study
from cartpole_lab.study.agent_trainers import ddqn_run, hill_climbing_run
from tests.study_helpers import write_study

STUDY = """
name = "same-run"
seeds = 1
[training]
episodes = 7
[evaluation]
every = 3
episodes = 2
final_episodes = 100
selection_seed = 123
[[methods]]
name = "hc"
kind = "agent"
trainer = "hill-climbing"
initial_noise = 0.5
[[methods]]
name = "dqfd-lqr"
kind = "agent"
trainer = "ddqn"
preset = "dqfd"
teacher = "lqr"
lr = 0.0007
[[methods]]
name = "ddqn-hc"
kind = "agent"
trainer = "ddqn"
teacher = "hill-climbing"
prefill_episodes = 3
teacher_options = { episodes = 10 }
[[methods]]
name = "jsrl"
kind = "agent"
trainer = "ddqn"
preset = "jsrl"
teacher = "lqr"
[[variants]]
name = "latency"
env = "cartpole_lab/Balance-v0"
options = { actuator_latency = 2 }
"""

# The study's protocol as flags: its budget and evaluations, a diverged seed recorded.
PROTOCOL = [
    "--episodes",
    "7",
    "--eval-every",
    "3",
    "--eval-episodes",
    "2",
    "--eval-seed",
    "123",
    "--no-final-eval",
    "--actuator-latency",
    "2",
]
DDQN_PROTOCOL = [*PROTOCOL, "--on-divergence", "record", "--eval-every-steps", "0"]

CLI = {
    "hc": ["hill-climbing", *PROTOCOL, "--initial-noise", "0.5"],
    "dqfd-lqr": ["ddqn", *DDQN_PROTOCOL, "--preset", "dqfd", "--prefill", "lqr", "--lr", "0.0007"],
    "ddqn-hc": ["ddqn-hc", *DDQN_PROTOCOL, "--prefill-episodes", "3", "--teacher-option", "episodes=10"],
    "jsrl": ["ddqn", *DDQN_PROTOCOL, "--preset", "jsrl", "--prefill", "lqr"],
}


def _study_runs(tmp_path: Path) -> dict[str, AgentRun]:
    spec = load_study(write_study(tmp_path, STUDY, "same-run"))
    out = {}
    for run in expand(spec):
        ctx = RunContext({**run.config, "run_id": run.run_id}, tmp_path / run.run_id)
        out[run.method] = (hill_climbing_run if run.method == "hc" else ddqn_run)(ctx)
    return out


def _cli_run(argv: list[str]) -> AgentRun:
    return build(build_parser().parse_args(["train", *argv]))


@pytest.mark.parametrize("method", list(CLI))
def test_the_cli_and_a_study_build_the_same_run(tmp_path: Path, method: str) -> None:
    in_study = _study_runs(tmp_path)[method]
    on_cli = _cli_run(CLI[method])
    assert on_cli.config == in_study.config
    assert (on_cli.env_id, on_cli.env_kwargs) == (in_study.env_id, in_study.env_kwargs)
    assert on_cli.teacher_env_kwargs == in_study.teacher_env_kwargs == {"actuator_latency": 2}
    assert (on_cli.teacher, on_cli.teacher_options) == (in_study.teacher, in_study.teacher_options)
    cli_teacher, study_teacher = on_cli.make_teacher(0), in_study.make_teacher(0)
    if in_study.teacher is None:
        assert cli_teacher is None and study_teacher is None
        return
    assert cli_teacher is not None and study_teacher is not None
    assert cli_teacher.env_steps == study_teacher.env_steps  # the steps charged to the learner
    assert cli_teacher.training == study_teacher.training
    if in_study.teacher == "hill-climbing":
        assert cli_teacher.env_steps > 0
        assert np.array_equal(cli_teacher.policy.weights, study_teacher.policy.weights)


def test_the_preset_is_the_base_and_the_keys_override_it() -> None:
    dqfd = preset_config("dqfd")
    merged = merge_preset("dqfd", {"lr": 0.5}, leave_out=("stop_on_solved",))
    assert merged["lr"] == 0.5 and merged["pretrain_steps"] == dqfd["pretrain_steps"]
    assert "stop_on_solved" not in merged
    run = build_run("ddqn", preset="dqfd", options={"lr": 0.5}, teacher="lqr")
    assert run.config.prefill_episodes == dqfd["prefill_episodes"] and run.preset == "dqfd"


def test_the_cli_prefills_its_default_only_where_nothing_else_says() -> None:
    assert _cli_run(["ddqn", "--prefill", "lqr"]).config.prefill_episodes == DEFAULT_PREFILL_EPISODES
    assert _cli_run(["ddqn", "--prefill", "lqr", "--prefill-episodes", "2"]).config.prefill_episodes == 2
    jsrl = _cli_run(["ddqn", "--preset", "jsrl", "--prefill", "lqr"])
    assert jsrl.config.prefill_episodes == 0 and jsrl.config.uses_teacher  # the preset's 0: guided only
    with pytest.raises(RunSpecError, match="is unused"):  # a study has no default
        build_run("ddqn", teacher="lqr")


@pytest.mark.parametrize(
    ("kwargs", "key", "cli_text"),
    [
        ({"trainer": "hill-climbing", "teacher": "lqr"}, "teacher", "--prefill: hill-climbing has no replay"),
        ({"trainer": "hill-climbing", "preset": "fast-reach"}, "preset", "--preset: the presets are DDQN's"),
        ({"trainer": "ddqn", "preset": "nope"}, "preset", "--preset: unknown preset 'nope'"),
        (
            {"trainer": "ddqn", "preset": "jsrl"},
            "teacher",
            "--preset jsrl: needs a teacher (--prefill TEACHER",
        ),
        ({"trainer": "ddqn", "options": {"guided_steps": 5}}, "teacher", "--guided-steps: needs a teacher"),
        (
            {"trainer": "ddqn", "teacher_options": {"q": 1}},
            "teacher_options",
            "--teacher-option: given without",
        ),
        (
            {"trainer": "ddqn", "teacher": "nosuch", "options": {"prefill_episodes": 1}},
            "teacher",
            "--prefill: unknown policy 'nosuch'",
        ),
        ({"trainer": "hill-climbing", "options": {"lr": 0.1}}, "lr", "--lr: not an option of hill-climbing"),
        ({"trainer": "hill-climbing", "shaping": "barrier"}, "shaping", "--shaping: hill climbing scores"),
        (
            {"trainer": "ddqn", "shaping_options": {"scale": 2}},
            "shaping_options",
            "--shaping-option: given without",
        ),
        (
            {"trainer": "ddqn", "env_id": "CartPole-v1", "effects": {"actuator_latency": 2}},
            "env",
            "--env CartPole-v1: effect and --param flags need a cartpole_lab environment",
        ),
    ],
)
def test_each_rule_is_one_error_located_on_its_key(kwargs: dict, key: str, cli_text: str) -> None:
    trainer = kwargs.pop("trainer")
    with pytest.raises(RunSpecError) as in_study:
        build_run(trainer, **kwargs)
    assert in_study.value.key == key
    (error,) = in_study.value.validation_error().errors()
    assert error["loc"] == (key,)
    with pytest.raises(RunSpecError) as on_cli:
        build_run(trainer, **kwargs, spelling=CLI_FLAGS)
    assert str(on_cli.value).startswith(cli_text), str(on_cli.value)


def test_only_ddqn_takes_a_preset_a_teacher_and_a_shaping() -> None:
    takes = {
        name: [k for k in ("preset", "teacher", "shaping") if rules.takes(k)]
        for name, rules in TRAINERS.items()
    }
    assert takes == {"hill-climbing": [], "ddqn": ["preset", "teacher", "shaping"]}
