"""One tuning trial: the seeds of a space trained together, judged by the space's objective.

The objective of a trial is an aggregate (IQM, median or mean; ``[objective] statistic``) over
the space's seeds of the per-seed score named by ``[objective] name``
(:mod:`cartpole_lab.tune.objectives`): by default ``auc``,
:func:`cartpole_lab.report.measures.normalised_auc`, the area under the greedy-evaluation curve
over the budget in environment steps, the teacher's charged, divided by ``budget * max_return``
(1: the maximum return from step 0), the report's own measure; or a keeping objective
(``last-half``, ``last``, ``reach-keep``, ``speed-keep``). Every ``report_every`` environment
steps (once every seed has an evaluation at or past that point) the aggregate of the score as if
the budget ended there goes to Optuna as an intermediate value, and a trial the pruner stops
raises ``optuna.TrialPruned`` from inside the training.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.agents.build import AgentRun
from cartpole_lab.agents.results import EvaluationRecord, TrainingDiverged, TrainingResult
from cartpole_lab.envs.registration import register_envs
from cartpole_lab.errors import ConfigError
from cartpole_lab.report.measures import GreedyCurve, normalised_auc, sample_efficiency, task_of
from cartpole_lab.report.stats import STATISTICS
from cartpole_lab.tune.objectives import intermediate_scores, seed_scores
from cartpole_lab.tune.space import TuneSpace, choice_label, choice_value


def suggest(trial: Any, space: TuneSpace) -> dict[str, Any]:
    """The trial's values of the space's parameters (``trial``: an ``optuna.Trial``)."""
    values: dict[str, Any] = {}
    for name, p in space.params.items():
        if p.type == "float":
            values[name] = trial.suggest_float(name, p.low, p.high, log=p.log, step=p.step)
        elif p.type == "int":
            step = int(p.step) if p.step is not None else 1
            values[name] = trial.suggest_int(name, int(p.low), int(p.high), log=p.log, step=step)  # type: ignore[arg-type]
        else:
            label = trial.suggest_categorical(name, [choice_label(c) for c in p.choices or []])
            values[name] = choice_value(p, label)
    return values


def curve_of(records: list[EvaluationRecord]) -> GreedyCurve:
    """The greedy curve of one seed's evaluation records (the report's :class:`GreedyCurve`)."""
    steps = np.array([r.env_steps for r in records], dtype=float)
    teacher = np.array([r.teacher_steps for r in records], dtype=float)
    episodes = np.array([r.episode for r in records], dtype=float)
    means = np.array([r.mean_return for r in records], dtype=float)
    return GreedyCurve(steps, steps - teacher, episodes, means)


@dataclass
class _Progress:
    """Collects each seed's evaluations and reports the aggregate area so far at each checkpoint."""

    space: TuneSpace
    trial: Any
    max_return: float
    evaluations: dict[int, list[EvaluationRecord]] = field(default_factory=dict)
    next_checkpoint: int = 0

    def __post_init__(self) -> None:
        self.evaluations = {s: [] for s in self.space.seeds}
        self.next_checkpoint = min(self.space.report_every, self.space.budget)

    def aggregate(self, upto: float) -> float:
        """The statistic over seeds of the objective's score as if the budget ended at ``upto`` steps."""
        curves = [curve_of(ev) for ev in self.evaluations.values()]
        scores = intermediate_scores(self.space.objective.name, curves, upto, self.max_return)
        return aggregate(self.space, scores)

    def __call__(self, seed: int, record: object) -> None:
        if not isinstance(record, EvaluationRecord):
            return
        self.evaluations[seed].append(record)
        import optuna  # optuna: only tuning needs it

        reached = min((ev[-1].env_steps if ev else 0) for ev in self.evaluations.values())
        while self.next_checkpoint <= min(reached, self.space.budget):
            step = self.next_checkpoint
            self.trial.report(self.aggregate(step), step)
            if self.next_checkpoint >= self.space.budget:
                self.next_checkpoint = self.space.budget + 1
            else:
                self.next_checkpoint = min(step + self.space.report_every, self.space.budget)
            if self.trial.should_prune():
                raise optuna.TrialPruned(f"pruned at {step} environment steps")


