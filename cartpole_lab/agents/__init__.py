"""Learning agents: hill climbing, Double DQN, and teacher-assisted DDQN (the hybrids).

Importing this package is cheap (numpy only); the torch-based trainers load on first use
(``load_policy("models/NAME")`` finds the loaders of :mod:`cartpole_lab.agents.io` through
:data:`cartpole_lab.policies.BUILTIN_MODEL_LOADERS`)::

    from cartpole_lab.agents import DDQNConfig, train_ddqn, train_ddqn_ensemble, save_model
    results = train_ddqn_ensemble(DDQNConfig(), seeds=range(10))
"""

from __future__ import annotations

import importlib
from typing import Any

from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
from cartpole_lab.agents.greedy import LinearPolicy, QNetworkPolicy
from cartpole_lab.agents.hill_climbing import train_hill_climbing
from cartpole_lab.agents.io import load_ddqn, load_linear, read_metadata, save_model
from cartpole_lab.agents.prefill import TeacherEpisodes, collect_teacher_episodes
from cartpole_lab.agents.results import EpisodeRecord, EvaluationRecord, TrainingResult
from cartpole_lab.agents.teachers import Teacher, make_teacher
from cartpole_lab.errors import TrainingDiverged

_LAZY = {
    "train_ddqn": "ddqn",
    "train_ddqn_ensemble": "ddqn",
    "ddqn_targets": "networks",
    "dqn_targets": "networks",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:  # lazy: keeps torch unloaded until DDQN is used
        return getattr(importlib.import_module(f"cartpole_lab.agents.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'cartpole_lab.agents' has no attribute {name!r}")


__all__ = [
    "DDQNConfig",
    "EpisodeRecord",
    "EvaluationRecord",
    "HillClimbingConfig",
    "LinearPolicy",
    "QNetworkPolicy",
    "Teacher",
    "TeacherEpisodes",
    "TrainingDiverged",
    "TrainingResult",
    "collect_teacher_episodes",
    "ddqn_targets",
    "dqn_targets",
    "load_ddqn",
    "load_linear",
    "make_teacher",
    "read_metadata",
    "save_model",
    "train_ddqn",
    "train_ddqn_ensemble",
    "train_hill_climbing",
]
