"""Pydantic's validation errors worded for people: one ``path: expected ..., got ...`` line each.

The study specs (:mod:`cartpole_lab.study.spec`), the agents' configs
(:mod:`cartpole_lab.agents.config`), the physical parameters and effect options
(:class:`~cartpole_lab.model.CartPoleParams`, :class:`~cartpole_lab.envs.Effects`), a study's
preflight and the CLI all report a bad value through :func:`validation_messages`, so a field is
named the same way everywhere (``methods[1].lr: expected a positive number, got -1.0``,
``--lr: expected a positive number, got -1.0``, ``CartPoleParams.dt: expected a positive
number, got 0``, ``variants[0].params.dt: expected a positive number, got 0``).

- :func:`worded_errors` makes a pydantic dataclass's constructor raise
  :class:`InvalidValueError` worded so (instead of pydantic's multi-line text);
- :func:`build` validates a mapping into such a type with the same wording (the path prefixed);
- :func:`finite_number` is the one finite-number check (the CLI's number flags use it).
"""

from __future__ import annotations

import functools
import json
import math
import re
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, Field, Strict, TypeAdapter, ValidationError

from cartpole_lab.errors import ConfigError

T = TypeVar("T")

# --- the number types of the project's data (an ``int`` is taken as a ``float``; ``bool`` and
# text are refused, as a TOML or JSON value must already be a number) -----------------------------
FiniteNumber = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite number."""
PositiveNumber = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
"""A finite number > 0."""
NonNegativeNumber = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
"""A finite number >= 0."""
Steps = Annotated[int, Strict(), Field(ge=0)]
"""A non-negative integer number of steps (``True`` and ``1.5`` are refused)."""

MAX_DELAY_STEPS = 1_000
"""Longest delay, latency or history of an environment, steps (each is a buffer per episode)."""

DelaySteps = Annotated[int, Strict(), Field(ge=0, le=MAX_DELAY_STEPS)]
"""A delay, latency or history length: 0 to :data:`MAX_DELAY_STEPS` steps."""

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A finite number given as a number or as text (``"1e-3"``), as on a command line."""


class InvalidValueError(ConfigError):
    """A value its type refuses; ``problems`` holds one ``path: expected ..., got ...`` line each.

    The message is those lines joined by ``"; "`` (one line, as the CLI prints it).
    """

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def worded_errors(where: str = "") -> Callable[[type[T]], type[T]]:
    """Class decorator of a pydantic dataclass: its constructor raises :class:`InvalidValueError`.

    Its lines are those of :func:`validation_messages`, prefixed by ``where`` (for example
    ``"CartPoleParams"``: ``CartPoleParams.dt: expected a positive number, got 0``). Apply it
    above ``@pydantic.dataclasses.dataclass``. ``dataclasses.replace`` goes through the
    constructor, so it is worded alike; a value validated as part of a larger one (a study file,
    :func:`build`) keeps pydantic's errors, located in that value.
    """

    def decorate(cls: type[T]) -> type[T]:
        init = cls.__init__

        @functools.wraps(init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            try:
                init(self, *args, **kwargs)
            except ValidationError as exc:
                raise InvalidValueError(validation_messages(exc, prefix=where, model=cls)) from None

        setattr(cls, "__init__", __init__)  # noqa: B010 - replaces pydantic's generated __init__
        return cls

    return decorate


_ADAPTERS: dict[Any, TypeAdapter[Any]] = {}


def _adapter(kind: Any) -> TypeAdapter[Any]:
    """The (cached) pydantic validator of ``kind``."""
    adapter = _ADAPTERS.get(kind)
    if adapter is None:
        adapter = _ADAPTERS[kind] = TypeAdapter(kind)
    return adapter


def build(kind: type[T], data: Any, where: str = "") -> T:
    """``data`` (a mapping of fields, or already a ``kind``) validated into ``kind`` by pydantic.

    Raises
    ------
    InvalidValueError
        One line per problem, its path prefixed by ``where`` (``"effects"``:
        ``effects.sensor_noise.x: expected a non-negative number, got -1``).
    """
    try:
        return typing.cast(T, _adapter(kind).validate_python(data))
    except ValidationError as exc:
        raise InvalidValueError(validation_messages(exc, prefix=where, model=kind)) from None


def finite_number(value: Any, where: str = "") -> float:
    """``value`` (a number, or its text as on a command line) as a finite ``float``.

    The one finite-number check of the project's text: the CLI's number flags and types use it;
    the data's number types (:data:`FiniteNumber`, :data:`PositiveNumber`, ...) refuse ``nan``
    and ``inf`` by the same pydantic rule, worded alike (``expected a finite number, got nan``).

    Raises
    ------
    InvalidValueError
        ``"where: expected a finite number, got inf"`` (or ``expected a number``).
    """
    return build(FiniteFloat, value, where)


def validation_messages(exc: ValidationError, prefix: str = "", model: type | None = None) -> list[str]:
    """One ``path: expected ..., got ...`` line per error of a pydantic ``ValidationError``.

    Parameters
    ----------
    exc : ValidationError
        The error (of a study spec or of any method's configuration model).
    prefix : str
        Path of the validated object inside the study, e.g. ``"methods[2]"``.
    model : pydantic model class or pydantic dataclass, optional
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


_TAGS = {"controller", "agent", "sb3"}


def _location(loc: Sequence[Any], prefix: str = "") -> str:
    text = prefix
    parts = list(loc)
    for i, part in enumerate(parts):
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in _TAGS and i > 0 and isinstance(parts[i - 1], int):
            continue  # the discriminated union's tag is not a key of the file
        elif part.startswith("function-") or part in ("list[...]", "[key]"):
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
        fields = _fields(current)
        if part not in fields:
            return None
        info = fields[part]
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


def _fields(tp: Any) -> dict[str, Any]:
    """The pydantic fields of a model or a pydantic dataclass (else none)."""
    if _is_model(tp):
        return dict(tp.model_fields)
    return dict(getattr(tp, "__pydantic_fields__", None) or {}) if isinstance(tp, type) else {}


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
    "tuple_type": "expected a list",
    "dict_type": "expected a table",
    "mapping_type": "expected a table",
    "dataclass_type": "expected a table",
    "dataclass_exact_type": "expected a table",
    "unexpected_positional_argument": "unexpected positional argument",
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
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        return "unknown key"
    if kind == "union_tag_not_found":
        return "missing required key (expected one of 'controller', 'agent', 'sb3')"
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
    if kind == "too_long":
        return f"expected at most {ctx.get('max_length')} item(s){got}"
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
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # nan, inf: as Python and TOML spell them (JSON's NaN is neither)
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