def aggregate(space: TuneSpace, scores: list[float]) -> float:
    """The space's ``statistic`` over the seeds' scores (a trial's value)."""
    return float(STATISTICS[space.objective.statistic](np.asarray(scores, dtype=float)))


def trial_value(space: TuneSpace, records: list[list[EvaluationRecord]], max_return: float) -> float:
    """A trial's value from each seed's evaluation records: the statistic of the objective's scores."""
    curves = [curve_of(r) for r in records]
    return aggregate(space, seed_scores(space.objective.name, curves, space.budget, max_return))


class InvalidTrialParameters(ValueError):
    """The sampled parameters make no valid ``DDQNConfig`` (the trial fails; the tuning goes on)."""


def validation_summary(exc: ValueError) -> str:
    """One line naming what ``DDQNConfig`` refused."""
    return " ".join(str(exc).split())


def run_trial(trial: Any, space: TuneSpace) -> float:
    """Train the space's seeds with the trial's parameters; returns the objective.

    Records on the trial (user attributes): the objective's name (``objective``) and each seed's
    score (``scores``), each seed's normalised area (``auc``), last-evaluation return
    (``last_return``), greedy environment steps to the task's threshold (``steps_to_threshold``,
    ``None``: never) and the wall seconds.

    Raises
    ------
    optuna.TrialPruned
        The pruner stopped the trial.
    TrainingDiverged
        A seed's loss became NaN/inf (the trial then fails; the tuning goes on).
    InvalidTrialParameters
        The sampled combination is not a valid config (the trial fails; the tuning goes on).
    """
    register_envs()
    start = time.perf_counter()
    params = suggest(trial, space)
    try:
        config = space.base_config(**params)
    except ValueError as exc:  # e.g. learning_starts < batch_size: a combination DDQNConfig refuses
        raise InvalidTrialParameters(validation_summary(exc)) from None
    task = task_of(space.env)
    if not math.isfinite(task.max_return):
        raise ConfigError(f"env {space.env!r}: no maximum return (max_episode_steps) to normalise by")
    agent_run = AgentRun(
        "ddqn",
        config,
        env_id=space.env,
        env_kwargs=dict(space.env_options),
        teacher_env_kwargs=dict(space.env_options),
        teacher=space.teacher,
        teacher_options=dict(space.teacher_options),
    )
    teachers = [agent_run.make_teacher(seed) for seed in space.seeds]  # a trained one's steps are charged
    progress = _Progress(space, trial, task.max_return)
    results: list[TrainingResult] = agent_run.train(space.seeds, teachers=teachers, callback=progress)
    failed = [f"seed {r.seed}: {r.failed}" for r in results if r.failed]
    if failed:
        raise TrainingDiverged("; ".join(failed))
    curves = [curve_of(r.evaluations) for r in results]
    aucs = [normalised_auc(c, space.budget, task.max_return) for c in curves]
    scores = seed_scores(space.objective.name, curves, space.budget, task.max_return)
    solves = [sample_efficiency(c, task.threshold).steps for c in curves]
    trial.set_user_attr("objective", space.objective.name)
    trial.set_user_attr("scores", [round(x, 6) for x in scores])
    trial.set_user_attr("auc", [round(a, 6) for a in aucs])
    trial.set_user_attr("last_return", [float(c.mean_return[-1]) if c.size else None for c in curves])
    trial.set_user_attr("steps_to_threshold", [int(s) if math.isfinite(s) else None for s in solves])
    trial.set_user_attr("wall_seconds", round(time.perf_counter() - start, 3))
    value = aggregate(space, scores)
    if not math.isfinite(value):
        raise TrainingDiverged(f"objective is {value} (an evaluation curve ended before the budget)")
    return value
