"""Named DDQN presets, read from the package's ``presets.toml``.

Each table of ``cartpole_lab/agents/presets.toml`` is one preset: ``description`` (one line),
``source`` (where its values come from: a tuning run, or "provisional, hand-set"), ``report``
(optional: the committed study report, e.g. ``"report/stability"``, whose numbers the description
quotes) and ``config`` (:class:`~cartpole_lab.agents.config.DDQNConfig` field names, the families
as tables, ``target = { update = "periodic", interval = 85 }``; the others keep their defaults; a
flat name such as ``target_update`` still works, with a deprecation warning). A description
states what its preset measured in the report it names, or, with no ``report``, says
:data:`NOT_MEASURED` and quotes no number: :func:`description_problems` checks it (every number
of the description must be one of the report's, at the description's precision).
``DDQNConfig.preset(name, **overrides)`` builds one; ``cartpole-lab train ddqn --preset NAME`` and a
study method's ``preset = "NAME"`` use the same file, all through :func:`merge_preset` (the preset's
values, then the given keys over them). ``cartpole-lab tune ... --save-preset NAME``
writes a table into it.

Example::

    from cartpole_lab.agents import DDQNConfig
    from cartpole_lab.agents.presets import known_presets
    known_presets()                                  # ('dqfd', 'jsrl', 'seed-report', 'stable')
    cfg = DDQNConfig.preset("stable", episodes=200)  # the preset, one field overridden
"""

from __future__ import annotations

import csv
import json
import re
import tomllib
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from cartpole_lab.agents.flat_names import flatten_names, warn_flat_names
from cartpole_lab.errors import ConfigError

PRESETS_FILE = "presets.toml"
"""The presets' file name inside the :mod:`cartpole_lab.agents` package."""

NOT_MEASURED = "no committed report measures it"
"""What the description of a preset without a ``report`` says (and then it quotes no number)."""

