"""The registries as static tables of entry points, one divergence exception, one teacher helper,
and one validation of the agents' configs (the same wording in the CLI and in a study)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from cartpole_lab import errors, study
from cartpole_lab.agents import DDQNConfig, HillClimbingConfig, TrainingDiverged, make_teacher
from cartpole_lab.cli import main
from cartpole_lab.entry_points import is_entry_point, resolve
from cartpole_lab.policies import BUILTIN_MODEL_LOADERS, BUILTIN_POLICIES, known_policies
from cartpole_lab.study import known_trainers
from cartpole_lab.study.agent_trainers import OWNED, validate_ddqn
from cartpole_lab.study.trainers import BUILTIN_TRAINERS, TrainerEntry, get_trainer
from cartpole_lab.validation import validation_messages

ROOT = Path(__file__).resolve().parents[1]


def test_every_builtin_entry_point_resolves_to_what_its_table_says():
    for entry in BUILTIN_POLICIES.values():
        assert callable(resolve(entry.factory)), entry.name
    for loader in BUILTIN_MODEL_LOADERS.values():
        assert callable(resolve(loader))
    for name, entry_point in BUILTIN_TRAINERS.items():
        entry = resolve(entry_point)
        assert isinstance(entry, TrainerEntry) and entry.name == name
        assert get_trainer(name) is entry
    assert set(BUILTIN_POLICIES) <= set(known_policies())
    assert set(BUILTIN_TRAINERS) <= set(known_trainers())


def test_entry_points_refuse_what_is_not_one():
    assert is_entry_point("a.b:c") and not is_entry_point("a.b") and not is_entry_point(":c")
    with pytest.raises(ValueError, match=r"package\.module:attribute"):
        resolve("cartpole_lab.policies")
    with pytest.raises(AttributeError):
        resolve("cartpole_lab.policies:no_such_name")
    with pytest.raises(ValueError, match="cannot be imported"):
        get_trainer("cartpole_lab.nowhere:train", allow_import=True)
    with pytest.raises(ValueError, match="--allow-import"):  # a module path is refused unless allowed
        get_trainer("cartpole_lab.nowhere:train")


@pytest.mark.slow
def test_names_and_saved_models_load_without_importing_anything_first(tmp_path: Path):
    # A fresh interpreter: no module is imported for its registering side effects beforehand.
    code = """
import sys
from cartpole_lab.policies import load_policy
from cartpole_lab.study.trainers import known_trainers
assert known_trainers() == ["ddqn", "hill-climbing"], known_trainers()
assert "cartpole_lab.agents" not in sys.modules  # listing names imports none of them
assert "cartpole_lab.study.agent_trainers" not in sys.modules
print(type(load_policy("lqr-continuous", action="continuous")).__name__)
print(type(load_policy(sys.argv[1])).__name__)
assert "torch" not in sys.modules
"""
    model = ROOT / "models"
    saved = next(p for p in sorted(model.iterdir()) if (p / "metadata.json").is_file())
    out = subprocess.run(
        [sys.executable, "-c", code, str(saved)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
        check=False,
    )
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.split()
    assert first == "ContinuousForcePolicy"
    assert second in ("QNetworkPolicy", "LinearPolicy", "HistoryPolicy")  # the first model may have a history


def test_one_divergence_exception():
    assert TrainingDiverged is errors.TrainingDiverged
    assert not hasattr(study, "NonFiniteLossError")  # the 0.1.0 alias is gone: one name, one class
    assert issubclass(TrainingDiverged, ArithmeticError)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"loss": "l1"}, "loss"),
        ({"target": {"update": "sometimes"}}, "target.update"),  # a family's key, on its nested path
        ({"epsilon_schedule": "minute"}, "epsilon_schedule"),
        ({"device": "tpu"}, "device"),
        ({"on_divergence": "ignore"}, "on_divergence"),
        ({"buffer_size": 10}, "buffer_size"),  # a check across fields, on its field
        ({"lr": 0.0}, "lr"),
        ({"double": "no"}, "double"),
    ],
)
def test_a_bad_config_value_is_named_the_same_way_in_python_the_cli_and_a_study(options, field, capsys):
    with pytest.raises(ValidationError) as caught:
        DDQNConfig(**options)
    assert [e["loc"] for e in caught.value.errors()] == [tuple(field.split("."))]
    (line,) = validation_messages(caught.value, prefix="methods[1]")
    assert line.startswith(f"methods[1].{field}: expected")
    with pytest.raises(ValidationError) as in_study:
        validate_ddqn(options)
    if field not in OWNED:  # on_divergence is the runner's, not a study key
        assert validation_messages(in_study.value, prefix="methods[1]") == [line]
    if field in ("buffer_size", "lr"):  # the Literal fields are argparse choices on the CLI
        flag = "--" + field.replace("_", "-")
        code = main(["train", "ddqn", flag, str(options[field]), "--no-progress", "--out", "unused"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err == f"cartpole-lab: error: {flag}: {line.split(': ', 1)[1]}"


def test_configs_keep_their_constructors_defaults_and_round_trip():
    cfg = DDQNConfig.from_dict({"hidden": [32, 16], "loss": "huber"})
    assert cfg.hidden == (32, 16) and cfg.loss == "huber"
    assert DDQNConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.replace(lr=5e-4).lr == 5e-4 and cfg.lr == DDQNConfig().lr
    with pytest.raises(ValueError, match="lr"):
        cfg.replace(lr=-1.0)
    with pytest.raises(ValueError, match="unknown field"):
        HillClimbingConfig.from_dict({"noise": 1})
    with pytest.raises(ValueError, match="min_noise"):
        HillClimbingConfig(min_noise=0.5, max_noise=0.1)


def test_make_teacher_trains_hill_climbing_with_its_options_and_charges_its_steps():
    teacher = make_teacher("hill-climbing", seed=3, env_id="CartPole-v1", options={"episodes": 4})
    assert teacher.training is not None and teacher.training["episodes"] == 4
    assert teacher.env_steps == teacher.training["env_steps"] > 0
    again = make_teacher("hill-climbing", seed=3, env_id="CartPole-v1", options={"episodes": 4})
    assert (again.policy.weights == teacher.policy.weights).all()  # from the seed only
    named = make_teacher("lqr", seed=0, env_id="CartPole-v1")
    assert named.env_steps == 0 and named.training is None and named.policy.act([0, 0, 0.05, 0]) == 1
    with pytest.raises(ValidationError, match="episodes"):
        make_teacher("hill-climbing", seed=0, env_id="CartPole-v1", options={"episodes": 0})


def test_the_cli_passes_teacher_options_to_its_teacher(tmp_path: Path, capsys):
    out = tmp_path / "m"
    argv = [
        *"train ddqn-hc --episodes 2 --prefill-episodes 1 --eval-every 0 --no-final-eval".split(),
        *"--teacher-option episodes=3 --no-progress --out".split(),
        str(out),
    ]
    assert main(argv) == 0
    capsys.readouterr()
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["teacher_training"]["episodes"] == 3
    assert meta["teacher_training"]["config"]["episodes"] == 3
    code = main([*argv[:-2], "--teacher-option", "episodez=1", "--out", str(tmp_path / "m2")])
    assert code == 2 and "episodez" in capsys.readouterr().err
