"""The files a report reads and writes besides its digest: the study spec in, the CSV tables out."""

from __future__ import annotations

import tomllib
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
