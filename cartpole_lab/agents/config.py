"""Typed hyper-parameters of the learning agents, with the project report's values as defaults.

Each ``*_defect`` style flag (``epsilon_decay_per_update``, ``truncation_as_terminal``,
``short_window_solved``, ``episodes_per_candidate=1``) reproduces one known defect of the report's
code (see ``docs/agents.md``); the defaults are the corrected behaviour.

Both configs are pydantic dataclasses: the field types (``Literal`` choices, ``Field``
constraints) and the few checks across fields are the one validation, run by the constructor,
``from_dict``, ``replace``, the CLI's flags and a study's preflight alike. A bad value raises
:class:`pydantic.ValidationError` (a ``ValueError``) whose errors carry the field's name as their
location; :func:`cartpole_lab.validation.validation_messages` words them as one line each.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Annotated, Any, Literal, Self, get_args

from pydantic import ConfigDict, Field, StrictBool, ValidationError, model_validator
from pydantic.dataclasses import dataclass
from pydantic_core import InitErrorDetails, PydanticCustomError

from cartpole_lab.agents.presets import merge_preset
from cartpole_lab.errors import ConfigError

PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(gt=0, le=1)]
"""A number in (0, 1]."""

Loss = Literal["mse", "huber"]
EpsilonSchedule = Literal["episode", "step"]
TargetUpdate = Literal["episode", "periodic", "soft"]
Device = Literal["auto", "cpu", "cuda"]
OnDivergence = Literal["raise", "record"]
LrSchedule = Literal["constant", "linear"]
GuidedSchedule = Literal["linear", "performance"]

EPSILON_SCHEDULES = get_args(EpsilonSchedule)
TARGET_UPDATES = get_args(TargetUpdate)
LR_SCHEDULES = get_args(LrSchedule)
GUIDED_SCHEDULES = get_args(GuidedSchedule)
LOSSES = get_args(Loss)

_PYDANTIC = ConfigDict(extra="forbid")


@dataclasses.dataclass(frozen=True)
class EvaluationConfig:
    """The greedy-evaluation knobs of a :class:`DDQNConfig` (``cfg.evaluation``), read as one family.

    Attributes
    ----------
    every, every_steps, episodes, final, seed, stop_threshold
        ``eval_every``, ``eval_every_steps``, ``eval_episodes``, ``final_eval``, ``eval_seed``,
        ``eval_stop_threshold`` (see :class:`DDQNConfig`).
    """

    every: int
    every_steps: int
    episodes: int
    final: bool
    seed: int
    stop_threshold: float | None

    @property
    def periodic(self) -> bool:
        """Whether evaluations run during training (``every`` or ``every_steps``; then at episode 0 too)."""
        return bool(self.every or self.every_steps)

    def due(self, episode: int, env_steps: int, next_step_eval: int) -> bool:
        """Whether the end of training episode ``episode`` is evaluated: a multiple of ``every``, or
        the first episode end at or past ``next_step_eval`` (:meth:`next_step_eval_after`)."""
        by_episodes = self.every > 0 and episode % self.every == 0
        return by_episodes or (self.every_steps > 0 and env_steps >= next_step_eval)

    def next_step_eval_after(self, env_steps: int) -> int:
        """The next multiple of ``every_steps`` after an evaluation at ``env_steps`` (0: off)."""
        return (env_steps // self.every_steps + 1) * self.every_steps if self.every_steps else 0

    def stops(self, mean_return: float) -> bool:
        """Whether an evaluation's mean return stops the seed (``stop_threshold``)."""
        return self.stop_threshold is not None and mean_return >= self.stop_threshold


@dataclasses.dataclass(frozen=True)
class TargetConfig:
    """The target-network knobs of a :class:`DDQNConfig` (``cfg.target``).

    Attributes
    ----------
    update, interval, tau
        ``target_update``, ``target_update_interval``, ``tau`` (see :class:`DDQNConfig`).
    """

    update: TargetUpdate
    interval: int
    tau: float


