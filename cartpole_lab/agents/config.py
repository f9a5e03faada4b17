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
import typing
from collections.abc import Iterator, Mapping
from typing import Annotated, Any, Literal, Self, get_args

from pydantic import ConfigDict, Field, StrictBool, ValidationError, model_validator
from pydantic.dataclasses import dataclass
from pydantic_core import ArgsKwargs, InitErrorDetails, PydanticCustomError

from cartpole_lab.agents.flat_names import (
    FAMILIES,
    FLAT_NAMES,
    flat_name,
    flatten_names,
    nest_names,
    warn_flat_names,
)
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
ActingWeights = Literal["online", "target", "ema"]

EPSILON_SCHEDULES = get_args(EpsilonSchedule)
TARGET_UPDATES = get_args(TargetUpdate)
LR_SCHEDULES = get_args(LrSchedule)
GUIDED_SCHEDULES = get_args(GuidedSchedule)
LOSSES = get_args(Loss)
ACTING_WEIGHTS = get_args(ActingWeights)

REMEDY_DEFAULTS: dict[str, Any] = {
    "n_step": 1,
    "dueling": False,
    "terminal_reserve": 0.0,
    "terminal_fraction": 0.1,
    "acting_weights": "online",
    "acting_ema_decay": 0.995,
    "acting_behaviour": False,
    "freeze_after": 0,
    "freeze_threshold": 475.0,
    "demo_mirror": False,
}
"""The stability remedies of :class:`DDQNConfig` (issue 22) and their defaults (all off).
:meth:`DDQNConfig.to_dict` writes one only when it differs from its default, so the saved form
(a model's ``metadata.json``) of a run without them is the one of earlier releases."""

_PYDANTIC = ConfigDict(extra="forbid")


@dataclass(frozen=True, config=_PYDANTIC)
class EvaluationConfig:
    """The greedy-evaluation family of a :class:`DDQNConfig` (``cfg.evaluation``).

    Attributes
    ----------
    every : int
        Greedy evaluation every this many training episodes, and once at episode 0 (after any
        prefill and pretraining, before the first own step); 0: none of these (``final`` still
        applies). The evaluation with the highest mean return is kept as the best checkpoint
        (``TrainingResult.best_policy``). The episode-0 evaluation never stops a seed
        (``stop_threshold`` is tested from the first training episode on). Flat name: ``eval_every``.
    every_steps : int
        Also a greedy evaluation at the first episode end after each multiple of this many
        environment steps (teacher steps included, so prefill, guided starts and a charged
        teacher's training count), and once at episode 0 as with ``every``; 0 (report): off.
        With both set, an episode end that is due by either is evaluated once (``eval_every_steps``).
    episodes : int
        Episodes per greedy evaluation (``eval_episodes``).
    final : bool
        Evaluate once more when a seed finishes, unless its last episode was just evaluated
        (``final_eval``).
    seed : int
        Greedy evaluation episode ``i`` uses seed ``seed + i`` (the same episodes for every run,
        so methods are compared on the same starts; ``eval_seed``).
    stop_threshold : float or None
        Stop a seed as soon as a greedy evaluation's mean return reaches this (e.g. 475 for a
        steps-to-threshold study); ``None``: never (``eval_stop_threshold``).
    """

    every: NonNegativeInt = 10
    every_steps: NonNegativeInt = 0
    episodes: PositiveInt = 20
    final: StrictBool = True
    seed: int = 1_000_000
    stop_threshold: float | None = None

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


@dataclass(frozen=True, config=_PYDANTIC)
class TargetConfig:
    """The target-network family of a :class:`DDQNConfig` (``cfg.target``).

    Attributes
    ----------
    update : {"episode", "periodic", "soft"}
        Copy the online net into the target after each episode (report), every ``interval``
        gradient steps, or Polyak-average with ``tau`` every step (flat name: ``target_update``).
    interval : int
        Gradient steps between copies for ``"periodic"``; pretraining updates count too
        (``target_update_interval``).
    tau : float
        Polyak rate for ``"soft"`` (``tau``).
    """

    update: TargetUpdate = "episode"
    interval: PositiveInt = 500
    tau: Fraction = 0.005


