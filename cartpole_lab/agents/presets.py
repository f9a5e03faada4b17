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
    known_presets()                                      # ('dqfd', 'fast-reach', 'jsrl', 'seed-report')
    cfg = DDQNConfig.preset("fast-reach", episodes=200)  # the preset, one field overridden

A preset is named by what its report shows it does (:func:`name_problems`: a name that claims
keeping, ``stable``, ``keeps``, ``stays``, needs its report's method to stay solved). A renamed
preset keeps its old names for one release (``deprecated_names``): ``stable`` is ``fast-reach``
(report/stability: 0/10 seeds keep the threshold), with a :class:`DeprecatedPresetWarning`; the
old name stays the name study runs record (:func:`saved_name`), so their run ids do not change.
"""

from __future__ import annotations

import csv
import json
import re
import tomllib
import warnings
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from cartpole_lab.agents.flat_names import DeprecatedNameWarning, flatten_names, warn_flat_names
from cartpole_lab.csv_tables import resolve_table
from cartpole_lab.errors import ConfigError

PRESETS_FILE = "presets.toml"
"""The presets' file name inside the :mod:`cartpole_lab.agents` package."""

NOT_MEASURED = "no committed report measures it"
"""What the description of a preset without a ``report`` says (and then it quotes no number)."""

_NUMBER = re.compile(r"(?<![\w.])\d{1,3}(?:,\d{3})+(?:\.\d+)?(?![\w])|(?<![\w.,])\d+(?:\.\d+)?(?![\w])")
"""A number as a description or a report writes it: ``0.42``, ``296.2``, ``10,607``, each side of
``10/10``; not the digits of a name (``CartPole-v1``)."""


_KEEPING_CLAIM = re.compile(r"stab|keep|stay|robust", re.IGNORECASE)
"""Words of a preset name that claim it keeps what it learns (``stable``, ``keeps``, ``stays-solved``)."""


class DeprecatedPresetWarning(DeprecatedNameWarning):
    """A renamed preset was asked for by its old name (it still resolves, for one release)."""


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
    method : str
        The report's method that ran the preset (``""``: not said); its row decides whether a name
        that claims keeping is earned (:func:`name_problems`).
    deprecated_names : tuple of str
        Old names it still answers to, with a :class:`DeprecatedPresetWarning` (one release).
    """

    name: str
    description: str
    source: str
    config: dict[str, Any] = field(default_factory=dict)
    report: str = ""
    method: str = ""
    deprecated_names: tuple[str, ...] = ()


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
        for key in ("report", "method"):
            if not isinstance(table.get(key, ""), str):
                raise ConfigError(f"{source}: {name}.{key}: expected a string")
        old = table.get("deprecated_names", [])
        if not (isinstance(old, list) and all(isinstance(n, str) for n in old)):
            raise ConfigError(f"{source}: {name}.deprecated_names: expected a list of names")
        warn_flat_names(config)
        extra = sorted(
            set(table) - {"description", "source", "config", "report", "method", "deprecated_names"}
        )
        if extra:
            raise ConfigError(f"{source}: {name}: unknown key(s) {', '.join(extra)}")
        out[name] = Preset(
            name,
            table["description"],
            table["source"],
            flatten_names(config),
            str(table.get("report", "")),
            str(table.get("method", "")),
            tuple(old),
        )
    taken = set(out)
    for preset in out.values():
        for old_name in preset.deprecated_names:
            if old_name in taken:
                raise ConfigError(f"{source}: {preset.name}.deprecated_names: {old_name!r} is already a name")
            taken.add(old_name)
    return out


def deprecated_presets(presets: Mapping[str, Preset] | None = None) -> dict[str, str]:
    """Each old name of a renamed preset: its new name (``{"stable": "fast-reach"}``)."""
    presets = load_presets() if presets is None else presets
    return {old: p.name for p in presets.values() for old in p.deprecated_names}


def preset_deprecation_message(old: str, new: str) -> str:
    """The warning for the old name ``old`` of preset ``new``."""
    return (
        f"preset {old!r} is deprecated: it is named {new!r} now (named by what its report shows it "
        f"does); the old name goes in a later release"
    )


def known_presets() -> tuple[str, ...]:
    """Names of the shipped presets, sorted."""
    return tuple(sorted(load_presets()))


def get_preset(name: str) -> Preset:
    """The shipped preset ``name`` (an old name of a renamed one: with a :class:`DeprecatedPresetWarning`).

    Raises
    ------
    ValueError
        Unknown name; the message lists the known ones.
    """
    presets = load_presets()
    renamed = deprecated_presets(presets)
    if name in renamed:
        warnings.warn(preset_deprecation_message(name, renamed[name]), DeprecatedPresetWarning, stacklevel=2)
        return presets[renamed[name]]
    if name not in presets:
        old = f"; deprecated: {', '.join(sorted(renamed))}" if renamed else ""
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(sorted(presets))}{old})")
    return presets[name]


def saved_name(name: str) -> str:
    """The name a study run records for preset ``name``: a renamed preset's first old name (this
    release's saved form, so the ids of runs on disk do not change), else ``name`` itself."""
    presets = load_presets()
    preset = presets.get(name) or presets.get(deprecated_presets(presets).get(name, ""))
    if preset is None or not preset.deprecated_names:
        return name
    return preset.deprecated_names[0]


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


def _stays_solved(report_dir: Path, method: str) -> bool | None:
    """The report's verdict on whether ``method`` stays solved (``None``: the report does not say)."""
    digest = json.loads((report_dir / "report.json").read_text(encoding="utf-8"))
    cost = resolve_table(digest.get("cost", []), report_dir)  # the rows of tables/cost.csv, or inline
    rows = [r for r in cost if r.get("method") == method and "stays_solved" in r]
    return bool(rows[0]["stays_solved"]) if rows else None


def claims_keeping(name: str) -> bool:
    """Whether a preset name claims it keeps what it learns (``stable``, ``keeps``, ``stays``, ``robust``)."""
    return bool(_KEEPING_CLAIM.search(name))


def name_problems(preset: Preset, checkout: str | Path = ".") -> list[str]:
    """What is wrong with a preset's name as a claim (``[]``: nothing).

    A name that claims keeping what was learned (``stable``, ``keeps``, ``stays``, ``robust``)
    needs a ``report`` and ``method`` whose row in that report stays solved (the report's own
    verdict: at least 90% of the seeds with stability >= 0.9 and the last checkpoint at the
    threshold). An old name is not checked: it is kept for one release only so that files resolve.
    """
    if not claims_keeping(preset.name):
        return []
    if not (preset.report and preset.method):
        return [f"{preset.name}: the name claims keeping; name the report and method that show it"]
    report_dir = Path(checkout) / preset.report
    if not (report_dir / "report.json").is_file():
        return [f"{preset.name}: {preset.report}: no report.json (not a built study report)"]
    verdict = _stays_solved(report_dir, preset.method)
    if verdict is None:
        return [f"{preset.name}: {preset.report} has no stays-solved verdict for method {preset.method!r}"]
    if not verdict:
        where = f"in {preset.report} {preset.method}"
        return [f"{preset.name}: the name claims keeping, but {where} does not stay solved"]
    return []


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
    if preset.report not in preset.description:
        return [f"{preset.name}: the description does not name its report {preset.report}"]
    return [
        f"{preset.name}: {n} is not a number of {preset.report}" for n in numbers if not _quoted(n, values)
    ]
