"""The registry of study trainers: what ``trainer = "NAME"`` of an agent method names.

A name resolves, in this order, to a trainer registered with :func:`register_trainer`, a built-in
one (:data:`BUILTIN_TRAINERS`, a static table of entry points resolved on first use), or one an
installed package declares as an entry point of group :data:`TRAINER_GROUP`
(``[project.entry-points."cartpole_lab.trainers"]`` in its ``pyproject.toml``). A study may also
name a ``package.module:callable`` (a :class:`TrainerEntry` or a plain :class:`Trainer`), but
only when the user allows it (``allow_import=True``; ``--allow-import`` on the command line):
resolving such a path imports and calls whatever the study file names.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from cartpole_lab.entry_points import is_entry_point, resolve
from cartpole_lab.errors import ConfigError
from cartpole_lab.study.context import RunContext, TrainedAgent

BUILTIN_TRAINERS: dict[str, str] = {
    "hill-climbing": "cartpole_lab.study.agent_trainers:HILL_CLIMBING",
    "ddqn": "cartpole_lab.study.agent_trainers:DDQN",
}
"""Built-in trainer names and the entry points of their :class:`TrainerEntry`."""

TRAINER_GROUP = "cartpole_lab.trainers"
"""The ``importlib.metadata`` entry-point group where installed packages declare trainers."""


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


def installed_trainers() -> dict[str, importlib.metadata.EntryPoint]:
    """Trainers that installed packages declare in the entry-point group :data:`TRAINER_GROUP`."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=TRAINER_GROUP)}


def known_trainers() -> list[str]:
    """Trainer names: registered, built-in and declared by installed packages."""
    return sorted({*BUILTIN_TRAINERS, *_TRAINERS, *installed_trainers()})


def import_refusal(name: str) -> str:
    """Why ``name`` (a ``module:attribute`` path) is refused without ``allow_import``."""
    return (
        f"trainer {name!r} is a module:attribute path: resolving it imports and runs code the study "
        f"file names; refused unless --allow-import is given (or install it as an entry point of "
        f"group {TRAINER_GROUP})"
    )


def get_trainer(name: str, *, allow_import: bool = False) -> TrainerEntry:
    """The trainer called ``name`` (see the module's docstring for the order of the look-up).

    Parameters
    ----------
    name : str
        A registered, built-in or installed trainer's name, or ``package.module:callable``.
    allow_import : bool
        Resolve a ``package.module:callable`` path (which imports that module and trusts the
        object); refused by default. The object may be a :class:`TrainerEntry` or a plain trainer.

    Raises
    ------
    ConfigError
        Unknown name (the message lists the known ones), a module path without ``allow_import``,
        or a path or entry point that does not import.
    """
    if name in _TRAINERS:
        return _TRAINERS[name]
    if name in BUILTIN_TRAINERS:
        builtin: TrainerEntry = resolve(BUILTIN_TRAINERS[name])
        return builtin
    installed = installed_trainers()
    if name in installed:
        try:
            obj = installed[name].load()
        except (ImportError, AttributeError) as exc:
            raise ConfigError(
                f"trainer {name!r}: its entry point {installed[name].value!r} does not import ({exc})"
            ) from None
        return obj if isinstance(obj, TrainerEntry) else TrainerEntry(name, obj)
    if is_entry_point(name):
        if not allow_import:
            raise ConfigError(import_refusal(name))
        try:
            obj = resolve(name)
        except (ImportError, AttributeError, ValueError) as exc:
            raise ConfigError(f"trainer {name!r} cannot be imported ({exc})") from None
        return obj if isinstance(obj, TrainerEntry) else TrainerEntry(name, obj)
    known = ", ".join(known_trainers())
    raise ConfigError(f"unknown trainer {name!r} (known: {known})")


def supports_ensemble(trainer: str, *, allow_import: bool = False) -> bool:
    """Whether the trainer trains several seeds at once (``allow_import``: as :func:`get_trainer`)."""
    try:
        return get_trainer(trainer, allow_import=allow_import).train_ensemble is not None
    except ValueError:
        return False
