"""Study specifications: a TOML file validated by pydantic models into a :class:`StudySpec`.

A study names its methods (controllers, evaluated only, and agents, trained then evaluated), the
environment variants they run on, the seeds, the training budget and the evaluation protocol.
``[quick]`` overrides some of these for smoke tests and CI. See ``docs/studies.md`` for the format.

Every mistake is reported as one :class:`StudySpecError` whose lines each name the path of the
bad key and what was expected, e.g. ``methods[2].lr: expected a positive number, got "fast"``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import re
import tomllib
import types
import typing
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
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from cartpole_lab.model.params import CartPoleParams

OWN_CONDITION = "variant"
"""``final.csv``'s ``condition`` of the run's own environment (evaluation conditions have their names)."""

MIN_FINAL_EPISODES = 100
"""Smallest final evaluation of a full (non-quick) study: statistics need full 100-episode windows."""

Name = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$", max_length=64)]
PositiveInt = Annotated[int, Field(gt=0)]
NonNegativeInt = Annotated[int, Field(ge=0)]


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


class StudySpecError(ValueError):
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


# --- physical parameters: one optional field per CartPoleParams field --------------------------


def _params_model() -> type[BaseModel]:
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(CartPoleParams):
        annotation = str if f.name == "integrator" else float
        fields[f.name] = (annotation | None, None)
    return create_model("PhysicalParams", __base__=_Strict, **fields)


PhysicalParams = _params_model()
"""Validated subset of :class:`CartPoleParams` fields (unset fields keep CartPole-v1's values)."""


def _check_params(value: BaseModel | None) -> BaseModel | None:
    if value is not None:
        CartPoleParams(**value.model_dump(exclude_none=True))  # ValueError names the bad field
    return value


# --- sections ------------------------------------------------------------------------------------


class EnvSpec(_Strict):
    """An environment: Gymnasium id, physical parameters and effect options."""

    env: str = "CartPole-v1"
    """Gymnasium id: ``CartPole-v1`` or one of ``cartpole_lab/...``."""
    params: PhysicalParams | None = None  # type: ignore[valid-type]
    """The true plant's physical parameters (unset ones: CartPole-v1's)."""
    design_params: PhysicalParams | None = None  # type: ignore[valid-type]
    """The model that model-based designs (controllers, teachers) believe; default: the plant's."""
    options: dict[str, Any] = Field(default_factory=dict)
    """Keyword arguments of the environment (noise, pushes, latency, randomization, ...)."""

    @field_validator("params", "design_params")
    @classmethod
    def _valid_plant(cls, value: BaseModel | None) -> BaseModel | None:
        return _check_params(value)


class EvalCondition(EnvSpec):
    """A named environment of the final evaluation only."""

    name: Name


class Variant(EnvSpec):
    """An environment variant the methods run on (train and evaluate)."""

    name: Name
    shaping: dict[str, Any] = Field(default_factory=dict)
    """Reward shaping of agents' training (metrics always use the original reward)."""


class Training(_Strict):
    """Training budget of an agent run (controllers ignore it)."""

    episodes: PositiveInt = 300
    """Training episodes (the report's budget: 300)."""
    max_env_steps: PositiveInt | None = None
    """Optional cap on environment steps (teacher steps included); the run stops at whichever comes first."""


class TrainingOverride(_Strict):
    """Part of :class:`Training`: only the keys given replace the study's."""

    episodes: PositiveInt | None = None
    max_env_steps: PositiveInt | None = None


class Evaluation(_Strict):
    """Evaluation protocol: greedy evaluations during training and a final evaluation."""

    every: PositiveInt = 10
    """Greedy evaluation after every ``every`` training episodes (agents)."""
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
    episodes: PositiveInt | None = None
    final_episodes: PositiveInt | None = None
    seed: NonNegativeInt | None = None
    selection_seed: NonNegativeInt | None = None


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
    ensemble: bool = True
    """Let a trainer that supports it train this method's seeds together in one process."""


Method = Annotated[ControllerMethod | AgentMethod, Field(discriminator="kind")]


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
    _quick: bool = PrivateAttr(False)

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
        variant_names = {v.name for v in self.variants}
        known = ", ".join(sorted(variant_names))
        for i, m in enumerate(self.methods):
            for n in m.variants or ():
                if n not in variant_names:
                    raise ValueError(f"methods[{i}].variants: unknown variant {n!r} (variants: {known})")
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
        if q.variants is not None:
            data["variants"] = [v for v in data["variants"] if v["name"] in q.variants]
            for m in data["methods"]:
                if "variants" in m:
                    m["variants"] = [v for v in m["variants"] if v in q.variants]
        data["training"].update(q.training.model_dump(exclude_none=True))
        data["evaluation"].update(q.evaluation.model_dump(exclude_none=True))
        for m in data["methods"]:
            if q.seeds is not None and "seeds" in m:
                m["seeds"] = m["seeds"][:1]  # a method's own seeds shrink to its first one
            m.update(copy.deepcopy(q.overrides.get(m["name"], {})))
            if m["kind"] == "agent" and "training" in m:
                m["training"].update(q.training.model_dump(exclude_none=True))
        data["quick"] = {}
        spec = _validate(data, f"{self.name} [quick]", quick=True)
        spec._quick = True
        return spec


def _require_unique(values: Iterable[Any], what: str) -> None:
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            raise ValueError(f"duplicate {what} {v!r}")
        seen.add(v)


# --- loading and error messages -------------------------------------------------------------------


def load_study(path: str | Path, quick: bool = False) -> StudySpec:
    """Read and validate a study file; with ``quick``, apply its ``[quick]`` section.

    Raises
    ------
    StudySpecError
        Malformed TOML (file and line) or a spec that fails validation (path of each bad key).
    FileNotFoundError
        No such file.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudySpecError(*_toml_problem(path, text, exc)) from None
    spec = parse_study(data, source=str(path))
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


def parse_study(data: Mapping[str, Any], source: str = "<study>") -> StudySpec:
    """Validate a study given as a mapping (the parsed TOML)."""
    return _validate(dict(data), source, quick=False)


def _validate(data: dict[str, Any], source: str, quick: bool) -> StudySpec:
    try:
        return StudySpec.model_validate(data, context={"quick": quick})
    except ValidationError as exc:
        raise StudySpecError(source, validation_messages(exc, model=StudySpec)) from None


def validation_messages(
    exc: ValidationError, prefix: str = "", model: type[BaseModel] | None = None
) -> list[str]:
    """One ``path: expected ..., got ...`` line per error of a pydantic ``ValidationError``.

    Parameters
    ----------
    exc : ValidationError
        The error (of a study spec or of any method's configuration model).
    prefix : str
        Path of the validated object inside the study, e.g. ``"methods[2]"``.
    model : pydantic model class, optional
        The model that was validated: a type error on a constrained field then says so
        (``expected a positive number, got "fast"`` rather than ``expected a number``).
    """
    lines = []
    for err in exc.errors(include_url=False):
        loc = _location(err["loc"], prefix)
        message = _explain(err, _sign_constraint(model, err["loc"]) if model is not None else None)
        if err["type"] == "value_error":  # a model's own check naming its field: "lr: expected ..."
            loc, message = attach_field(loc, message)
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = f"{loc}.{err.get('ctx', {}).get('discriminator', 'kind').strip(chr(39))}"
        lines.append(f"{loc}: {message}" if loc else message)
    return lines


def attach_field(path: str, message: str) -> tuple[str, str]:
    """Move a field named at the start of ``message`` (``"lr: ..."``, ``"CartPoleParams.dt: ..."``)
    into ``path``: ``("methods[1]", "lr: expected ...")`` -> ``("methods[1].lr", "expected ...")``."""
    field = re.match(r"^(?:[A-Z]\w*\.)?([a-z_][a-z0-9_]*): (.*)$", message, re.S)
    if not field:
        return path, message
    return (f"{path}.{field.group(1)}" if path else field.group(1)), field.group(2)


_TAGS = {"controller", "agent"}


def _location(loc: Sequence[Any], prefix: str = "") -> str:
    text = prefix
    parts = list(loc)
    for i, part in enumerate(parts):
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in _TAGS and i > 0 and isinstance(parts[i - 1], int):
            continue  # the discriminated union's tag is not a key of the file
        elif part.startswith("function-") or part in ("list[...]",):
            continue
        else:
            text += f".{part}" if text else str(part)
    return text


def _sign_constraint(model: Any, loc: Sequence[Any]) -> str | None:
    """``"positive"`` / ``"non-negative"`` when the field at ``loc`` of ``model`` has ``gt=0`` / ``ge=0``."""
    current: Any = model
    info = None
    for part in loc:
        current = _unwrap(current)
        if isinstance(part, int):
            if typing.get_origin(current) not in (list, tuple):
                return None
            current = typing.get_args(current)[0]
            continue
        if typing.get_origin(current) in (typing.Union, types.UnionType):
            members = [m for m in typing.get_args(current) if _is_model(m) and _tag(m) == part]
            if members:  # the discriminated union's tag
                current = members[0]
                continue
        if not _is_model(current) or part not in current.model_fields:
            return None
        info = current.model_fields[part]
        current = info.annotation
    if info is None:
        return None
    metadata = list(info.metadata)
    tp = info.annotation
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = args[0] if len(args) == 1 else tp
    if typing.get_origin(tp) is Annotated:
        for extra in typing.get_args(tp)[1:]:
            metadata.extend(getattr(extra, "metadata", [extra]))
    for meta in metadata:
        if getattr(meta, "gt", None) == 0:
            return "positive"
        if getattr(meta, "ge", None) == 0:
            return "non-negative"
    return None


def _unwrap(tp: Any) -> Any:
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _tag(model: type[BaseModel]) -> Any:
    field = model.model_fields.get("kind")
    args = typing.get_args(field.annotation) if field is not None else ()
    return args[0] if args else None


_TYPE_ERRORS = {
    "int_type": "integer",
    "int_parsing": "integer",
    "int_from_float": "integer",
    "float_type": "number",
    "float_parsing": "number",
}

_EXPECTED = {
    "int_type": "expected an integer",
    "int_parsing": "expected an integer",
    "int_from_float": "expected an integer",
    "float_type": "expected a number",
    "float_parsing": "expected a number",
    "string_type": "expected a string",
    "bool_type": "expected true or false",
    "list_type": "expected a list",
    "dict_type": "expected a table",
    "model_type": "expected a table",
    "model_attributes_type": "expected a table",
    "finite_number": "expected a finite number",
}


def _explain(err: Mapping[str, Any], sign: str | None = None) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = f", got {_show(err.get('input'))}"
    if sign and kind in _TYPE_ERRORS:
        return f"expected a {sign} {_TYPE_ERRORS[kind]}{got}"
    if kind == "missing":
        return "missing required key"
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "union_tag_not_found":
        return "missing required key (expected one of 'controller', 'agent')"
    if kind == "union_tag_invalid":
        tags = ctx.get("expected_tags", "")
        found = ctx.get("tag")
        return f"expected one of {tags}" + (f", got {_show(found)}" if found is not None else "")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        return _bound(kind, ctx) + got
    if kind == "literal_error":
        return f"expected one of {ctx.get('expected', '')}{got}"
    if kind == "string_pattern_mismatch":
        return f"expected a name of letters, digits and _ . + - (starting with a letter or digit){got}"
    if kind == "too_short":
        return f"expected at least {ctx.get('min_length')} item(s){got}"
    if kind == "value_error":
        return str(ctx.get("error", err.get("msg", "")))
    if kind in _EXPECTED:
        return _EXPECTED[kind] + got
    return f"{err.get('msg', kind)[0].lower()}{err.get('msg', kind)[1:]}{got}"


def _bound(kind: str, ctx: Mapping[str, Any]) -> str:
    for key in ("gt", "ge", "lt", "le"):
        if key in ctx:
            value = ctx[key]
            break
    else:  # pragma: no cover - pydantic always gives the bound
        return "out of range"
    if kind == "greater_than" and value == 0:
        return "expected a positive number"
    if kind == "greater_than_equal" and value == 0:
        return "expected a non-negative number"
    words = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    return f"expected a number {words[kind]} {value}"


def _show(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def study_name_from_path(path: str | Path) -> str:
    """``studies/baselines.toml`` -> ``baselines``."""
    return re.sub(r"\.toml$", "", Path(path).name)
