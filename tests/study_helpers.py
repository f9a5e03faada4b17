"""Helpers of the study tests: a small study, written to a file."""

from __future__ import annotations

from pathlib import Path

from cartpole_lab.study.store import comparable_records

__all__ = ["MINI", "comparable_records", "write_study"]

MINI = """
name = "mini"
seeds = 2
[training]
episodes = 6
[evaluation]
every = 3
episodes = 3
final_episodes = 100
[[methods]]
name = "lqr"
kind = "controller"
policy = "lqr"
[[methods]]
name = "search"
kind = "agent"
trainer = "tests.study_plugins:RANDOM_SEARCH"
[[variants]]
name = "nominal"
"""


def write_study(directory: Path, text: str = MINI, name: str = "mini") -> Path:
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path
