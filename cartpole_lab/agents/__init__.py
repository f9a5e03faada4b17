"""Learning agents: hill climbing, Double DQN, and teacher-assisted DDQN (the hybrids).

Importing this package is cheap (numpy only) and registers the saved-model loaders, so
``load_policy("models/NAME")`` works; the torch-based trainers load on first use::

    from cartpole_lab.agents import DDQNConfig, train_ddqn, train_ddqn_ensemble, save_model
    results = train_ddqn_ensemble(DDQNConfig(), seeds=range(10))
"""

from __future__ import annotations

from typing import Any

from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
from cartpole_lab.agents.greedy import LinearPolicy, QNetworkPolicy
from cartpole_lab.agents.hill_climbing import train_hill_climbing
from cartpole_lab.agents.io import load_ddqn, load_linear, read_metadata, save_model
from cartpole_lab.agents.prefill import TeacherEpisodes, collect_teacher_episodes
from cartpole_lab.agents.records import EpisodeRecord, EvaluationRecord, TrainingDiverged, TrainingResult
from cartpole_lab.policies import register_model_loader

register_model_loader("ddqn", load_ddqn)
register_model_loader("hill-climbing", load_linear)

_LAZY = {"train_ddqn", "train_ddqn_ensemble", "ddqn_targets", "dqn_targets"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:  # torch is imported only when DDQN is used
        from cartpole_lab.agents import ddqn

        return getattr(ddqn, name)
    raise AttributeError(f"module 'cartpole_lab.agents' has no attribute {name!r}")


__all__ = [
    "DDQNConfig",
    "EpisodeRecord",
    "EvaluationRecord",
    "HillClimbingConfig",
    "LinearPolicy",
    "QNetworkPolicy",
    "TeacherEpisodes",
    "TrainingDiverged",
    "TrainingResult",
    "collect_teacher_episodes",
    "ddqn_targets",
    "dqn_targets",
    "load_ddqn",
    "load_linear",
    "read_metadata",
    "save_model",
    "train_ddqn",
    "train_ddqn_ensemble",
    "train_hill_climbing",
]
