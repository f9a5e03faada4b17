"""Tables of flat rows as CSV files that read back as they were written (a report's ``tables/*.csv``).

:func:`write_table` writes rows at full precision (a float as its ``repr``, so NaN as ``nan`` and
infinity as ``inf``; ``True``/``False``; ``None`` as an empty cell). :func:`column_types` names
the kinds of value each column holds, and :func:`read_table` reads a file back with them, each
cell as the kind it was written from. A study report's digest (``report.json``) points at its
tables with :func:`table_reference` instead of holding a second copy of their rows, and
:func:`resolve_table` gives the rows back, so a reader of the digest sees the same rows either
way. A table whose cells would not read back exactly (a column mixing text with numbers that
look alike) gets no reference: its rows stay in the digest.
"""

from __future__ import annotations

import ast
import csv
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TABLE_KEY = "table"
"""The key of a table reference: the CSV's path relative to the digest's directory."""
COLUMNS_KEY = "columns"
"""The key of a table reference's column kinds (:func:`column_types`)."""

_INTEGER = re.compile(r"-?\d+")
_KINDS = {
    bool: "bool",
    int: "int",
    float: "float",
    str: "str",
    list: "list",
    tuple: "list",
    type(None): "none",
}


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars as Python's (what a CSV cell and JSON hold)."""
    item = getattr(value, "item", None)
    return item() if callable(item) and not isinstance(value, (list, tuple, str)) else value


def _cell(value: Any) -> Any:
    value = _plain(value)
    return repr(value) if isinstance(value, float) else value


def write_table(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Rows of flat dicts as CSV, columns in order of first appearance (full precision)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(column)) for column in columns])
    return path


def column_types(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[str]]:
    """Per column, the kinds of value it holds (``"bool"``, ``"int"``, ``"float"``, ``"str"``,
    ``"list"``, ``"none"``; ``"none"`` also for a row without the column), sorted."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    kinds: dict[str, set[str]] = {column: set() for column in columns}
    for row in rows:
        for column in columns:
            value = _plain(row.get(column))
            kinds[column].add(_KINDS.get(type(value), "str"))
    return {column: sorted(found) for column, found in kinds.items()}


def _decode(text: str, kinds: Sequence[str]) -> Any:
    """One cell back as the kind it was written from (the first of ``kinds`` that reads it)."""
    if text == "" and "none" in kinds:
        return None
    if "bool" in kinds and text in ("True", "False"):
        return text == "True"
    if "int" in kinds and _INTEGER.fullmatch(text):
        return int(text)
    if "float" in kinds:
        try:
            return float(text)
        except ValueError:
            pass
    if "list" in kinds and text.startswith("["):
        return ast.literal_eval(text)
    return text


def read_table(path: Path, types: Mapping[str, Sequence[str]]) -> list[dict[str, Any]]:
    """The rows of a CSV written by :func:`write_table`, each cell of the kind ``types`` names."""
    with path.open(newline="", encoding="utf-8") as handle:
        return [
            {column: _decode(text, types.get(column, ("str",))) for column, text in row.items()}
            for row in csv.DictReader(handle)
        ]


def _same(a: Any, b: Any) -> bool:
    """Equal as JSON would hold them (NaN equal to NaN, ``1`` not ``1.0``, ``True`` not ``1``)."""

    def text(x: Any) -> str:
        return json.dumps(x, sort_keys=True, default=_plain)

    return text(a) == text(b)


def table_reference(
    directory: Path, relative: str, rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any] | None:
    """``{"table": relative, "columns": ...}`` when the CSV at ``directory / relative`` reads back as
    exactly ``rows``; ``None`` when it does not (the caller then keeps the rows themselves)."""
    types = column_types(rows)
    try:
        back = read_table(directory / relative, types)
    except (OSError, ValueError, SyntaxError):
        return None
    full = [{column: _plain(row.get(column)) for column in types} for row in rows]
    if len(back) != len(full) or not all(_same(x, y) for x, y in zip(back, full, strict=True)):
        return None
    return {TABLE_KEY: relative, COLUMNS_KEY: types}


def is_table_reference(value: Any) -> bool:
    """Whether a digest value is a :func:`table_reference`."""
    return isinstance(value, Mapping) and isinstance(value.get(TABLE_KEY), str) and COLUMNS_KEY in value


def resolve_table(value: Any, directory: Path) -> Any:
    """The rows a digest value stands for: a :func:`table_reference` read from ``directory``, any
    other value as it is."""
    if not is_table_reference(value):
        return value
    return read_table(directory / value[TABLE_KEY], value[COLUMNS_KEY])
