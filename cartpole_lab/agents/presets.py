"""Named DDQN presets, read from the package's ``presets.toml``.

Each table of ``cartpole_lab/agents/presets.toml`` is one preset: ``description`` (one line),
``source`` (where its values come from: a tuning run, or "provisional, hand-set") and ``config``
(:class:`~cartpole_lab.agents.config.DDQNConfig` field names; the others keep their defaults).
``DDQNConfig.preset(name, **overrides)`` builds one; ``cartpole-lab train ddqn --preset NAME`` and a
study method's ``preset = "NAME"`` use the same file. ``cartpole-lab tune ... --save-preset NAME``
writes a table into it.

Example::

    from cartpole_lab.agents import DDQNConfig
    from cartpole_lab.agents.presets import known_presets
    known_presets()                                  # ('dqfd', 'jsrl', 'seed-report', 'stable')
    cfg = DDQNConfig.preset("stable", episodes=200)  # the preset, one field overridden
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

PRESETS_FILE = "presets.toml"
"""The presets' file name inside the :mod:`cartpole_lab.agents` package."""


@dataclass(frozen=True)
class Preset:
    """One preset of the file.

    Attributes
    ----------
    name : str
        Its table name.
    description : str
        One line: what it is.
    source : str
        Where its values come from.
    config : dict
        ``DDQNConfig`` fields it sets (the rest keep their defaults).
    """

    name: str
    description: str
    source: str
    config: dict[str, Any] = field(default_factory=dict)


def presets_path() -> Path:
    """Path of the shipped ``presets.toml``."""
    return Path(str(resources.files("cartpole_lab.agents").joinpath(PRESETS_FILE)))


def load_presets(path: str | Path | None = None) -> dict[str, Preset]:
    """Every preset of ``path`` (default: the shipped file), by name.

    Raises
    ------
    ValueError
        A table without ``description``/``source`` strings or whose ``config`` is not a table.
    """
    source = Path(path) if path is not None else presets_path()
    with open(source, "rb") as fh:
        data = tomllib.load(fh)
    out: dict[str, Preset] = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"{source}: {name}: expected a table, got {table!r}")
        config = table.get("config", {})
        if not isinstance(config, dict):
            raise ValueError(f"{source}: {name}.config: expected a table")
        for key in ("description", "source"):
            if not isinstance(table.get(key), str):
                raise ValueError(f"{source}: {name}.{key}: expected a string")
        extra = sorted(set(table) - {"description", "source", "config"})
        if extra:
            raise ValueError(f"{source}: {name}: unknown key(s) {', '.join(extra)}")
        out[name] = Preset(name, table["description"], table["source"], dict(config))
    return out


def known_presets() -> tuple[str, ...]:
    """Names of the shipped presets, sorted."""
    return tuple(sorted(load_presets()))


def get_preset(name: str) -> Preset:
    """The shipped preset ``name``.

    Raises
    ------
    ValueError
        Unknown name; the message lists the known ones.
    """
    presets = load_presets()
    if name not in presets:
        raise ValueError(f"unknown preset {name!r} (known: {', '.join(sorted(presets))})")
    return presets[name]


def preset_config(name: str) -> dict[str, Any]:
    """The ``DDQNConfig`` fields preset ``name`` sets (a copy); unknown name → ``ValueError``."""
    return dict(get_preset(name).config)
