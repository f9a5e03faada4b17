"""Study specifications: a TOML file validated by pydantic models into a :class:`StudySpec`.

A study names its methods (controllers, evaluated only, and agents, trained then evaluated), the
environment variants they run on, the seeds, the training budget and the evaluation protocol.
``[quick]`` overrides some of these for smoke tests and CI. See ``docs/studies.md`` for the format.

Every mistake is reported as one :class:`StudySpecError` whose lines each name the path of the
bad key and what was expected, e.g. ``methods[2].lr: expected a positive number, got "fast"``.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    StringConstraints,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from cartpole_lab.envs.options import EFFECT_FIELDS, PARAM_FIELDS, Effects
from cartpole_lab.errors import StudyFileError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.outputs import SAFE_NAME
from cartpole_lab.validation import validation_messages

OWN_CONDITION = "variant"
"""``final.csv``'s ``condition`` of the run's own environment (evaluation conditions have their names)."""

MIN_FINAL_EPISODES = 100
"""Smallest final evaluation of a full (non-quick) study: statistics need full 100-episode windows."""

Name = Annotated[str, StringConstraints(pattern=SAFE_NAME.pattern, max_length=64)]
"""Study, method, variant and condition names: :data:`cartpole_lab.outputs.SAFE_NAME` (one path
component, never ``..`` or hidden), since they name directories."""
PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]
MAX_EPISODES = 10_000_000
"""Most training episodes a run may ask for (a step budget goes in ``max_env_steps``)."""
MAX_ENV_STEPS = 1_000_000_000
"""Most environment steps a run may ask for (about two days of one core at today's speed)."""
Episodes = Annotated[int, Field(gt=0, le=MAX_EPISODES)]
EnvSteps = Annotated[int, Field(gt=0, le=MAX_ENV_STEPS)]


MAX_SEEDS = 10_000
"""The most seeds a study or method may have (``seeds = 10**8`` is refused, not expanded)."""


def _seeds(value: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        if value <= 0:
            raise ValueError(f"expected a positive number of seeds or a list of seeds, got {value}")
        if value > MAX_SEEDS:
            raise ValueError(f"expected at most {MAX_SEEDS} seeds, got {value}")
        return list(range(value))
    return value


Seeds = Annotated[list[NonNegativeInt], BeforeValidator(_seeds), Field(min_length=1, max_length=MAX_SEEDS)]
"""``seeds = [0, 1, 2]`` or ``seeds = 10`` (meaning 0..9)."""


_EFFECTS = TypeAdapter(Effects)
_PARAMS = TypeAdapter(CartPoleParams)


class StudySpecError(StudyFileError):
    """A study file that cannot be used; ``problems`` lists one ``path: what is wrong`` per line."""

    def __init__(self, source: str, problems: Sequence[str]) -> None:
        self.source = source
        self.problems = list(problems)
        if len(self.problems) == 1:
            text = f"{source}: {self.problems[0]}"
        else:
            text = f"{source}: {len(self.problems)} problems:\n" + "\n".join(f"  {p}" for p in self.problems)
        super().__init__(text)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# --- sections ------------------------------------------------------------------------------------


class EnvSpec(_Strict):
    """An environment: Gymnasium id, physical parameters and effect options."""

    env: str = "CartPole-v1"
    """Gymnasium id: ``CartPole-v1`` or one of ``cartpole_lab/...``."""
    params: CartPoleParams | None = None
    """The true plant's physical parameters (unset ones: CartPole-v1's), validated as
    :class:`~cartpole_lab.model.CartPoleParams` itself (its field types are the rules)."""
    design_params: CartPoleParams | None = None
    """The model that model-based designs (controllers, teachers) believe; default: the plant's."""
    options: dict[str, Any] = Field(default_factory=dict)
    """Keyword arguments of the environment (noise, pushes, latency, randomization, ...). For a
    ``cartpole_lab/...`` environment, those that are :class:`~cartpole_lab.envs.Effects` or
    :class:`~cartpole_lab.model.CartPoleParams` fields are validated by those types here (kept as
    given); the environment checks the others at preflight."""

    @field_validator("options")
    @classmethod
    def _valid_effects(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if str(info.data.get("env", "")).startswith("cartpole_lab/"):
            for adapter, names in ((_EFFECTS, EFFECT_FIELDS), (_PARAMS, PARAM_FIELDS)):
                given = {key: item for key, item in value.items() if key in names}
                if given:  # a ValidationError located in the options, e.g. options.sensor_noise.theta
                    adapter.validate_python(given)
        return value


class EvalCondition(EnvSpec):
    """A named environment of the final evaluation only."""

    name: Name
    methods: list[Name] | None = None
    """Only these methods are evaluated under it (default: every method)."""


class Variant(EnvSpec):
    """An environment variant the methods run on (train and evaluate)."""

    name: Name
    shaping: dict[str, Any] = Field(default_factory=dict)
    """Reward shaping of agents' training (metrics always use the original reward)."""


class Training(_Strict):
    """Training budget of an agent run (controllers ignore it)."""

    episodes: Episodes = 300
    """Training episodes (the report's budget: 300; at most :data:`MAX_EPISODES`)."""
    max_env_steps: EnvSteps | None = None
    """Optional cap on environment steps (teacher steps included); the run stops at whichever comes first."""


class TrainingOverride(_Strict):
    """Part of :class:`Training`: only the keys given replace the study's."""

    episodes: Episodes | None = None
    max_env_steps: EnvSteps | None = None


class Evaluation(_Strict):
    """Evaluation protocol: greedy evaluations during training and a final evaluation."""

    every: PositiveInt = 10
    """Greedy evaluation after every ``every`` training episodes (agents)."""
    every_steps: NonNegativeInt = 0
    """``ddqn``: instead of every ``every`` episodes, a greedy evaluation at the first episode end
    after each multiple of this many environment steps (teacher steps included), so learners
    compare with peers evaluated "every N steps"; 0: off (hill climbing keeps ``every``)."""
    episodes: PositiveInt = 10
    """Episodes of each periodic greedy evaluation."""
    final_episodes: PositiveInt = MIN_FINAL_EPISODES
    """Episodes of the final evaluation (at least 100 unless quick)."""
    seed: NonNegativeInt = 1_000_000
    """Final-evaluation episode ``i`` uses seed ``seed + i`` in every run (paired: the same starts for
    every method and seed), far from the training seeds."""
    selection_seed: NonNegativeInt = 2_000_000
    """Periodic (in-training) greedy evaluation episode ``i`` uses seed ``selection_seed + i``. These
    episodes pick the best checkpoint, so they must be disjoint from the final ones: a final score
    is never measured on the episodes a checkpoint was selected on."""
    conditions: list[EvalCondition] = Field(default_factory=list)
    """Extra environments the final policy is also evaluated on (robustness)."""

    @model_validator(mode="after")
    def _disjoint_episodes(self) -> Evaluation:
        final = range(self.seed, self.seed + self.final_episodes)
        selection = range(self.selection_seed, self.selection_seed + self.episodes)
        if final.start < selection.stop and selection.start < final.stop:
            raise ValueError(
                f"selection_seed: the periodic evaluation's episode seeds {selection.start}.."
                f"{selection.stop - 1} overlap the final evaluation's {final.start}..{final.stop - 1}; "
                "a checkpoint must not be selected on the episodes it is finally scored on"
            )
        return self

    @field_validator("conditions")
    @classmethod
    def _unique_conditions(cls, value: list[EvalCondition]) -> list[EvalCondition]:
        _require_unique([c.name for c in value], "condition")
        if any(c.name == OWN_CONDITION for c in value):
            raise ValueError(
                f"{OWN_CONDITION!r} names the run's own environment in final.csv: choose another name"
            )
        return value


class EvaluationOverride(_Strict):
    """Part of :class:`Evaluation`: only the keys given replace the study's."""

    every: PositiveInt | None = None
    every_steps: NonNegativeInt | None = None
    episodes: PositiveInt | None = None
    final_episodes: PositiveInt | None = None
    seed: NonNegativeInt | None = None
    selection_seed: NonNegativeInt | None = None


class MethodEvaluation(_Strict):
    """A method's own periodic-evaluation interval (the study's ``[evaluation]`` keeps the rest),
    and a ``ddqn`` method's ``stop_threshold`` (its ``DDQNConfig.evaluation.stop_threshold``)."""

    every: PositiveInt | None = None
    """Greedy evaluation after every ``every`` training episodes, instead of the study's ``every``
    (e.g. hill climbing beside learners evaluated every N steps, whose study ``every`` is off)."""
    stop_threshold: float | None = None
    """A ``ddqn`` method: stop a seed once a greedy evaluation's mean return reaches this (the
    flat ``eval_stop_threshold`` of 0.1, deprecated; the run's options record it by that name)."""


class _Method(BaseModel):
    # Extra keys are the method's own options (controller keyword arguments, agent
    # hyper-parameters), validated by the method at preflight.
    model_config = ConfigDict(extra="allow", strict=True, frozen=True)

    name: Name
    """Label of the method in the study (unique): run ids and the report use it."""
    variants: list[Name] | None = None
    """Run only on these variants (default: all of them)."""
    seeds: Seeds | None = None
    """Run only these seeds (default: the study's). For methods too costly to run on every seed,
    e.g. an MPC evaluated for 100 episodes on one seed; the report states each method's seeds."""

    @property
    def options(self) -> dict[str, Any]:
        """The method's own keys (controller options or agent hyper-parameters)."""
        return dict(self.__pydantic_extra__ or {})


class ControllerMethod(_Method):
    """A named policy (``load_policy``), evaluated only."""

    kind: Literal["controller"]
    policy: str
    """Any :func:`cartpole_lab.load_policy` name (``lqr``, ``energy-lqr``, ...) or saved-model path."""
    action: Literal["auto", "discrete", "continuous"] = "auto"
    """Action kind; ``auto`` follows the environment's action space."""
    forces: list[float] | None = None
    """Allowed forces of a discrete task with more than two actions (e.g. ``[-10, 0, 10]``)."""


class AgentMethod(_Method):
    """A trainer (by registered name or ``module:callable``) with hyper-parameters."""

    kind: Literal["agent"]
    trainer: str
    """Registered trainer name (``hill-climbing``, ``ddqn``, ...) or ``package.module:callable``."""
    training: TrainingOverride = Field(default_factory=TrainingOverride)
    """Per-method training budget (overrides the study's ``[training]`` keys given)."""
    evaluation: MethodEvaluation = Field(default_factory=MethodEvaluation)
    """Per-method ``every`` (overrides the study's ``[evaluation] every``)."""
    ensemble: bool = True
    """Let a trainer that supports it train this method's seeds together in one process."""


class Sb3Method(_Method):
    """A Stable-Baselines3 algorithm (the optional extra ``peers``), trained and evaluated like an agent.

    Extra keys replace rl-baselines3-zoo's CartPole-v1 hyper-parameters (constructor arguments of
    the algorithm and ``n_envs``); ``eval_every_steps`` (default 1000) sets the environment steps
    between greedy evaluations. The budget is the study's ``[training] max_env_steps``.
    """

    kind: Literal["sb3"]
    algo: Literal["DQN", "PPO", "A2C", "QRDQN", "SAC", "TD3"]
    """``DQN``, ``PPO``, ``A2C``, ``SAC``, ``TD3`` (stable-baselines3) or ``QRDQN`` (sb3-contrib);
    SAC and TD3 (continuous actions) also take a teacher's keys (``docs/continuous.md``)."""
    training: TrainingOverride = Field(default_factory=TrainingOverride)
    """Per-method training budget (overrides the study's ``[training]`` keys given)."""


Method = Annotated[ControllerMethod | AgentMethod | Sb3Method, Field(discriminator="kind")]


class Quick(_Strict):
    """Overrides applied by ``--quick`` (smoke tests, CI)."""

    seeds: Seeds | None = None
    methods: list[Name] | None = None
    """Keep only these methods."""
    variants: list[Name] | None = None
    """Keep only these variants."""
    training: TrainingOverride = Field(default_factory=TrainingOverride)
    evaluation: EvaluationOverride = Field(default_factory=EvaluationOverride)
    overrides: dict[Name, dict[str, Any]] = Field(default_factory=dict)
    """Per-method keys to replace, by method name (e.g. a smaller prefill)."""


TARGET_MEASURES: dict[str, str] = {
    "greedy_steps": "environment steps (teacher charged) to the first greedy evaluation at the threshold",
    "greedy_own_steps": "the learner's own environment steps to the first greedy evaluation at the threshold",
    "greedy_episodes": "training episodes to the first greedy evaluation at the threshold",
    "wall_seconds_to_threshold": "wall seconds (since training began) of the first greedy evaluation at it",
    "stability": "after the first solve, the share of later greedy evaluations still at the threshold",
    "best_last_gap": "best greedy evaluation's mean return minus the last one's",
    "first_eval": "the first greedy evaluation's mean return (after any prefill or pretraining)",
    "auc": "normalised area under the greedy curve over the study's AUC budget ([report] auc_budget_steps)",
    "final_last": "final greedy return of the last checkpoint (mean over the final episodes)",
    "final_best": "final greedy return of the best checkpoint (mean over the final episodes)",
    "training_seconds": "wall seconds the run trained",
}
"""Per-run measures a ``[[report.targets]]`` entry may name (see ``cartpole_lab.report.targets``)."""

TARGET_STATISTICS = (
    # aggregates of the per-seed values
    "median",
    "iqm",
    "mean",
    "min",
    "max",
    # counts and fractions of seeds
    "solved_count",
    "count_at_least",
    "count_at_most",
    "fraction_at_least",
    "fraction_at_most",
)
"""Across-seed statistics of a target: an aggregate of the per-seed values, or a count / fraction of
seeds whose value is at least / at most ``value`` (``solved_count``: seeds with a finite value, at
most ``value`` when given)."""

_PER_SEED = ("count_at_least", "count_at_most", "fraction_at_least", "fraction_at_most")


class ReportTarget(_Strict):
    """A declared target of a study, evaluated by its report (``[[report.targets]]``).

    The per-seed ``measure`` of ``method`` on ``variant`` is reduced across the method's seeds by
    ``statistic`` and compared with ``at_most`` or ``at_least``. Seeds that never solved, failed or
    have no value count as not reaching (the worst value of the measure), never as dropped.
    """

    name: Annotated[str, StringConstraints(min_length=1, max_length=200)]
    """What the target says, in words (the report's and the README's label)."""
    method: Name
    """The study method it is about."""
    variant: Name | None = None
    """The variant (required when the method runs on more than one)."""
    measure: Literal[tuple(TARGET_MEASURES)]  # type: ignore[valid-type]
    statistic: Literal[TARGET_STATISTICS] = "median"  # type: ignore[valid-type]
    value: float | None = None
    """Per-seed threshold of the ``count_*`` / ``fraction_*`` statistics (``solved_count``: an
    optional upper limit on the measure, e.g. solved within 50,000 steps)."""
    at_most: float | None = None
    at_least: float | None = None

    @model_validator(mode="after")
    def _one_bound(self) -> ReportTarget:
        if (self.at_most is None) == (self.at_least is None):
            raise ValueError("at_most: give exactly one of at_most and at_least")
        if self.statistic in _PER_SEED and self.value is None:
            raise ValueError(f"value: statistic {self.statistic!r} needs the per-seed threshold value")
        if self.statistic not in (*_PER_SEED, "solved_count") and self.value is not None:
            raise ValueError(
                f"value: only the count and fraction statistics take a value, not {self.statistic!r}"
            )
        return self


class ReportSection(_Strict):
    """``[report]``: what the study's report evaluates besides its tables."""

    targets: list[ReportTarget] = Field(default_factory=list)
    """Declared targets (``[[report.targets]]``), in the order the report lists them."""
    primary_shaping: Name | None = None
    """The shaping (a variant's ``shaping.name``) the seed report's shaping claim is tested on,
    declared before the results; the study's other shapings are exploratory (our questions)."""
    auc_budget_steps: PositiveInt | None = None
    """The environment-step budget (teacher steps included) of the area under the greedy curve, the
    same for every method and variant; default: the learners' training budget (the smallest
    ``max_env_steps`` they declare, else the median of their runs' final env steps), see
    ``docs/report.md``."""


class StudySpec(_Strict):
    """A validated study: methods x variants x seeds, budgets and evaluation protocol."""

    name: Name
    description: str = ""
    seeds: Seeds = Field(default_factory=lambda: [0])
    """Run seeds (``seeds = 10`` means 0..9)."""
    methods: list[Method] = Field(min_length=1)
    variants: list[Variant] = Field(min_length=1)
    training: Training = Field(default_factory=Training)
    evaluation: Evaluation = Field(default_factory=Evaluation)
    quick: Quick = Field(default_factory=Quick)
    report: ReportSection = Field(default_factory=ReportSection)
    """What the report evaluates (declared targets); no run's config or id depends on it."""
    _quick: bool = PrivateAttr(False)
    _allow_import: bool = PrivateAttr(False)

    @property
    def allow_import(self) -> bool:
        """Whether the user allowed ``module:attribute`` trainers (``--allow-import``); never a key
        of the file: a study cannot opt itself in."""
        return self._allow_import

    def import_paths(self) -> list[tuple[str, str]]:
        """``(key path, value)`` of every trainer given as ``module:attribute`` (needs ``allow_import``)."""
        return [
            (f"methods[{i}].trainer", str(m.trainer))
            for i, m in enumerate(self.methods)
            if m.kind == "agent" and ":" in str(m.trainer)
        ]

    def allowing_import(self, allow: bool = True) -> StudySpec:
        """A copy of this study with :attr:`allow_import` set to ``allow``."""
        spec = self.model_copy()
        spec._quick = self._quick
        spec._allow_import = allow
        return spec

    @property
    def is_quick(self) -> bool:
        """True for the spec resolved with ``[quick]`` applied (see :meth:`resolved`)."""
        return self._quick

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, value: list[int]) -> list[int]:
        _require_unique(value, "seed")
        return value

    @field_validator("methods")
    @classmethod
    def _unique_methods(cls, value: list[Any]) -> list[Any]:
        _require_unique([m.name for m in value], "method name")
        return value

    @field_validator("variants")
    @classmethod
    def _unique_variants(cls, value: list[Variant]) -> list[Variant]:
        _require_unique([v.name for v in value], "variant name")
        return value

    @model_validator(mode="after")
    def _check_protocol(self, info: ValidationInfo) -> StudySpec:
        quick = bool(info.context and info.context.get("quick"))
        if not quick and self.evaluation.final_episodes < MIN_FINAL_EPISODES:
            raise ValueError(
                f"evaluation.final_episodes: expected at least {MIN_FINAL_EPISODES} episodes "
                f"(fewer only under [quick]), got {self.evaluation.final_episodes}"
            )
        names = {m.name for m in self.methods}
        for key, wanted in (("methods", self.quick.methods), ("overrides", self.quick.overrides)):
            for n in wanted or ():
                if n not in names:
                    raise ValueError(
                        f"quick.{key}: unknown method {n!r} (methods: {', '.join(sorted(names))})"
                    )
        for k, c in enumerate(self.evaluation.conditions):
            for n in c.methods or ():
                if n not in names:
                    raise ValueError(
                        f"evaluation.conditions[{k}].methods: unknown method {n!r} "
                        f"(methods: {', '.join(sorted(names))})"
                    )
        variant_names = {v.name for v in self.variants}
        known = ", ".join(sorted(variant_names))
        for i, m in enumerate(self.methods):
            for n in m.variants or ():
                if n not in variant_names:
                    raise ValueError(f"methods[{i}].variants: unknown variant {n!r} (variants: {known})")
        by_name = {m.name: m for m in self.methods}
        for k, t in enumerate(self.report.targets):
            where = f"report.targets[{k}]"
            if t.method not in by_name:
                raise ValueError(
                    f"{where}.method: unknown method {t.method!r} (methods: {', '.join(sorted(names))})"
                )
            runs_on = by_name[t.method].variants or [v.name for v in self.variants]
            if t.variant is None and len(runs_on) > 1:
                raise ValueError(
                    f"{where}.variant: method {t.method!r} runs on {len(runs_on)} variants; name one "
                    f"({', '.join(runs_on)})"
                )
            if t.variant is not None and t.variant not in runs_on:
                raise ValueError(
                    f"{where}.variant: method {t.method!r} does not run on {t.variant!r} "
                    f"({', '.join(runs_on)})"
                )
        shapings = {str(v.shaping.get("name", "")) for v in self.variants} - {"", "none"}
        primary = self.report.primary_shaping
        if primary is not None and not quick and primary not in shapings:
            raise ValueError(
                f"report.primary_shaping: no variant has the shaping {primary!r} "
                f"(shapings: {', '.join(sorted(shapings)) or 'none'})"
            )
        for n in self.quick.variants or ():
            if n not in variant_names:
                raise ValueError(
                    f"quick.variants: unknown variant {n!r} (variants: {', '.join(sorted(variant_names))})"
                )
        return self

    def resolved(self, quick: bool = False) -> StudySpec:
        """This study as it runs: with ``[quick]`` applied when ``quick`` (else unchanged)."""
        if not quick or self.is_quick:
            return self
        data = self.model_dump(mode="json", exclude_none=True, by_alias=True)
        q = self.quick
        if q.seeds is not None:
            data["seeds"] = list(q.seeds)
        if q.methods is not None:
            data["methods"] = [m for m in data["methods"] if m["name"] in q.methods]
            for c in data["evaluation"]["conditions"]:
                if "methods" in c:
                    c["methods"] = [n for n in c["methods"] if n in q.methods]
        if q.variants is not None:
            data["variants"] = [v for v in data["variants"] if v["name"] in q.variants]
            for m in data["methods"]:
                if "variants" in m:
                    m["variants"] = [v for v in m["variants"] if v in q.variants]
        kept = {
            m["name"]: m.get("variants") or [v["name"] for v in data["variants"]] for m in data["methods"]
        }
        data["report"]["targets"] = [  # a target about a method or variant quick leaves out goes too
            t
            for t in data["report"]["targets"]
            if t["method"] in kept and (t.get("variant") is None or t["variant"] in kept[t["method"]])
        ]
        data["training"].update(q.training.model_dump(exclude_none=True))
        data["evaluation"].update(q.evaluation.model_dump(exclude_none=True))
        for m in data["methods"]:
            if q.seeds is not None and "seeds" in m:
                m["seeds"] = m["seeds"][:1]  # a method's own seeds shrink to its first one
            m.update(copy.deepcopy(q.overrides.get(m["name"], {})))
            if m["kind"] in ("agent", "sb3") and "training" in m:
                m["training"].update(q.training.model_dump(exclude_none=True))
        data["quick"] = {}
        spec = _validate(data, f"{self.name} [quick]", quick=True)
        spec._quick = True
        spec._allow_import = self._allow_import
        return spec


def _require_unique(values: Iterable[Any], what: str) -> None:
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            raise ValueError(f"duplicate {what} {v!r}")
        seen.add(v)


# --- loading and error messages -------------------------------------------------------------------


def load_study(path: str | Path, quick: bool = False, *, allow_import: bool = False) -> StudySpec:
    """Read and validate a study file; with ``quick``, apply its ``[quick]`` section.

    ``allow_import`` lets its agent methods name a ``package.module:callable`` trainer (see
    :mod:`cartpole_lab.study.trainers`; ``--allow-import`` on the command line); without it such a
    study loads, but its preflight refuses to run it and nothing imports the module.

    Raises
    ------
    StudySpecError
        Malformed TOML (file and line) or a spec that fails validation (path of each bad key).
    FileNotFoundError
        No such file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise StudySpecError(
            str(path),
            [
                f"not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
                "a study file is TOML in UTF-8"
            ],
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudySpecError(*_toml_problem(path, text, exc)) from None
    spec = parse_study(data, source=str(path), allow_import=allow_import)
    return spec.resolved(quick)


def _toml_problem(path: Path, text: str, exc: tomllib.TOMLDecodeError) -> tuple[str, list[str]]:
    message = str(exc)
    where = re.search(r"\(at line (\d+), column (\d+)\)", message)
    if where:
        line = int(where.group(1))
        message = message[: where.start()].strip()
    else:  # "at end of document"
        line = max(1, len(text.splitlines()))
        message = re.sub(r"\s*\(at end of document\)", " at end of file", message)
    return f"{path}:{line}", [f"invalid TOML: {message}"]


def parse_study(data: Mapping[str, Any], source: str = "<study>", *, allow_import: bool = False) -> StudySpec:
    """Validate a study given as a mapping (the parsed TOML); ``allow_import`` as :func:`load_study`."""
    spec = _validate(dict(data), source, quick=False)
    spec._allow_import = allow_import
    return spec


def _validate(data: dict[str, Any], source: str, quick: bool) -> StudySpec:
    try:
        return StudySpec.model_validate(data, context={"quick": quick})
    except ValidationError as exc:
        raise StudySpecError(source, validation_messages(exc, model=StudySpec)) from None


def parse_targets(data: Mapping[str, Any], source: str = "<study>") -> list[ReportTarget]:
    """The ``[[report.targets]]`` of a parsed study (the report reads only this section of a spec).

    Raises
    ------
    StudySpecError
        A bad key of ``[report]`` (its path, e.g. ``report.targets[0].measure``).
    """
    section = data.get("report", {})
    try:
        return list(ReportSection.model_validate(section).targets)
    except ValidationError as exc:
        raise StudySpecError(source, validation_messages(exc, prefix="report", model=ReportSection)) from None


def parse_report_section(data: Mapping[str, Any], source: str = "<study>") -> ReportSection:
    """The validated ``[report]`` section of a parsed study (targets and ``auc_budget_steps``).

    Raises
    ------
    StudySpecError
        A bad key of ``[report]`` (its path, e.g. ``report.auc_budget_steps``).
    """
    section = data.get("report", {})
    try:
        return ReportSection.model_validate(section)
    except ValidationError as exc:
        raise StudySpecError(source, validation_messages(exc, prefix="report", model=ReportSection)) from None


def study_name_from_path(path: str | Path) -> str:
    """``studies/baselines.toml`` -> ``baselines``."""
    return re.sub(r"\.toml$", "", Path(path).name)
