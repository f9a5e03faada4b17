"""The search-space TOML of ``cartpole-lab tune``: what is tuned, on what, judged how.

A space file (``studies/tune/NAME.toml``) declares the base :class:`~cartpole_lab.agents.config.DDQNConfig`
(``[base]``, optionally ``preset = "..."``), the teacher, the environment, the tuning seeds (at
least 3, disjoint from the studies' seeds), the budget in environment steps (the teacher's
included), the greedy evaluation, the objective, the sampler, the pruner and the parameters
(``[params.NAME]``, each a ``DDQNConfig`` field). :func:`load_space` validates it: an unknown
key, a bad range or a parameter that is not a field is one ``path: what is wrong`` line.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.flat_names import flat_name, flatten_names, nest_names, warn_flat_names
from cartpole_lab.errors import ConfigError
from cartpole_lab.inputs import read_text as read_input_text
from cartpole_lab.study.spec import StudySpecError
from cartpole_lab.tune.objectives import DEFAULT_OBJECTIVE, get_objective
from cartpole_lab.validation import validation_messages

SPACES_DIR = Path("studies") / "tune"
"""Where a space given by name is looked up: ``studies/tune/NAME.toml``."""

MIN_SEEDS = 3
"""Fewest tuning seeds: the objective is an aggregate over seeds, never one seed's luck."""

FORCED_FIELDS = (  # in the flat saved form (a family's keys by their flat names)
    "episodes",
    "max_env_steps",
    "stop_on_solved",
    "eval_every",
    "eval_every_steps",
    "eval_episodes",
    "eval_seed",
    "final_eval",
    "eval_stop_threshold",
)
"""``DDQNConfig`` fields the space sets itself (from ``budget`` and ``[evaluation]``): every trial
trains each seed for exactly the budget and is evaluated the same way."""

Scalar = bool | int | float | str
Choice = Scalar | list[int]


class SpaceError(StudySpecError):
    """A search space that cannot be used; ``problems`` lists one ``path: what is wrong`` per line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Param(_Strict):
    """One tuned ``DDQNConfig`` field.

    ``type = "float"`` / ``"int"`` with ``low``, ``high`` (and ``log``, or ``step``);
    ``type = "categorical"`` with ``choices`` (scalars, or lists of ints for ``hidden``).
    """

    type: Literal["float", "int", "categorical"]
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: list[Choice] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Param:
        if self.type == "categorical":
            if not self.choices:
                raise ValueError("categorical: expected a non-empty list of choices")
            if self.low is not None or self.high is not None or self.log or self.step is not None:
                raise ValueError("categorical: low, high, log and step do not apply")
            labels = [choice_label(c) for c in self.choices]
            if len(set(labels)) != len(labels):
                raise ValueError(f"categorical: expected distinct choices, got {self.choices}")
            return self
        if self.choices is not None:
            raise ValueError(f"{self.type}: choices apply to categorical parameters only")
        if self.low is None or self.high is None:
            raise ValueError(f"{self.type}: expected low and high")
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low > self.high:
            raise ValueError(f"expected finite low <= high, got low={self.low}, high={self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"log scale: expected low > 0, got {self.low}")
        if self.log and self.step is not None:
            raise ValueError("log and step cannot be combined")
        if self.step is not None and self.step <= 0:
            raise ValueError(f"step: expected a positive number, got {self.step}")
        if self.type == "int":
            for name, v in (("low", self.low), ("high", self.high), ("step", self.step)):
                if v is not None and v != int(v):
                    raise ValueError(f"int: expected an integer {name}, got {v}")
        return self


class Evaluation(_Strict):
    """Greedy evaluation during training: every ``every`` episodes (or, when ``every_steps`` is set,
    at the first episode end after each multiple of ``every_steps`` env steps, as the studies'
    ``[evaluation] every_steps``), ``episodes`` episodes from ``seed``."""

    every: Annotated[int, Field(gt=0)] = 10
    every_steps: Annotated[int, Field(ge=0)] = 0
    episodes: Annotated[int, Field(gt=0)] = 10
    seed: int = 3_000_000


class Objective(_Strict):
    """Aggregate over the seeds of one per-seed score of the greedy curve.

    ``name``: the score, one of :data:`cartpole_lab.tune.objectives.OBJECTIVES` (``"auc"``, the
    default; ``"last-half"``, ``"last"``, ``"reach-keep"``, ``"speed-keep"``: the keeping
    objectives, over at least 5 seeds). ``statistic``: ``"iqm"`` (with 3 seeds the interquartile
    mean trims nothing: it is the mean), ``"median"`` or ``"mean"``. ``report_every``: environment
    steps between the intermediate values given to the pruner (default: a tenth of the budget).
    """

    name: str = DEFAULT_OBJECTIVE
    statistic: Literal["iqm", "median", "mean"] = "iqm"
    report_every: Annotated[int, Field(gt=0)] | None = None

    @model_validator(mode="after")
    def _known(self) -> Objective:
        get_objective(self.name)  # an unknown name: the known ones listed
        return self


class Sampler(_Strict):
    """Optuna's TPE sampler, seeded: the same study makes the same choices."""

    kind: Literal["tpe", "random"] = "tpe"
    seed: int = 0
    n_startup_trials: Annotated[int, Field(ge=0)] = 10