@dataclass(frozen=True, config=_PYDANTIC)
class GuidanceConfig:
    """The guided-start (Jump-Start RL) family of a :class:`DDQNConfig` (``cfg.guidance``).

    Attributes
    ----------
    steps : int
        The teacher acts for the first ``h`` steps of each training episode, ``h`` starting at
        ``steps`` (0: off) and shrinking as ``schedule`` says (flat name: ``guided_steps``).
    schedule : {"linear", "performance"}
        ``"linear"``: ``h`` shrinks linearly to 0 over ``episodes`` episodes. ``"performance"``
        (Jump-Start RL, Uchendu et al. 2023): ``h`` drops by ``steps / stages`` each time a greedy
        evaluation of the learner reaches ``threshold``, a curriculum on performance (needs
        ``evaluation.every`` or ``evaluation.every_steps``; ``guided_schedule``).
    episodes : int
        Episodes over which the guided horizon shrinks to 0, ``"linear"`` (``guided_episodes``).
    stages : int
        Steps of the ``"performance"`` curriculum from ``steps`` to 0, default 4 (``guided_stages``).
    threshold : float
        Greedy mean return that moves the ``"performance"`` curriculum one stage on (default 475,
        Gymnasium CartPole-v1's ``reward_threshold``; ``guided_threshold``).
    """

    steps: NonNegativeInt = 0
    schedule: GuidedSchedule = "linear"
    episodes: PositiveInt = 100
    stages: PositiveInt = 4
    threshold: float = 475.0


def _problem(cls: type, field: str | tuple[str, ...], value: Any, expected: str) -> ValidationError:
    """A check across fields, reported on ``field`` (as pydantic reports its own checks)."""
    error = PydanticCustomError(
        "value_error", "expected {expected}, got {value}", {"expected": expected, "value": repr(value)}
    )
    return ValidationError.from_exception_data(
        cls.__name__,
        [InitErrorDetails(type=error, loc=(field,) if isinstance(field, str) else field, input=value)],
    )


class _Config:
    """Shared helpers: ``to_dict``, ``from_dict`` (unknown keys are an error) and ``replace``."""

    @classmethod
    def field_names(cls) -> list[str]:
        """The config's fields, in order."""
        return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]

    @classmethod
    def accepted_names(cls) -> set[str]:
        """The keys :meth:`from_dict` takes: the fields (and, for DDQN, the families' flat names)."""
        return set(cls.field_names())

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