@dataclasses.dataclass(frozen=True)
class GuidanceConfig:
    """The guided-start (Jump-Start RL) knobs of a :class:`DDQNConfig` (``cfg.guidance``).

    Attributes
    ----------
    steps, schedule, episodes, stages, threshold
        ``guided_steps``, ``guided_schedule``, ``guided_episodes``, ``guided_stages``,
        ``guided_threshold`` (see :class:`DDQNConfig`).
    """

    steps: int
    schedule: GuidedSchedule
    episodes: int
    stages: int
    threshold: float


def _problem(cls: type, field: str, value: Any, expected: str) -> ValidationError:
    """A check across fields, reported on ``field`` (as pydantic reports its own checks)."""
    error = PydanticCustomError(
        "value_error", "expected {expected}, got {value}", {"expected": expected, "value": repr(value)}
    )
    return ValidationError.from_exception_data(
        cls.__name__, [InitErrorDetails(type=error, loc=(field,), input=value)]
    )


class _Config:
    """Shared helpers: ``to_dict``, ``from_dict`` (unknown keys are an error) and ``replace``."""

    @classmethod
    def field_names(cls) -> list[str]:
        """The config's fields, in order."""
        return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of the fields."""
        out = dataclasses.asdict(self)  # type: ignore[call-overload]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        """Build from a dict; a key that is not a field raises ``ValueError`` naming it."""
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown field(s) {', '.join(unknown)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True, config=_PYDANTIC)
class HillClimbingConfig(_Config):
    """Hill climbing on a linear policy ``argmax(obs @ W)`` with adaptive noise.

    Attributes
    ----------
    episodes : int
        Training-episode budget (report: 300). Each candidate costs ``episodes_per_candidate``.
    initial_noise : float
        Initial noise scale of the perturbation (report: 1e-2).
    min_noise, max_noise : float
        The noise is halved on improvement (not below ``min_noise``, 1e-3) and doubled otherwise
        (not above ``max_noise``, 2).
    episodes_per_candidate : int
        Episodes each candidate W is judged on (its mean return). Default 5: one CartPole episode
        of a linear policy is a noisy judge (a lucky start can make a poor W look perfect, and
        with the report's strict ``>`` a lucky 500 is never beaten). ``1`` reproduces the report
        (defect 5).
    solved_threshold : float
        Stop when the mean of the last ``solved_window`` episode returns reaches this (report: 180).
    solved_window : int
        Width of that mean (report: 100).
    short_window_solved : bool
        Reproduce defect 3: test the mean over the episodes so far even when fewer than
        ``solved_window`` exist.
    stop_on_solved : bool
        Stop once solved (report: yes); ``False`` trains the whole budget (the greedy curve,
        stability and best checkpoint then cover it).
    init_scale : float
        Standard deviation of the initial W (report: 1, ``randn``).
    eval_every, eval_episodes, eval_seed, final_eval
        Greedy evaluation of the best W, as for :class:`DDQNConfig` (default: only at the end);
        with ``eval_every > 0`` the initial W is evaluated at episode 0. The evaluated W with the
        highest mean return is the best checkpoint (``TrainingResult.best_policy``).
    """

    episodes: PositiveInt = 300
    initial_noise: PositiveFloat = 1e-2
    min_noise: PositiveFloat = 1e-3
    max_noise: PositiveFloat = 2.0
    episodes_per_candidate: PositiveInt = 5
    solved_threshold: float = 180.0
    solved_window: PositiveInt = 100
    short_window_solved: StrictBool = False
    stop_on_solved: StrictBool = True
    init_scale: PositiveFloat = 1.0
    eval_every: NonNegativeInt = 0
    eval_episodes: PositiveInt = 20
    eval_seed: int = 1_000_000
    final_eval: StrictBool = True

    @model_validator(mode="after")
    def _across_fields(self) -> HillClimbingConfig:
        if self.min_noise > self.max_noise:
            raise _problem(type(self), "min_noise", self.min_noise, "0 < min_noise <= max_noise")
        return self


@dataclass(frozen=True, config=_PYDANTIC)
class DDQNConfig(_Config):
    """Double DQN (van Hasselt et al. 2016), plain DQN, and their teacher-assisted variants.

    Defaults are the report's hyper-parameters with its defects fixed.

    Attributes
    ----------
    episodes : int
        Training-episode budget per seed (report: 300).
    max_env_steps : int or None
        Optional budget in environment steps (teacher steps included); stops the seed when reached.
    hidden : tuple of int
        Hidden layer widths (report: 64, 64), ReLU.
    lr : float
        Adam learning rate (report: 1e-3); the start of the schedule when ``lr_schedule="linear"``.
    lr_schedule : {"constant", "linear"}
        ``"constant"`` (report) or a linear decay from ``lr`` to ``lr_final`` over the seed's
        budget: its progress is ``env_steps / max_env_steps`` (teacher steps included) when
        ``max_env_steps`` is set, else ``episodes_done / episodes``; the learning rate stays at
        ``lr_final`` once the budget is spent (a seed stopped early never gets there).
    lr_final : float
        The learning rate at the end of a linear schedule (default 0, as SB3's linear schedules).
    grad_clip_norm : float or None
        Clip each seed's gradient to this global L2 norm (over all its parameters) before the Adam
        step, as ``torch.nn.utils.clip_grad_norm_`` (SB3's DQN: 10); ``None`` (report): no clipping.
    gamma : float
        Discount (report: 0.99).
    double : bool
        Double-DQN target ``r + gamma (1 - terminal) Q_target(s', argmax_a Q_online(s', a))``
        (default); ``False`` gives plain DQN's ``r + gamma (1 - terminal) max_a Q_target(s', a)``
        (Mnih et al. 2015: the target network both selects and evaluates the next action).
    buffer_size : int
        Replay memory capacity (report: 10,000).
    batch_size : int
        Minibatch size (report: 64).
    learning_starts : int or None
        Replay size before learning begins (report: one batch; ``None`` means ``batch_size``).
    train_freq : int
        Environment steps per gradient step (report: 1).
    loss : {"mse", "huber"}
        Value loss (report: MSE); Huber is smooth L1 with delta 1.
    epsilon_start, epsilon_min, epsilon_decay : float
        Epsilon-greedy schedule ``eps <- max(eps_min, eps * decay)`` (report: 1.0, 0.01, 0.995).
    epsilon_schedule : {"episode", "step"}
        Decay once per training episode (report's stated design) or once per environment step.
    epsilon_decay_per_update : bool
        Reproduce defect 1: decay on every gradient step instead (and, as the report's
        ``prefill_memory`` does through ``agent.step``, learn and decay during the prefill).
    truncation_as_terminal : bool
        Reproduce defect 2: store time-limit truncation as terminal, so the target does not
        bootstrap at the time limit.
    target_update : {"episode", "periodic", "soft"}
        Copy the online net into the target after each episode (report), every
        ``target_update_interval`` gradient steps, or Polyak-average with ``tau`` every step.
    target_update_interval : int
        Gradient steps between copies for ``"periodic"`` (pretraining updates count too).
    pretrain_target_interval : int or None
        Also copy the online net into the target every this many pretraining updates (DQfD's
        setting; with ``target_update="episode"`` the target never moves during pretraining
        otherwise); ``None`` (report): no extra copies.
    tau : float
        Polyak rate for ``"soft"``.
    solved_threshold, solved_window : float, int
        "Solved" when the mean training return over the last ``solved_window`` episodes reaches
        ``solved_threshold`` (report: 195 over 100).
    short_window_solved : bool
        Reproduce defect 3: judge solved on fewer than ``solved_window`` episodes.
    stop_on_solved : bool
        Stop a seed once solved (report: yes).
    eval_every : int
        Greedy evaluation every this many training episodes, and once at episode 0 (after any
        prefill and pretraining, before the first own step); 0: none of these (``final_eval``
        still applies). The evaluation with the highest mean return is kept as the best
        checkpoint (``TrainingResult.best_policy``). The episode-0 evaluation never stops a seed
        (``eval_stop_threshold`` is tested from the first training episode on).
    eval_every_steps : int
        Also a greedy evaluation at the first episode end after each multiple of this many
        environment steps (teacher steps included, so prefill, guided starts and a charged
        teacher's training count), and once at episode 0 as with ``eval_every``; 0 (report): off.
        With both set, an episode end that is due by either is evaluated once.
    eval_episodes : int
        Episodes per greedy evaluation.
    final_eval : bool
        Evaluate once more when a seed finishes (unless its last episode was just evaluated).
    eval_stop_threshold : float or None
        Stop a seed as soon as a greedy evaluation's mean return reaches this (e.g. 475 for a
        steps-to-threshold study); ``None``: never.
    eval_seed : int
        Greedy evaluation episode ``i`` uses seed ``eval_seed + i`` (the same episodes for every
        run, so methods are compared on the same starts).
    prefill_episodes : int
        Teacher episodes put into the replay memory before training (report: 50 with a teacher).
    demo_buffer : bool
        Keep the teacher's transitions permanently in a separate demo buffer (instead of the
        ordinary replay memory, where they are overwritten).
    demo_fraction : float
        Fraction of each batch drawn from the demo buffer (when it is used).
    pretrain_steps : int
        Gradient steps on the teacher's transitions alone before interaction (DQfD).
    margin_loss_weight : float
        Weight of the DQfD large-margin loss on demo transitions
        ``max_a [Q(s,a) + margin * (a != a_E)] - Q(s, a_E)`` (0: off).
    margin : float
        The margin of that loss (DQfD: 0.8).
    guided_steps : int
        Jump-start: the teacher acts for the first ``h`` steps of each training episode, ``h``
        starting at ``guided_steps`` (0: off) and shrinking as ``guided_schedule`` says.
    guided_schedule : {"linear", "performance"}
        ``"linear"``: ``h`` shrinks linearly to 0 over ``guided_episodes`` episodes. ``"performance"``
        (Jump-Start RL, Uchendu et al. 2023): ``h`` drops by ``guided_steps / guided_stages``
        each time a greedy evaluation of the learner reaches ``guided_threshold``, a curriculum
        on performance (needs ``eval_every`` or ``eval_every_steps``).
    guided_episodes : int
        Episodes over which the guided horizon shrinks to 0 (``"linear"``).
    guided_stages : int
        Steps of the ``"performance"`` curriculum from ``guided_steps`` to 0 (default 4).
    guided_threshold : float
        Greedy mean return that moves the ``"performance"`` curriculum one stage on (default
        475, Gymnasium CartPole-v1's ``reward_threshold``).
    device : str
        ``"auto"`` (CUDA when available), ``"cpu"`` or ``"cuda"``.
    num_threads : int or None
        ``torch.set_num_threads`` during training (default 1: these networks are too small for
        threads to pay, and studies run one process per core).
    on_divergence : {"raise", "record"}
        A NaN/inf loss raises :class:`TrainingDiverged` (default) or, in an ensemble, marks
        that seed failed and lets the others go on.
    """

    episodes: PositiveInt = 300
    max_env_steps: PositiveInt | None = None
    hidden: Annotated[tuple[PositiveInt, ...], Field(min_length=1)] = (64, 64)
    lr: PositiveFloat = 1e-3
    lr_schedule: LrSchedule = "constant"
    lr_final: NonNegativeFloat = 0.0
    grad_clip_norm: PositiveFloat | None = None
    gamma: Annotated[float, Field(ge=0, le=1)] = 0.99
    double: StrictBool = True
    buffer_size: PositiveInt = 10_000
    batch_size: PositiveInt = 64
    learning_starts: PositiveInt | None = None
    train_freq: PositiveInt = 1
    loss: Loss = "mse"
    epsilon_start: Annotated[float, Field(ge=0, le=1)] = 1.0
    epsilon_min: Annotated[float, Field(ge=0, le=1)] = 0.01
    epsilon_decay: Fraction = 0.995
    epsilon_schedule: EpsilonSchedule = "episode"
    epsilon_decay_per_update: StrictBool = False
    truncation_as_terminal: StrictBool = False
    target_update: TargetUpdate = "episode"
    target_update_interval: PositiveInt = 500
    tau: Fraction = 0.005
    pretrain_target_interval: PositiveInt | None = None
    solved_threshold: float = 195.0
    solved_window: PositiveInt = 100
    short_window_solved: StrictBool = False
    stop_on_solved: StrictBool = True
    eval_every: NonNegativeInt = 10
    eval_every_steps: NonNegativeInt = 0
    eval_episodes: PositiveInt = 20
    final_eval: StrictBool = True
    eval_seed: int = 1_000_000
    eval_stop_threshold: float | None = None
    prefill_episodes: NonNegativeInt = 0
    demo_buffer: StrictBool = False
    demo_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.25
    pretrain_steps: NonNegativeInt = 0
    margin_loss_weight: NonNegativeFloat = 0.0
    margin: float = 0.8
    guided_steps: NonNegativeInt = 0
    guided_schedule: GuidedSchedule = "linear"
    guided_episodes: PositiveInt = 100
    guided_stages: PositiveInt = 4
    guided_threshold: float = 475.0
    device: Device = "auto"
    num_threads: PositiveInt | None = 1
    on_divergence: OnDivergence = "raise"

    @model_validator(mode="after")
    def _across_fields(self) -> DDQNConfig:
        if self.buffer_size < self.batch_size:
            raise _problem(type(self), "buffer_size", self.buffer_size, "at least batch_size")
        if self.learning_starts is not None and self.learning_starts < self.batch_size:
            raise _problem(type(self), "learning_starts", self.learning_starts, "at least batch_size")
        if self.epsilon_min > self.epsilon_start:
            raise _problem(
                type(self), "epsilon_start", self.epsilon_start, "0 <= epsilon_min <= epsilon_start <= 1"
            )
        if self.guided_schedule == "performance" and self.guided_steps and not self.evaluation.periodic:
            expected = "'linear' without greedy evaluations (eval_every or eval_every_steps > 0)"
            raise _problem(type(self), "guided_schedule", self.guided_schedule, expected)
        if self.epsilon_decay_per_update and self.demo_buffer:
            expected = "False with demo_buffer (the seed report's prefill has no demo buffer)"
            raise _problem(type(self), "epsilon_decay_per_update", True, expected)
        return self

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> DDQNConfig:
        """The config of the preset ``name`` (see :mod:`cartpole_lab.agents.presets`), with ``overrides``.

        Raises
        ------
        ValueError
            Unknown preset (the message names the known ones), or a bad override
            (:class:`pydantic.ValidationError`).
        """
        return cls.from_dict(merge_preset(name, overrides))

    @functools.cached_property
    def evaluation(self) -> EvaluationConfig:
        """The ``eval_*`` family (and ``final_eval``) as one object."""
        return EvaluationConfig(
            self.eval_every, self.eval_every_steps, self.eval_episodes, self.final_eval, self.eval_seed,
            self.eval_stop_threshold,
        )  # fmt: skip

    @functools.cached_property
    def target(self) -> TargetConfig:
        """The ``target_*`` family (and ``tau``) as one object."""
        return TargetConfig(self.target_update, self.target_update_interval, self.tau)

    @functools.cached_property
    def guidance(self) -> GuidanceConfig:
        """The ``guided_*`` family as one object."""
        return GuidanceConfig(
            self.guided_steps, self.guided_schedule, self.guided_episodes, self.guided_stages,
            self.guided_threshold,
        )  # fmt: skip

    def lr_at(self, progress: float) -> float:
        """The learning rate at ``progress`` (the spent fraction of the budget, see ``lr_schedule``)."""
        if self.lr_schedule == "constant":
            return self.lr
        return self.lr + (self.lr_final - self.lr) * min(1.0, max(0.0, progress))

    @property
    def start_learning_at(self) -> int:
        """Replay size at which gradient steps begin."""
        return self.batch_size if self.learning_starts is None else self.learning_starts

    def progress(self, episodes_done: int, env_steps: int) -> float:
        """The spent fraction of a seed's budget: of ``max_env_steps`` when set, else of ``episodes``."""
        if self.max_env_steps is not None:
            return env_steps / self.max_env_steps
        return episodes_done / self.episodes

    def lr_of(self, episodes_done: int, env_steps: int) -> float:
        """The learning rate of a seed that has done ``episodes_done`` episodes and ``env_steps`` steps."""
        return self.lr_at(self.progress(episodes_done, env_steps))

    def budget_spent(self, episodes_done: int, env_steps: int) -> bool:
        """Whether a seed has spent its budget (``episodes``, or ``max_env_steps`` when set)."""
        over_steps = self.max_env_steps is not None and env_steps >= self.max_env_steps
        return episodes_done >= self.episodes or over_steps

    @property
    def uses_teacher(self) -> bool:
        """Whether any option needs a teacher policy."""
        return self.prefill_episodes > 0 or self.guided_steps > 0
