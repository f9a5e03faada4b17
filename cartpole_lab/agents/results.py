"""What training emits: one record per training episode, one per greedy evaluation, and the result."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from cartpole_lab.controllers.base import Policy
from cartpole_lab.errors import TrainingDiverged as TrainingDiverged  # re-exported (one class everywhere)


@dataclass(frozen=True)
class EpisodeRecord:
    """One training episode of one seed.

    Attributes
    ----------
    episode : int
        1-based training episode (teacher prefill episodes are not counted here).
    env_steps : int
        Environment steps so far *including* teacher steps (prefill, guided starts): the fair
        sample count of a hybrid.
    teacher_steps : int
        Of those, steps in which the teacher acted.
    episode_return : float
        Sum of the environment's original reward (``info["original_reward"]`` when a shaping
        wrapper provides it).
    length : int
        Steps of this episode.
    terminated, truncated : bool
        How it ended (truncated: time limit).
    epsilon : float or None
        Exploration rate in force at the episode's last step (``None`` for hill climbing).
    mean_loss : float or None
        Mean value loss of this episode's gradient steps (``None``: no gradient step).
    wall_seconds : float
        Wall-clock seconds since training began.
    guided_horizon : int or None
        DDQN with a guided start (``guided_steps > 0``): the steps the teacher was to act at the
        start of this episode (the jump-start curriculum's horizon); ``None`` otherwise.
    interventions : int or None
        Training behind a safety filter (``safety=`` env option, docs/safety.md): the steps of
        this episode whose action the filter changed; ``None`` without a filter (and with
        ``filter = "none"``, which only measures).
    track_violations, angle_violations, force_violations : int or None
        Training with a safety wrapper (a filter, or ``filter = "none"``): the steps of this
        episode whose true state left the track / the angle limit, or whose applied force
        exceeded the limit; ``None`` without one.
    """

    episode: int
    env_steps: int
    teacher_steps: int
    episode_return: float
    length: int
    terminated: bool
    truncated: bool
    epsilon: float | None
    mean_loss: float | None
    wall_seconds: float
    guided_horizon: int | None = None
    interventions: int | None = None
    track_violations: int | None = None
    angle_violations: int | None = None
    force_violations: int | None = None

    kind = "episode"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (with ``"kind": "episode"``; the optional fields only when set)."""
        out = {"kind": self.kind, **dataclasses.asdict(self)}
        for key in OPTIONAL_EPISODE_FIELDS:
            if out[key] is None:
                del out[key]
        return out

    def safety_columns(self) -> dict[str, int]:
        """The safety counts that are set (``interventions``, ``*_violations``), by name."""
        return {
            key: value for key in OPTIONAL_EPISODE_FIELDS[1:] if (value := getattr(self, key)) is not None
        }


OPTIONAL_EPISODE_FIELDS = (
    "guided_horizon",
    "interventions",
    "track_violations",
    "angle_violations",
    "force_violations",
)
"""Fields of :class:`EpisodeRecord` written only when set (the records of other runs stay as they were)."""


_FLOAT_STATISTICS = ("mean_return", "std_return", "min_return", "max_return", "mean_length")
"""The statistics of ``EvaluationResult.summary()`` an :class:`EvaluationRecord` keeps as floats."""


@dataclass(frozen=True)
class EvaluationRecord:
    """A greedy evaluation (``cartpole_lab.evaluate``) after ``episode`` training episodes.

    Attributes
    ----------
    episode : int
        Training episodes before it; 0 for the evaluation made before the first own environment
        step (after any teacher prefill and pretraining, when ``eval_every > 0``).
    env_steps : int
        Environment steps so far, teacher steps included.
    teacher_steps : int
        Of those, the teacher's (prefill, guided starts, charged teacher training): own steps are
        ``env_steps - teacher_steps``.
    mean_return, std_return, min_return, max_return : float
        Statistics of the greedy returns (original reward).
    episodes, seed : int
        Evaluation episodes; episode ``i`` is reset with seed ``seed + i``.
    wall_seconds : float
        Wall-clock seconds since training began.
    mean_length : float
        Mean length of the evaluation episodes (steps).
    eval_env_steps : int
        Environment steps the evaluation itself spent, all its episodes together: what a rig
        pays for selection evaluations (not counted in ``env_steps``, which is training's).
    mean_abs_force : float or None
        Mean ``|F|`` per step (N) of the greedy episodes, recorded by the learners of a
        continuous action space (SB3 SAC, TD3, PPO on ``balance-continuous`` ...); ``None``
        (and no column) otherwise.
    """

    episode: int
    env_steps: int
    teacher_steps: int
    mean_return: float
    std_return: float
    min_return: float
    max_return: float
    episodes: int
    seed: int
    wall_seconds: float
    mean_length: float = math.nan
    eval_env_steps: int = 0
    mean_abs_force: float | None = None

    kind = "evaluation"

    @classmethod
    def of(
        cls, result: Any, *, episode: int, env_steps: int, teacher_steps: int, wall_seconds: float
    ) -> EvaluationRecord:
        """The record of an :class:`~cartpole_lab.evaluation.EvaluationResult` made during training.

        Its statistics are the result's own (``EvaluationResult.summary()``, as a study's
        ``RunContext.evaluate`` records them): nothing is computed twice.
        """
        summary = result.summary()
        return cls(
            episode=int(episode),
            env_steps=int(env_steps),
            teacher_steps=int(teacher_steps),
            **{key: float(summary[key]) for key in _FLOAT_STATISTICS},
            episodes=int(summary["episodes"]),
            seed=int(summary["seed"]),
            wall_seconds=float(wall_seconds),
            eval_env_steps=int(summary["steps"]),
        )

    def statistics(self) -> dict[str, Any]:
        """Every field but where it was made (``episode``, ``env_steps``), by name: a study's
        ``record_evaluation(episode, env_steps, **record.statistics())``; ``mean_abs_force`` only when set."""
        return {k: v for k, v in self._fields().items() if k not in ("episode", "env_steps")}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (with ``"kind": "evaluation"``; ``mean_abs_force`` only when set)."""
        return {"kind": self.kind, **self._fields()}

    def _fields(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        if out["mean_abs_force"] is None:
            del out["mean_abs_force"]
        return out


Record = EpisodeRecord | EvaluationRecord
Callback = Callable[[int, Record], None]
"""``callback(seed, record)``: called for every record as it is made (progress bars, study logs)."""


@dataclass
class TrainingResult:
    """Everything one seed's training produced.

    Attributes
    ----------
    method : str
        ``"hill-climbing"`` or ``"ddqn"``.
    seed : int
        The run's seed.
    config : dict
        The hyper-parameters (``Config.to_dict()``).
    env_id : str
        Training environment; ``env_kwargs`` its keyword arguments.
    policy : Policy
        The trained greedy policy, last checkpoint (can be saved with
        :func:`cartpole_lab.agents.save_model`).
    episodes : list of EpisodeRecord
    evaluations : list of EvaluationRecord
    best_policy : Policy or None
        The best checkpoint: the policy of the greedy evaluation with the highest mean return (the
        first one reached wins ties, as Stable-Baselines3's ``EvalCallback``); ``None`` when no
        evaluation ran. It is selected on the evaluation episodes, so score it on other ones.
    best_evaluation : EvaluationRecord or None
        That evaluation.
    teacher : str or None
        Name of the teacher, for hybrids.
    solved_at_episode : int or None
        First episode at which the "solved" criterion held.
    failed : str or None
        Why training stopped early with an error (``on_divergence="record"``), else ``None``.
    wall_seconds : float
        Wall-clock seconds of training.
    frozen_at_episode, frozen_at_env_steps : int or None
        DDQN's ``freeze_after``: the episode and environment steps of the greedy evaluation after
        which the seed took no more gradient steps; ``None``: it never froze.
    """

    method: str
    seed: int
    config: dict[str, Any]
    env_id: str
    env_kwargs: dict[str, Any]
    policy: Policy
    episodes: list[EpisodeRecord] = field(default_factory=list)
    evaluations: list[EvaluationRecord] = field(default_factory=list)
    best_policy: Policy | None = None
    best_evaluation: EvaluationRecord | None = None
    teacher: str | None = None
    solved_at_episode: int | None = None
    failed: str | None = None
    wall_seconds: float = 0.0
    frozen_at_episode: int | None = None
    frozen_at_env_steps: int | None = None

    @property
    def returns(self) -> list[float]:
        """Training-episode returns (original reward)."""
        return [r.episode_return for r in self.episodes]

    def _last(self) -> EpisodeRecord | EvaluationRecord | None:
        """The latest record (an evaluation only when no episode was trained: a spent budget)."""
        if self.episodes:
            return self.episodes[-1]
        return self.evaluations[-1] if self.evaluations else None

    @property
    def env_steps(self) -> int:
        """Environment steps taken, teacher steps included."""
        last = self._last()
        return last.env_steps if last is not None else 0

    @property
    def teacher_steps(self) -> int:
        """Of those, the teacher's."""
        last = self._last()
        return last.teacher_steps if last is not None else 0

    def steps_to_threshold(self, threshold: float = 475.0) -> int | None:
        """Environment steps at the first greedy evaluation whose mean return reached ``threshold``."""
        for ev in self.evaluations:
            if ev.mean_return >= threshold:
                return ev.env_steps
        return None

    def summary(self) -> dict[str, Any]:
        """Short JSON-ready summary (saved in the model's metadata)."""
        last = self.evaluations[-1] if self.evaluations else None
        best = self.best_evaluation
        returns = self.returns
        tail = returns[-100:]
        frozen = (
            {"frozen_at_episode": self.frozen_at_episode, "frozen_at_env_steps": self.frozen_at_env_steps}
            if self.config.get(
                "freeze_after"
            )  # only for runs that can freeze: others' summaries stay as they were
            else {}
        )
        return {
            "episodes": len(self.episodes),
            "env_steps": self.env_steps,
            "teacher_steps": self.teacher_steps,
            "solved_at_episode": self.solved_at_episode,
            "mean_return_last_100": (sum(tail) / len(tail)) if tail else None,
            "final_eval_mean_return": last.mean_return if last else None,
            "final_eval_episodes": last.episodes if last else None,
            "best_eval_mean_return": best.mean_return if best else None,
            "best_eval_episode": best.episode if best else None,
            "best_eval_env_steps": best.env_steps if best else None,
            "steps_to_475": self.steps_to_threshold(475.0),
            "failed": self.failed,
            "wall_seconds": self.wall_seconds,
            **frozen,
        }

    def records(self) -> list[dict[str, Any]]:
        """Episode and evaluation records, merged in the order they were made, as dicts."""
        items: list[Record] = [*self.episodes, *self.evaluations]
        items.sort(key=lambda r: (r.episode, 0 if r.kind == "episode" else 1))
        return [r.to_dict() for r in items]


def keeps_best(record: EvaluationRecord, best: EvaluationRecord | None) -> bool:
    """Whether ``record`` becomes the best checkpoint: its mean return is strictly above ``best``'s."""
    return best is None or record.mean_return > best.mean_return


def finite_or_none(value: float) -> float | None:
    """``value`` as a float, ``None`` for NaN (JSON has no NaN)."""
    return None if value is None or math.isnan(value) else float(value)
