"""``--save-preset NAME``: the best trial's configuration written as a table of the presets file.

The presets file (``cartpole_lab/agents/presets.toml``, package data) holds one table per
preset: ``description``, ``source`` and a ``[NAME.config]`` table of ``DDQNConfig`` fields. The
writer replaces (or appends) the one table ``NAME`` and leaves the other tables' text as it is.
There is no TOML writer among the dependencies; the values of a config are scalars, strings,
booleans and lists, which :func:`toml_value` writes.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cartpole_lab.agents.flat_names import nest_names
from cartpole_lab.errors import ConfigError, InputFileError

PRESETS_PATH = Path(__file__).resolve().parents[1] / "agents" / "presets.toml"
"""The package's presets file."""

_HEADER = "# DDQN presets: one table per preset (description, source, [NAME.config] of DDQNConfig fields).\n"


def toml_value(value: Any) -> str:
    """One TOML value: a bool, int, float, string or list of those."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string (JSON escapes are TOML escapes)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # an inline table: a family such as target = { update = ... }
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items() if v is not None) + " }"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as a TOML value")


def preset_table(name: str, description: str, source: str, config: Mapping[str, Any]) -> str:
    """The text of table ``name`` (``None`` values are left out: TOML has no null)."""
    lines = [
        f"[{name}]",
        f"description = {toml_value(description)}",
        f"source = {toml_value(source)}",
        "",
        f"[{name}.config]",
    ]
    nested = nest_names(config)  # a family's keys as one inline table, never the deprecated flat names
    lines += [f"{k} = {toml_value(v)}" for k, v in nested.items() if v is not None]
    return "\n".join(lines) + "\n"


def _without_table(text: str, name: str) -> str:
    """``text`` less the table ``name`` and its sub-tables (from their header to the next other header)."""
    out: list[str] = []
    inside = False
    header = re.compile(r"^\s*\[\s*([^\]\s]+)\s*\]")
    for line in text.splitlines(keepends=True):
        m = header.match(line)
        if m:
            key = m.group(1).strip('"')
            inside = key == name or key.startswith(f"{name}.")
        if not inside:
            out.append(line)
    return "".join(out).rstrip("\n") + "\n"


def save_preset(
    name: str,
    config: Mapping[str, Any],
    *,
    description: str,
    source: str,
    path: str | Path = PRESETS_PATH,
) -> Path:
    """Write preset ``name`` into the presets file at ``path`` (created if missing); returns the path.

    Raises
    ------
    ValueError
        A name that is not a bare TOML key, or an existing file that is not valid TOML.
    """
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise ConfigError(f"preset name: expected letters, digits, '_' or '-', got {name!r}")
    path = Path(path)
    old = path.read_text(encoding="utf-8") if path.exists() else _HEADER
    try:
        before = tomllib.loads(old)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(f"{path}: invalid TOML: {exc}") from None
    kept = _without_table(old, name) if name in before else old.rstrip("\n") + "\n"
    text = kept + "\n" + preset_table(name, description, source, config)
    after = tomllib.loads(text)  # the writer's own check: the file still parses
    if {k: v for k, v in after.items() if k != name} != {k: v for k, v in before.items() if k != name}:
        raise InputFileError(f"{path}: rewriting table {name!r} would change other tables; edit it by hand")
    path.write_text(text, encoding="utf-8")
    return path


def read_preset_table(name: str, path: str | Path = PRESETS_PATH) -> dict[str, Any]:
    """Table ``name`` of the presets file as written (``description``, ``source``, ``config``)."""
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    if name not in data:
        raise ConfigError(f"{path}: no preset {name!r}")
    table: dict[str, Any] = data[name]
    return table
