"""The flat names of :class:`~cartpole_lab.agents.config.DDQNConfig`'s nested families, for one release.

``DDQNConfig`` groups its knobs in three small configs: ``evaluation`` (``every``, ``every_steps``,
``episodes``, ``final``, ``seed``, ``stop_threshold``), ``target`` (``update``, ``interval``,
``tau``) and ``guidance`` (``steps``, ``schedule``, ``episodes``, ``stages``, ``threshold``). The
flat names of 0.1 (``eval_every``, ``target_update``, ``guided_steps``, ...) are still accepted
in Python keywords, presets, study files and tune spaces, with a :class:`DeprecatedNameWarning`
naming the new key. The flat form stays the saved form of this release: ``DDQNConfig.to_dict()``
(a model's ``metadata.json``) and a study run's options, whose hash is the run id, are written
flat (:func:`flatten_names`), so saved models load and runs on disk resume.

The CLI's flags keep their flat names (``--eval-every``): they are flags, not deprecated keys.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

from cartpole_lab.errors import ConfigError

FLAT_NAMES: dict[str, tuple[str, str]] = {
    "target_update": ("target", "update"),
    "target_update_interval": ("target", "interval"),
    "tau": ("target", "tau"),
    "eval_every": ("evaluation", "every"),
    "eval_every_steps": ("evaluation", "every_steps"),
    "eval_episodes": ("evaluation", "episodes"),
    "final_eval": ("evaluation", "final"),
    "eval_seed": ("evaluation", "seed"),
    "eval_stop_threshold": ("evaluation", "stop_threshold"),
    "guided_steps": ("guidance", "steps"),
    "guided_schedule": ("guidance", "schedule"),
    "guided_episodes": ("guidance", "episodes"),
    "guided_stages": ("guidance", "stages"),
    "guided_threshold": ("guidance", "threshold"),
}
"""Each flat (deprecated) name: its family and its key there (``eval_every``: ``evaluation.every``)."""

FAMILIES = ("target", "evaluation", "guidance")
"""The nested families, in the order of their fields."""

_FLAT_OF = {nested: flat for flat, nested in FLAT_NAMES.items()}


class DeprecatedNameWarning(DeprecationWarning):
    """A flat name of a nested family was used (``eval_every`` for ``evaluation.every``)."""


def flat_name(family: str, key: str) -> str | None:
    """The flat name of ``family.key`` (``("evaluation", "every")``: ``"eval_every"``), or ``None``."""
    return _FLAT_OF.get((family, key))


def deprecation_message(flat: str) -> str:
    """The warning for the flat name ``flat``: it names the new key and how a file writes it."""
    family, key = FLAT_NAMES[flat]
    return (
        f"{flat} is deprecated: use {family}.{key} (in a study file, a preset or a tune space: "
        f"{family} = {{ {key} = ... }})"
    )


def warn_flat_names(options: Mapping[str, Any], stacklevel: int = 3) -> None:
    """A :class:`DeprecatedNameWarning` for each flat name in ``options``."""
    for name in options:
        if name in FLAT_NAMES:
            warnings.warn(deprecation_message(name), DeprecatedNameWarning, stacklevel=stacklevel)


def _family_values(value: Any) -> dict[str, Any] | None:
    """A family's given value as a dict (a dict, or a family config), else ``None`` (left to pydantic)."""
    if isinstance(value, Mapping):
        return dict(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    return None


def nest_names(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` with each flat name moved into its family (``eval_every`` → ``evaluation.every``),
    silently; a family given both ways keeps both (a key given twice raises :class:`ConfigError`)."""
    out: dict[str, Any] = {}
    moved: dict[str, dict[str, Any]] = {}
    for name, value in options.items():
        if name in FLAT_NAMES:
            family, key = FLAT_NAMES[name]
            moved.setdefault(family, {})[key] = value
        else:
            out[name] = value
    for family, values in moved.items():
        given = out.get(family, {})
        nested = _family_values(given)
        if nested is None:
            continue  # not a table: pydantic reports the family's value
        twice = sorted(set(nested) & set(values))
        if twice:
            names = ", ".join(f"{_FLAT_OF[(family, key)]} and {family}.{key}" for key in twice)
            raise ConfigError(f"given twice: {names}")
        out[family] = {**nested, **values}
    return out


def flatten_names(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` with each family table written as its flat names (``evaluation.every`` →
    ``eval_every``), the saved form; a family's key that has no flat name stays nested."""
    out: dict[str, Any] = {}
    for name, value in options.items():
        nested = _family_values(value) if name in FAMILIES else None
        if nested is None:
            out[name] = value
            continue
        rest = {}
        for key, item in nested.items():
            flat = flat_name(name, key)
            if flat is None:
                rest[key] = item
            else:
                out[flat] = item
        if rest:
            out[name] = rest
    return out