_NUMBER = re.compile(r"(?<![\w.])\d{1,3}(?:,\d{3})+(?:\.\d+)?(?![\w])|(?<![\w.,])\d+(?:\.\d+)?(?![\w])")
"""A number as a description or a report writes it: ``0.42``, ``296.2``, ``10,607``, each side of
``10/10``; not the digits of a name (``CartPole-v1``)."""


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
        ``DDQNConfig`` fields it sets (the rest keep their defaults), in the flat saved form.
    report : str
        The committed report (a folder relative to the checkout, e.g. ``report/stability``) whose
        numbers the description quotes; ``""`` where no committed report measures the preset.
    """

    name: str
    description: str
    source: str
    config: dict[str, Any] = field(default_factory=dict)
    report: str = ""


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
            raise ConfigError(f"{source}: {name}: expected a table, got {table!r}")
        config = table.get("config", {})
        if not isinstance(config, dict):
            raise ConfigError(f"{source}: {name}.config: expected a table")
        for key in ("description", "source"):
            if not isinstance(table.get(key), str):
                raise ConfigError(f"{source}: {name}.{key}: expected a string")
        if not isinstance(table.get("report", ""), str):
            raise ConfigError(f"{source}: {name}.report: expected a string")
        warn_flat_names(config)
        extra = sorted(set(table) - {"description", "source", "config", "report"})
        if extra:
            raise ConfigError(f"{source}: {name}: unknown key(s) {', '.join(extra)}")
        out[name] = Preset(
            name, table["description"], table["source"], flatten_names(config), str(table.get("report", ""))
        )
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
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(sorted(presets))})")
    return presets[name]


def preset_config(name: str) -> dict[str, Any]:
    """The ``DDQNConfig`` fields preset ``name`` sets (a copy); unknown name → ``ValueError``."""
    return dict(get_preset(name).config)


def merge_preset(name: Any, options: Mapping[str, Any], leave_out: Collection[str] = ()) -> dict[str, Any]:
    """The one way a preset is used: its values (but ``leave_out``), then ``options`` over them.

    Both are in the flat saved form (:func:`~cartpole_lab.agents.flat_names.flatten_names`), as
    is the result. ``name`` ``None``: ``options`` only. An unknown preset, or one that is not a name, raises
    ``ValueError``.
    """
    if name is None:
        return flatten_names(options)
    if not isinstance(name, str):
        raise ConfigError(f"expected a preset name, got {name!r}")
    values = preset_config(name)
    return {**{k: v for k, v in values.items() if k not in leave_out}, **flatten_names(options)}


# --- descriptions quote measured numbers ------------------------------------------------------------


def description_numbers(text: str) -> list[str]:
    """The numbers ``text`` quotes, as written (``"10,607"``, ``"0.42"``, ``"10"`` twice in ``10/10``)."""
    return _NUMBER.findall(text)


def _strings_and_numbers(x: Any) -> Iterator[float | str]:
    if isinstance(x, bool):
        return
    if isinstance(x, (int, float)):
        yield float(x)
    elif isinstance(x, str):
        yield x
    elif isinstance(x, dict):
        for v in x.values():
            yield from _strings_and_numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _strings_and_numbers(v)


def report_numbers(report_dir: str | Path) -> list[float]:
    """Every number of a committed report: its ``report.json``, ``tables/*.csv`` and ``index.md``.

    Raises
    ------
    FileNotFoundError
        ``report_dir`` has no ``report.json``.
    """
    root = Path(report_dir)
    digest = root / "report.json"
    if not digest.is_file():
        raise FileNotFoundError(f"{root}: no report.json (not a built study report)")
    texts: list[str] = []
    values: list[float] = []
    for x in _strings_and_numbers(json.loads(digest.read_text(encoding="utf-8"))):
        (texts if isinstance(x, str) else values).append(x)  # type: ignore[arg-type]
    for table in sorted(root.glob("tables/*.csv")):
        with table.open(newline="", encoding="utf-8") as fh:
            texts += [cell for row in csv.reader(fh) for cell in row]
    if (root / "index.md").is_file():
        texts.append((root / "index.md").read_text(encoding="utf-8"))
    for text in texts:
        try:
            values.append(float(text))
        except ValueError:
            values += [float(n.replace(",", "")) for n in description_numbers(text)]
    return [v for v in values if v == v and abs(v) != float("inf")]


def _quoted(number: str, values: list[float]) -> bool:
    """Whether a report value, rounded to the decimals ``number`` is written with, is ``number``."""
    decimals = len(number.split(".", 1)[1]) if "." in number else 0
    target = float(number.replace(",", ""))
    return any(abs(round(v, decimals) - target) <= 1e-9 * max(1.0, abs(target)) for v in values)


def description_problems(preset: Preset, checkout: str | Path = ".") -> list[str]:
    """What is wrong with a preset's description as a statement of measured numbers (``[]``: nothing).

    A preset with a ``report`` must name a built report under ``checkout`` and quote only numbers
    found in it (:func:`report_numbers`, at the precision the description writes them); one without
    must say :data:`NOT_MEASURED` and quote no number.
    """
    numbers = description_numbers(preset.description)
    if not preset.report:
        problems = (
            []
            if NOT_MEASURED in preset.description
            else [f"{preset.name}: no report, and the description does not say {NOT_MEASURED!r}"]
        )
        if numbers:
            problems.append(f"{preset.name}: no report, yet the description quotes {', '.join(numbers)}")
        return problems
    try:
        values = report_numbers(Path(checkout) / preset.report)
    except FileNotFoundError as exc:
        return [f"{preset.name}: {exc}"]
    if not numbers:
        return [f"{preset.name}: names {preset.report} but quotes none of its numbers"]
    return [
        f"{preset.name}: {n} is not a number of {preset.report}" for n in numbers if not _quoted(n, values)
    ]
