"""One validation, one wording: a bad physical parameter or effect option reads the same from Python,
the command line and a study file, and the study spec validates them with the real types."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import gymnasium as gym
import pytest
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

import cartpole_lab  # noqa: F401
from cartpole_lab.cli import main
from cartpole_lab.envs import Effects, RandomPushes, ScheduledPush
from cartpole_lab.model import CartPoleParams
from cartpole_lab.study import StudySpecError, load_study, parse_study
from cartpole_lab.validation import InvalidValueError, build, finite_number, worded_errors

STUDY = """
name = "demo"
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[variants]]
name = "nominal"
env = "cartpole_lab/Balance-v0"
"""

# (field, value in Python, the same on the command line, the same in TOML, what is expected)
BAD_PARAMS = [
    ("pole_half_length", -1.0, "-1.0", "-1.0", "expected a positive number, got -1.0"),
    ("pole_mass", math.nan, "nan", "nan", "expected a finite number, got nan"),
    ("dt", 0.0, "0.0", "0.0", "expected a positive number, got 0.0"),
    ("cart_friction", -0.5, "-0.5", "-0.5", "expected a non-negative number, got -0.5"),
    ("gravity", math.inf, "inf", "inf", "expected a finite number, got inf"),
    (
        "integrator",
        "leapfrog",
        "leapfrog",
        '"leapfrog"',
        "expected one of 'euler', 'semi-implicit' or 'rk4', got \"leapfrog\"",
    ),
]


def _study_problems(tmp_path: Path, text: str) -> list[str]:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(StudySpecError) as info:
        load_study(path)
    return info.value.problems


@pytest.mark.parametrize(
    ("field", "value", "cli", "toml", "expected"), BAD_PARAMS, ids=[b[0] for b in BAD_PARAMS]
)
def test_a_bad_physical_parameter_reads_the_same_from_python_cli_and_study(
    tmp_path: Path, capsys, field, value, cli, toml, expected
) -> None:
    with pytest.raises(InvalidValueError) as python:
        CartPoleParams(**{field: value})
    assert str(python.value) == f"CartPoleParams.{field}: {expected}"
    assert isinstance(python.value, ValueError) and python.value.problems == [str(python.value)]

    assert main(["linearize", "--param", f"{field}={cli}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"cartpole-lab: error: CartPoleParams.{field}: {expected}"

    for key in ("params", "design_params"):
        problems = _study_problems(tmp_path, STUDY + f"{key} = {{ {field} = {toml} }}\n")
        assert problems == [f"variants[0].{key}.{field}: {expected}"]

    with pytest.raises(InvalidValueError) as env_option:
        gym.make("cartpole_lab/Balance-v0", params={field: value})
    assert str(env_option.value) == f"params.{field}: {expected}"


def test_replace_from_dict_and_the_env_keywords_word_alike() -> None:
    expected = "CartPoleParams.pole_mass: expected a positive number, got -2.0"
    for make in (
        lambda: CartPoleParams().replace(pole_mass=-2.0),
        lambda: CartPoleParams.from_dict({"pole_mass": -2.0}),
        lambda: gym.make("cartpole_lab/Balance-v0", pole_mass=-2.0),
    ):
        with pytest.raises(InvalidValueError) as info:
            make()
        assert str(info.value) == expected
    with pytest.raises(InvalidValueError) as info:
        CartPoleParams.from_dict({"pole_lenght": 1.0})
    assert str(info.value) == "CartPoleParams.pole_lenght: unknown key"


@pytest.mark.parametrize(
    ("option", "value", "path", "expected"),
    [
        ("sensor_noise", [0, 0, -1, 0], "sensor_noise.theta", "expected a non-negative number, got -1"),
        (
            "pushes",
            [{"step": 2, "magnitude": 1.0, "target": "wheel"}],
            "pushes[0].target",
            "expected one of 'cart' or 'pole', got \"wheel\"",
        ),
        (
            "random_pushes",
            {"rate": 1.0, "magnitude": -1.0},
            "random_pushes.magnitude",
            "expected a non-negative number, got -1.0",
        ),
        ("randomize", {"pole_mass": [0.3, 0.1]}, "randomize.pole_mass", "low 0.3 is greater than high 0.1"),
        ("randomize_latency", [3, 1], "randomize_latency", "low 3 is greater than high 1"),
        ("force_limit", 0, "force_limit", "expected a positive number, got 0"),
    ],
)
def test_a_bad_effect_option_reads_the_same_from_python_env_and_study(option, value, path, expected) -> None:
    line = f"{path}: {expected}"
    with pytest.raises(InvalidValueError) as python:
        Effects(**{option: value})
    assert str(python.value) == line
    with pytest.raises(InvalidValueError) as env:
        gym.make("cartpole_lab/Balance-v0", **{option: value})
    assert str(env.value) == line
    with pytest.raises(InvalidValueError) as nested:
        gym.make("cartpole_lab/Balance-v0", effects={option: value})
    assert str(nested.value) == f"effects.{line}"
    variant = {"name": "v", "env": "cartpole_lab/Balance-v0", "options": {option: value}}
    spec = {"name": "x", "methods": [{"name": "lqr", "kind": "controller", "policy": "lqr"}]}
    with pytest.raises(StudySpecError) as study:
        parse_study({**spec, "variants": [variant]})
    assert study.value.problems == [f"variants[0].options.{line}"]


def test_a_bad_effect_flag_on_the_command_line_names_the_option(capsys) -> None:
    argv = ["eval", "lqr", "--env", "balance", "--episodes", "2", "--sensor-noise", "0,0,-1,0"]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == (
        "cartpole-lab: error: sensor_noise.theta: expected a non-negative number, got -1.0"
    )


def test_the_push_types_word_their_option() -> None:
    with pytest.raises(InvalidValueError, match=r"^pushes\.step: expected a non-negative integer, got 1\.5$"):
        ScheduledPush(step=1.5, magnitude=1.0)  # type: ignore[arg-type]
    with pytest.raises(InvalidValueError, match=r"^random_pushes\.rate: expected a finite number, got nan$"):
        RandomPushes(rate=math.nan, magnitude=1.0)


def test_the_types_are_pydantic_dataclasses_that_keep_their_behaviour() -> None:
    params = CartPoleParams(pole_mass=1)
    assert isinstance(params.pole_mass, float) and params == CartPoleParams(pole_mass=1.0)
    assert hash(params) == hash(CartPoleParams(pole_mass=1.0)) and dataclasses.is_dataclass(params)
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.pole_mass = 0.2  # type: ignore[misc]
    effects = Effects(pushes=[{"step": 5, "magnitude": 1}, ScheduledPush(step=2, magnitude=-1.0)])
    assert [push.step for push in effects.pushes] == [2, 5]  # sorted by step
    assert Effects.from_dict(effects.to_dict()) == effects
    assert Effects(sensor_noise=0.1).sensor_noise == (0.1, 0.1, 0.1, 0.1)
    assert Effects(sensor_noise={"theta": 0.2}).sensor_noise == (0.0, 0.0, 0.2, 0.0)
    assert list(Effects(randomize={"pole_mass": (0.1, 0.2), "cart_mass": (1, 2)}).randomize) == [
        "cart_mass",
        "pole_mass",
    ]  # sorted by name: the order of the draws


def _violations() -> list[tuple[str, float, str]]:
    """For every constrained field of CartPoleParams, a value its constraint refuses."""
    out = []
    for name, info in CartPoleParams.__pydantic_fields__.items():
        for constraint in info.metadata:
            if getattr(constraint, "gt", None) is not None:
                out.append((name, float(constraint.gt), "expected a positive number, got 0.0"))
            if getattr(constraint, "ge", None) is not None:
                out.append((name, float(constraint.ge) - 1.0, "expected a non-negative number, got -1.0"))
    return out


def test_the_study_spec_validates_params_with_cartpole_params_itself() -> None:
    from cartpole_lab.study.spec import EnvSpec

    for key in ("params", "design_params"):
        assert EnvSpec.model_fields[key].annotation == CartPoleParams | None


@pytest.mark.parametrize(("field", "value", "expected"), _violations(), ids=[v[0] for v in _violations()])
def test_each_constraint_of_cartpole_params_applies_to_study_files(field, value, expected) -> None:
    """Generated from the type's own constraints: a field or a constraint added to CartPoleParams
    is checked in study files with no change to the spec (there is no copy of the fields to update)."""
    spec = {"name": "x", "methods": [{"name": "lqr", "kind": "controller", "policy": "lqr"}]}
    with pytest.raises(StudySpecError) as study:
        parse_study({**spec, "variants": [{"name": "v", "params": {field: value}}]})
    assert study.value.problems == [f"variants[0].params.{field}: {expected}"]
    with pytest.raises(InvalidValueError) as python:
        CartPoleParams(**{field: value})
    assert str(python.value) == f"CartPoleParams.{field}: {expected}"


def test_every_numeric_parameter_is_constrained() -> None:
    numeric = [f.name for f in dataclasses.fields(CartPoleParams) if f.name != "integrator"]
    assert sorted({field for field, _, _ in _violations()}) == sorted(numeric)


def test_worded_errors_and_build_on_a_new_type() -> None:
    @worded_errors("Gains")
    @dataclass(frozen=True, config=ConfigDict(extra="forbid"))
    class Gains:
        k: float = Field(default=1.0, gt=0, allow_inf_nan=False)

    assert Gains().k == 1.0
    with pytest.raises(InvalidValueError, match=r"^Gains\.k: expected a positive number, got -1$"):
        Gains(k=-1)
    with pytest.raises(InvalidValueError, match=r"^gains\.k: expected a positive number, got 0$"):
        build(Gains, {"k": 0}, "gains")
    with pytest.raises(InvalidValueError, match=r"^gains\.q: unknown key$"):
        build(Gains, {"q": 0}, "gains")


@pytest.mark.parametrize(
    ("text", "message"),
    [("inf", '--lr: expected a finite number, got "inf"'), ("x", '--lr: expected a number, got "x"')],
)
def test_the_one_finite_number_check(text, message) -> None:
    assert finite_number("1e-3") == 0.001 and finite_number(2) == 2.0
    with pytest.raises(InvalidValueError) as info:
        finite_number(text, "--lr")
    assert str(info.value) == message
    with pytest.raises(InvalidValueError, match=r"^--fps: expected a finite number, got nan$"):
        finite_number(math.nan, "--fps")


@pytest.mark.parametrize(
    ("command", "message"),
    [
        ("train ddqn --episodes 2 --lr inf", 'argument --lr: expected a finite number, got "inf"'),
        (
            "eval lqr --env balance --force-limit nan --episodes 2",
            "--force-limit: expected a finite number, got nan",
        ),
        ("eval lqr --env balance --push 3:x --episodes 2", '--push: expected a number, got "x"'),
    ],
)
def test_the_command_line_numbers_share_the_check(capsys, command, message) -> None:
    assert main(command.split()) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
