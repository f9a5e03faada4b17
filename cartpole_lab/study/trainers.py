"""The registry of study trainers: what ``trainer = "NAME"`` of an agent method names.

The built-in trainers are a static table of entry points (:data:`BUILTIN_TRAINERS`, resolved on
first use); a plugin adds one with :func:`register_trainer`, or a study names any
``package.module:callable`` (a :class:`TrainerEntry` or a plain :class:`Trainer`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from cartpole_lab.entry_points import resolve
from cartpole_lab.errors import ConfigError
from cartpole_lab.study.context import RunContext, TrainedAgent

BUILTIN_TRAINERS: dict[str, str] = {
    "hill-climbing": "cartpole_lab.study.agent_trainers:HILL_CLIMBING",
    "ddqn": "cartpole_lab.study.agent_trainers:DDQN",
}
"""Built-in trainer names and the entry points of their :class:`TrainerEntry`."""


@dataclass(frozen=True)
class TrainerEntry:
    """A registered trainer.

    Attributes
    ----------
    name : str
        Name used in study files (``trainer = "ddqn"``).
    train : Trainer
        Trains one run.
    validate : pydantic model class or callable, optional
        The hyper-parameters' model (validated with ``model_validate(options)``; best: the
        messages then know each field's constraints), or ``validate(options)`` raising
        ``pydantic.ValidationError`` / ``ValueError``. Called before anything runs, so errors
        point at ``methods[i].<key>``.
    train_ensemble : callable, optional
        ``train_ensemble(ctxs) -> list[TrainedAgent | BaseException]``: trains the runs of several
        seeds of one method and variant together (one process, batched). A seed's result must not
        depend on which other seeds are in ``ctxs``; an exception in the list fails that run only.
    """

    name: str
    train: Callable[[RunContext], TrainedAgent]
    validate: type[BaseModel] | Callable[[dict[str, Any]], Any] | None = None
    train_ensemble: Callable[[list[RunContext]], list[TrainedAgent | BaseException]] | None = None
    shaping: bool = True
    """Whether the trainer applies ``ctx.shaping``; if not, a variant with shaping fails preflight."""
    resolve: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    """``resolve(options) -> options`` as they will run (e.g. a ``preset`` filled in), applied when
    the study expands into runs, so each run's config holds the values that ran."""


_TRAINERS: dict[str, TrainerEntry] = {}


def register_trainer(
    name: str,
    train: Callable[[RunContext], TrainedAgent],
    *,
    validate: type[BaseModel] | Callable[[dict[str, Any]], Any] | None = None,
    train_ensemble: Callable[[list[RunContext]], list[TrainedAgent | BaseException]] | None = None,
    shaping: bool = True,
) -> TrainerEntry:
    """Register a trainer under ``name`` (see :class:`TrainerEntry`); returns the entry."""
    entry = TrainerEntry(name, train, validate, train_ensemble, shaping)
    _TRAINERS[name] = entry
    return entry


def known_trainers() -> list[str]:
    """Registered trainer names."""
    return sorted({*BUILTIN_TRAINERS, *_TRAINERS})


def get_trainer(name: str) -> TrainerEntry:
    """The trainer registered as ``name``, or the object at ``package.module:callable``.

    The object at a ``module:callable`` path may be a :class:`TrainerEntry` or a plain trainer.

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones) or a path that does not import.
    """
    if name in _TRAINERS:
        return _TRAINERS[name]
    if name in BUILTIN_TRAINERS:
        builtin: TrainerEntry = resolve(BUILTIN_TRAINERS[name])
        return builtin
    if ":" in name:
        try:
            obj = resolve(name)
        except (ImportError, AttributeError, ValueError) as exc:
            raise ConfigError(f"trainer {name!r} cannot be imported ({exc})") from None
        return obj if isinstance(obj, TrainerEntry) else TrainerEntry(name, obj)
    known = ", ".join(known_trainers())
    raise ConfigError(f"unknown trainer {name!r} (known: {known})")


def supports_ensemble(trainer: str) -> bool:
    """Whether the trainer trains several seeds at once."""
    try:
        return get_trainer(trainer).train_ensemble is not None
    except ValueError:
        return False