class Pruner(_Strict):
    """``"median"``: Optuna's ``MedianPruner`` (``n_warmup_steps`` in environment steps); ``"none"``."""

    kind: Literal["median", "none"] = "median"
    n_startup_trials: Annotated[int, Field(ge=0)] = 5
    n_warmup_steps: Annotated[int, Field(ge=0)] = 0


def _check_objective_seeds(name: str, seeds: list[int]) -> None:
    """A keeping objective is judged over at least ``KEEPING_MIN_SEEDS`` seeds (``ValueError``)."""
    kind = get_objective(name)
    if kind.min_seeds is not None and len(seeds) < kind.min_seeds:
        raise ValueError(
            f"seeds: the keeping objective {kind.name!r} needs at least {kind.min_seeds} seeds, "
            f"got {len(seeds)}"
        )


def _flat_param(name: str) -> str:
    """A parameter's name in the flat saved form (``"target.interval"``: ``target_update_interval``)."""
    family, _, key = name.partition(".")
    return (flat_name(family, key) or name) if key else name


class TuneSpace(_Strict):
    """A validated search space (see the module docstring and ``docs/tuning.md``)."""

    name: str
    description: str = ""
    env: str = "CartPole-v1"
    env_options: dict[str, Any] = Field(default_factory=dict)
    teacher: str | None = None
    teacher_options: dict[str, Any] = Field(default_factory=dict)
    seeds: list[Annotated[int, Field(ge=0)]]
    budget: Annotated[int, Field(gt=0)]
    evaluation: Evaluation = Field(default_factory=Evaluation)
    objective: Objective = Field(default_factory=Objective)
    sampler: Sampler = Field(default_factory=Sampler)
    pruner: Pruner = Field(default_factory=Pruner)
    base: dict[str, Any] = Field(default_factory=dict)
    params: dict[str, Param]

    @model_validator(mode="before")
    @classmethod
    def _flat_names(cls, data: Any) -> Any:
        """``base`` and ``params`` in the flat saved form: a family's table (``target = { update =
        ... }``) or dotted parameter name (``[params."target.interval"]``) as its flat name
        (``target_update_interval``, the trial's parameter name); a flat name given warns."""
        if not isinstance(data, Mapping):
            return data
        data = dict(data)
        base = data.get("base")
        if isinstance(base, Mapping):
            warn_flat_names(base, stacklevel=4)
            data["base"] = flatten_names(nest_names(base))
        params = data.get("params")
        if isinstance(params, Mapping):
            warn_flat_names(params, stacklevel=4)
            data["params"] = {_flat_param(name): value for name, value in params.items()}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> TuneSpace:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", self.name):
            raise ValueError(f"name: expected letters, digits, '_', '.' or '-', got {self.name!r}")
        if len(self.seeds) < MIN_SEEDS:
            raise ValueError(f"seeds: expected at least {MIN_SEEDS} seeds, got {self.seeds}")
        _check_objective_seeds(self.objective.name, self.seeds)
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: expected distinct seeds, got {self.seeds}")
        if not self.params:
            raise ValueError("params: expected at least one parameter")
        fields = DDQNConfig.accepted_names()
        for name in self.params:
            if name not in fields:
                raise ValueError(f"params.{name}: not a DDQNConfig field")
            if name in FORCED_FIELDS:
                raise ValueError(f"params.{name}: set by the space (budget, [evaluation]), not tunable")
        for name in self.base:
            if name == "preset":
                continue
            if name not in fields:
                raise ValueError(f"base.{name}: not a DDQNConfig field")
            if name in FORCED_FIELDS:
                raise ValueError(f"base.{name}: set by the space (budget, [evaluation]); remove it")
        return self

    def with_objective(self, name: str) -> TuneSpace:
        """The same space judged by objective ``name``.

        Raises
        ------
        ConfigError
            An unknown name (the known ones listed), or a keeping objective on fewer than 5 seeds.
        """
        try:
            _check_objective_seeds(name, self.seeds)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        return self.model_copy(update={"objective": self.objective.model_copy(update={"name": name})})

    @property
    def report_every(self) -> int:
        """Environment steps between intermediate values (``objective.report_every`` or budget / 10)."""
        return self.objective.report_every or max(1, self.budget // 10)

    def base_config(self, **params: Any) -> DDQNConfig:
        """A trial's ``DDQNConfig``: the base (or its preset), then ``params``, then the forced fields."""
        return self.config(params, forced=True)

    def config(self, params: Mapping[str, Any], forced: bool = True) -> DDQNConfig:
        """The base (its preset, then its fields), then ``params``; with ``forced``, the budget and
        evaluation fields of :meth:`forced` on top (a trial's config; without: a preset's)."""
        base = dict(self.base)
        preset = base.pop("preset", None)
        values = {**base, **params, **(self.forced() if forced else {})}
        if preset is not None:
            return DDQNConfig.preset(preset, **nest_names(values))  # nested: no deprecation warning
        return DDQNConfig.from_dict(values)

    def forced(self) -> dict[str, Any]:
        """The fields every trial gets from the budget and the evaluation settings."""
        ev = self.evaluation
        return {
            "episodes": self.budget,  # every episode is at least one step: the budget ends first
            "max_env_steps": self.budget,
            "stop_on_solved": False,
            "evaluation": {
                "every": 0 if ev.every_steps else ev.every,
                "every_steps": ev.every_steps,
                "episodes": ev.episodes,
                "seed": ev.seed,
                "final": True,
                "stop_threshold": None,
            },
        }

    def check(self) -> None:
        """Build the base config and each parameter's extreme values (``ValueError`` names a bad one)."""
        self.base_config()
        for name, p in self.params.items():
            values = p.choices if p.type == "categorical" else [p.low, p.high]
            for v in values or []:
                v = int(v) if p.type == "int" else v  # type: ignore[arg-type]
                try:
                    self.base_config(**{name: v})
                except ValidationError as exc:
                    lines = [m.removeprefix(f"{name}: ") for m in validation_messages(exc)]
                    raise ValueError(f"params.{name}: at {v!r}: {'; '.join(lines)}") from None


def choice_label(choice: Choice) -> Scalar:
    """What Optuna stores for a categorical choice: the scalar itself, a list as its JSON text."""
    return json.dumps(choice) if isinstance(choice, list) else choice


def choice_value(param: Param, label: Scalar) -> Choice:
    """The choice whose label is ``label`` (lists come back from their JSON text)."""
    for c in param.choices or []:
        if choice_label(c) == label:
            return c
    raise ValueError(f"{label!r} is not one of the choices {param.choices}")


def resolve_space_path(space: str | Path) -> Path:
    """A path as given, or a name resolved to ``studies/tune/NAME.toml``."""
    path = Path(space)
    if path.suffix == ".toml" or path.exists() or len(path.parts) > 1:
        return path
    return SPACES_DIR / f"{space}.toml"


def load_space(space: str | Path) -> TuneSpace:
    """Read and validate a space file (a path, or a name in ``studies/tune/``).

    Raises
    ------
    SpaceError
        Malformed TOML or an invalid space (one line per problem).
    FileNotFoundError
        No such file.
    """
    path = resolve_space_path(space)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        data = tomllib.loads(read_input_text(path))  # (not UTF-8, too large: InputFileError)
    except tomllib.TOMLDecodeError as exc:
        raise SpaceError(str(path), [f"invalid TOML: {exc}"]) from None
    data.setdefault("name", re.sub(r"\.toml$", "", path.name))
    return parse_space(data, source=str(path))


def parse_space(data: Mapping[str, Any], source: str = "<space>") -> TuneSpace:
    """Validate a space given as a mapping (the parsed TOML); also builds its configs."""
    try:
        space = TuneSpace.model_validate(dict(data))
    except ValidationError as exc:
        raise SpaceError(source, validation_messages(exc, model=TuneSpace)) from None
    try:
        space.check()
    except ValidationError as exc:
        raise SpaceError(source, ["base." + m for m in validation_messages(exc)]) from None
    except ValueError as exc:
        raise SpaceError(source, [str(exc)]) from None
    return space
