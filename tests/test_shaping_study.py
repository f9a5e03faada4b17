"""Shaping in studies: a variant's ``shaping`` table is checked by the preflight and reaches the env."""

from __future__ import annotations

from pathlib import Path

import pytest

from cartpole_lab.study import check_study, load_study
from cartpole_lab.study.environment import shaping_kwargs

STUDIES = Path(__file__).resolve().parent.parent / "studies"

SPEC = """
name = "demo"
seeds = 1
[[methods]]
name = "search"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
[[variants]]
name = "shaped"
env = "{env}"
shaping = {shaping}
"""


def _problems(tmp_path: Path, env: str, shaping: str) -> list[str]:
    path = tmp_path / "s.toml"
    path.write_text(SPEC.format(env=env, shaping=shaping))
    return check_study(load_study(path, allow_import=True))


def test_preflight_accepts_a_known_shaping(tmp_path: Path) -> None:
    assert _problems(tmp_path, "cartpole_lab/Balance-v0", '{ name = "lyapunov", scale = 0.5 }') == []
    assert _problems(tmp_path, "cartpole_lab/SwingUp-v0", '{ name = "energy" }') == []


@pytest.mark.parametrize(
    ("env", "shaping", "expected"),
    [
        (
            "cartpole_lab/Balance-v0",
            '{ name = "lyapunow" }',
            "variants[0].shaping: shaping: unknown name 'lyapunow'",
        ),
        (
            "cartpole_lab/Balance-v0",
            '{ name = "barrier", sharp = 2 }',
            "variants[0].shaping: shaping 'barrier': unknown",
        ),
        ("cartpole_lab/Balance-v0", "{ scale = 2 }", "variants[0].shaping: shaping: options (scale) without"),
        ("CartPole-v1", '{ name = "barrier" }', "variants[0].shaping: env 'CartPole-v1' takes no shaping"),
    ],
)
def test_preflight_names_a_bad_shaping(tmp_path: Path, env: str, shaping: str, expected: str) -> None:
    problems = _problems(tmp_path, env, shaping)
    assert len(problems) == 1 and problems[0].startswith(expected), problems


def test_shaping_kwargs_take_the_learners_discount_unless_the_table_sets_one() -> None:
    assert shaping_kwargs({}) == {}
    assert shaping_kwargs({"name": "none"}, gamma=0.9) == {}
    assert shaping_kwargs({"name": "lyapunov"}, gamma=0.9) == {
        "shaping": "lyapunov",
        "shaping_options": {"gamma": 0.9},
    }
    assert shaping_kwargs({"name": "lyapunov", "gamma": 0.5}, gamma=0.9)["shaping_options"] == {"gamma": 0.5}


def test_the_shaping_study_has_no_shaping_problem() -> None:
    problems = check_study(load_study(STUDIES / "shaping.toml", allow_import=True))
    assert not [p for p in problems if ".shaping" in p], problems
