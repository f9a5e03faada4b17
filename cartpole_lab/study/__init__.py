"""Studies: declarative TOML specs expanded into runs, executed in parallel, recorded on disk.

::

    from cartpole_lab.study import load_study, run_study
    result = run_study(load_study("studies/baselines.toml", quick=True), jobs=2)

See ``docs/studies.md`` for the spec format, the runner's semantics and the records layout.
"""

from cartpole_lab.study.context import RunContext, TrainedAgent, Trainer
from cartpole_lab.study.expand import Run, config_hash, expand
from cartpole_lab.study.preflight import check_study
from cartpole_lab.study.runner import StudyResult, plan, run_study
from cartpole_lab.study.spec import StudySpec, StudySpecError, load_study, parse_study
from cartpole_lab.study.store import RunStatus, study_dir
from cartpole_lab.study.trainers import TrainerEntry, known_trainers, register_trainer
from cartpole_lab.validation import validation_messages

__all__ = [
    "Run",
    "RunContext",
    "RunStatus",
    "StudyResult",
    "StudySpec",
    "StudySpecError",
    "TrainedAgent",
    "Trainer",
    "TrainerEntry",
    "check_study",
    "config_hash",
    "expand",
    "known_trainers",
    "load_study",
    "parse_study",
    "plan",
    "register_trainer",
    "run_study",
    "study_dir",
    "validation_messages",
]