def flat_fields(cls: type) -> Iterator[tuple[str, Any, Any]]:
    """Each key of the saved (flat) form of the config class ``cls``, with its default and type
    (``typing.get_type_hints``): a family's keys by their flat names, in field order (the CLI's flags)."""
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        family = hints[field.name]
        if field.name in FAMILIES and isinstance(family, type) and dataclasses.is_dataclass(family):
            family_hints = typing.get_type_hints(family)
            for key in dataclasses.fields(family):
                yield flat_name(field.name, key.name) or key.name, key.default, family_hints[key.name]
        else:
            yield field.name, field.default, family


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
    target : TargetConfig
        The target network: ``update`` (``"episode"``, ``"periodic"``, ``"soft"``), ``interval``,
        ``tau`` (:class:`TargetConfig`; flat names ``target_update``, ``target_update_interval``,
        ``tau``, deprecated).
    pretrain_target_interval : int or None
        Also copy the online net into the target every this many pretraining updates (DQfD's
        setting; with ``target_update="episode"`` the target never moves during pretraining
        otherwise); ``None`` (report): no extra copies.
    solved_threshold, solved_window : float, int
        "Solved" when the mean training return over the last ``solved_window`` episodes reaches
        ``solved_threshold`` (report: 195 over 100).
    short_window_solved : bool
        Reproduce defect 3: judge solved on fewer than ``solved_window`` episodes.
    stop_on_solved : bool
        Stop a seed once solved (report: yes).
    evaluation : EvaluationConfig
        Greedy evaluation: ``every``, ``every_steps``, ``episodes``, ``final``, ``seed``,
        ``stop_threshold`` (:class:`EvaluationConfig`; flat names ``eval_every``,
        ``eval_every_steps``, ``eval_episodes``, ``final_eval``, ``eval_seed``,
        ``eval_stop_threshold``, deprecated).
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
    demo_mirror : bool
        Also store each teacher transition mirrored through the cart-pole's left-right symmetry
        (the state negated, the action reversed: ``n_actions - 1 - a``), a second demonstration
        the plant gives for free; the teacher's charged steps stay those it took. Needs
        ``prefill_episodes`` and the bare 4-entry state (a history observation is refused).
        Default off.
    guidance : GuidanceConfig
        Guided starts (Jump-Start RL): ``steps``, ``schedule``, ``episodes``, ``stages``,
        ``threshold`` (:class:`GuidanceConfig`; flat names ``guided_steps``, ...,
        ``guided_threshold``, deprecated).
    n_step : int
        Multi-step returns (Sutton 1988; Rainbow's n-step): each stored transition carries the
        discounted sum of the next ``n_step`` rewards ``R = sum_i gamma^i r_{t+i}`` and the state
        ``n_step`` steps ahead, and its target bootstraps with ``gamma^k`` (``k`` the rewards
        summed: ``n_step``, fewer at an episode's end). A termination inside the window ends the
        sum and does not bootstrap; a time-limit truncation ends it and bootstraps from the last
        state. Each seed keeps a ring of its last ``n_step - 1`` pending steps; the teacher's
        prefill episodes are stored the same way. 1 (default): one-step DDQN.
    dueling : bool
        Dueling heads (Wang et al. 2016): the last layer gives a value ``V(s)`` and advantages
        ``A(s, a)``, and ``Q(s, a) = V(s) + A(s, a) - mean_a A(s, a)``. The saved greedy policy
        folds the heads into one plain last layer (the same Q-values), so it loads and exports as
        any DDQN policy. Default off.
    terminal_reserve : float
        Share of ``buffer_size`` reserved for terminal transitions (failures): they are stored
        there and not in the ordinary memory, so they are not overwritten by the many
        non-terminal steps of a good policy; 0 (default): one memory for all.
    terminal_fraction : float
        With ``terminal_reserve``: the share of each minibatch drawn from the reserved memory
        (whenever it holds a transition; default 0.1).
    acting_weights : {"online", "target", "ema"}
        The weights that act greedily: the online network (default), the target network, or an
        exponential moving average of the online weights (``ema <- d ema + (1 - d) online``
        after every gradient step, ``d = acting_ema_decay``). They are the weights of every
        greedy evaluation and of the saved checkpoints (last and best); with
        ``acting_behaviour`` also of the epsilon-greedy actions of training.
    acting_ema_decay : float
        ``d`` of the moving average (default 0.995: about the last 200 updates).
    acting_behaviour : bool
        Whether training's epsilon-greedy actions use ``acting_weights`` too (default: the
        online network explores, the acting weights are evaluated and saved).
    freeze_after, freeze_threshold : int, float
        The baseline "stop updates once a sustained greedy criterion holds": after
        ``freeze_after`` consecutive greedy evaluations with a mean return of at least
        ``freeze_threshold`` (default 475), a seed takes no more gradient steps (nor target or
        average updates) but goes on stepping and being evaluated to the end of its budget; the
        result records when (``TrainingResult.frozen_at_env_steps``). 0 (default): never. Unlike
        ``evaluation.stop_threshold``, which ends the seed's training at the first evaluation at
        the threshold, a frozen seed spends its whole budget, so its curve and its last
        checkpoint are judged like every other method's. Needs greedy evaluations.
    device : str
        ``"auto"`` (CUDA when available), ``"cpu"`` or ``"cuda"``.
    num_threads : int or None
        ``torch.set_num_threads`` during training (default 1: these networks are too small for
        threads to pay, and studies run one process per core).
    on_divergence : {"raise", "record"}
        A NaN/inf loss raises :class:`TrainingDiverged` (default) or, in an ensemble, marks
        that seed failed and lets the others go on.

    The flat names of the families (``eval_every``, ``target_update``, ``guided_steps``, ...) are
    still accepted by the constructor, :meth:`replace` and :meth:`preset`, with a
    :class:`~cartpole_lab.agents.flat_names.DeprecatedNameWarning` naming the new key;
    :meth:`to_dict` writes them (the saved form of this release) and :meth:`from_dict` reads both.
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
    target: TargetConfig = Field(default_factory=TargetConfig)
    pretrain_target_interval: PositiveInt | None = None
    solved_threshold: float = 195.0
    solved_window: PositiveInt = 100
    short_window_solved: StrictBool = False
    stop_on_solved: StrictBool = True
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)
    prefill_episodes: NonNegativeInt = 0
    demo_buffer: StrictBool = False
    demo_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.25
    pretrain_steps: NonNegativeInt = 0
    margin_loss_weight: NonNegativeFloat = 0.0
    margin: float = 0.8
    demo_mirror: StrictBool = False
    guidance: GuidanceConfig = Field(default_factory=GuidanceConfig)
    n_step: PositiveInt = 1
    dueling: StrictBool = False
    terminal_reserve: Annotated[float, Field(ge=0, lt=1)] = 0.0
    terminal_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    acting_weights: ActingWeights = "online"
    acting_ema_decay: Annotated[float, Field(ge=0, lt=1)] = 0.995
    acting_behaviour: StrictBool = False
    freeze_after: NonNegativeInt = 0
    freeze_threshold: float = 475.0
    device: Device = "auto"
    num_threads: PositiveInt | None = 1
    on_divergence: OnDivergence = "raise"

    @model_validator(mode="before")
    @classmethod
    def _flat_names(cls, values: Any) -> Any:
        """The flat names of the families (deprecated) moved into them, with a warning naming each."""
        if isinstance(values, ArgsKwargs) and values.kwargs:
            warn_flat_names(values.kwargs, stacklevel=5)
            return ArgsKwargs(values.args, nest_names(values.kwargs))
        if isinstance(values, Mapping):
            warn_flat_names(values, stacklevel=5)
            return nest_names(values)
        return values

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
        guidance = self.guidance
        if guidance.schedule == "performance" and guidance.steps and not self.evaluation.periodic:
            expected = "'linear' without greedy evaluations (evaluation.every or every_steps > 0)"
            raise _problem(type(self), ("guidance", "schedule"), guidance.schedule, expected)
        if self.epsilon_decay_per_update and self.demo_buffer:
            expected = "False with demo_buffer (the seed report's prefill has no demo buffer)"
            raise _problem(type(self), "epsilon_decay_per_update", True, expected)
        if self.epsilon_decay_per_update and self.n_step > 1:
            expected = "1 with epsilon_decay_per_update (the seed report's prefill stores one step at a time)"
            raise _problem(type(self), "n_step", self.n_step, expected)
        if self.terminal_reserve > 0:
            reserved = self.terminal_capacity
            if self.buffer_size - reserved < self.batch_size:
                expected = "a reserve that leaves at least batch_size of buffer_size to the ordinary memory"
                raise _problem(type(self), "terminal_reserve", self.terminal_reserve, expected)
            shares = self.terminal_fraction + (self.demo_fraction if self.demo_buffer else 0.0)
            if round(self.terminal_fraction * self.batch_size) < 1 or shares >= 1:
                expected = "at least one transition of each batch, and with demo_fraction below 1"
                raise _problem(type(self), "terminal_fraction", self.terminal_fraction, expected)
        if self.freeze_after and not self.evaluation.periodic:
            expected = "0 without greedy evaluations (evaluation.every or every_steps > 0)"
            raise _problem(type(self), "freeze_after", self.freeze_after, expected)
        return self

    @property
    def terminal_capacity(self) -> int:
        """Transitions of the memory reserved for terminal ones (``terminal_reserve``; 0: none)."""
        return max(1, round(self.terminal_reserve * self.buffer_size)) if self.terminal_reserve > 0 else 0

    @property
    def terminal_count(self) -> int:
        """Transitions of each minibatch drawn from the reserved memory (when it holds any)."""
        return round(self.terminal_fraction * self.batch_size) if self.terminal_reserve > 0 else 0

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> DDQNConfig:
        """The config of the preset ``name`` (see :mod:`cartpole_lab.agents.presets`), with ``overrides``.

        Raises
        ------
        ValueError
            Unknown preset (the message names the known ones), or a bad override
            (:class:`pydantic.ValidationError`).
        """
        warn_flat_names(overrides)
        return cls.from_dict(merge_preset(name, overrides))

    @classmethod
    def accepted_names(cls) -> set[str]:
        """The fields and the families' flat names (deprecated in files, the CLI's flags)."""
        return set(cls.field_names()) | set(FLAT_NAMES)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        """Build from a dict of either spelling (the flat saved form of :meth:`to_dict`, or nested
        families), without a warning; a key that is neither raises ``ValueError`` naming it."""
        names = cls.accepted_names()
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown field(s) {', '.join(unknown)}")
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in nest_names(data).items()
        }
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict of the fields, the families in their flat names: the saved form of
        this release (a model's ``metadata.json``, a study run's options), read by :meth:`from_dict`.
        The remedies' keys (:data:`REMEDY_DEFAULTS`) are written only when they are not at their default."""
        saved = flatten_names(super().to_dict())
        return {k: v for k, v in saved.items() if k not in REMEDY_DEFAULTS or v != REMEDY_DEFAULTS[k]}

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (validated again); a family given as a dict changes only
        the keys it names (``replace(target={"tau": 0.5})``); flat names warn as in the constructor."""
        warn_flat_names(changes)
        merged: dict[str, Any] = {}
        for name, value in nest_names(changes).items():
            if name in FAMILIES and isinstance(value, Mapping):
                value = dataclasses.replace(getattr(self, name), **value)
            merged[name] = value
        return dataclasses.replace(self, **merged)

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
        return self.prefill_episodes > 0 or self.guidance.steps > 0
