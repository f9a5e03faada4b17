"""The files a report reads and writes besides its digest: the study spec in, the CSV tables out."""

from __future__ import annotations

import csv
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cartpole_lab.errors import StudyFileError


def read_spec(study: str | Path) -> tuple[str, str, dict[str, Any], str]:
    """(name, spec path, parsed spec, spec text) of a study given by TOML path, or by name (then
    ``""``, ``{}``, ``""``: the records' manifest holds the spec).

    Raises
    ------
    StudyFileError
        The TOML does not parse.
    """
    path = Path(study)
    if path.suffix == ".toml" or path.exists():
        text = path.read_text(encoding="utf-8")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise StudyFileError(f"{path}: invalid TOML: {exc}") from None
        name = str(data.get("name") or path.stem)
        return name, str(path), data, text
    return str(study), "", {}, ""


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Rows of flat dicts as CSV (full precision; NaN as ``nan``, never solved as ``inf``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            cells = (row.get(column, "") for column in columns)
            writer.writerow([repr(value) if isinstance(value, float) else value for value in cells])
    return path
