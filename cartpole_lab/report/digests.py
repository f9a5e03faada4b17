"""A study report's digest, ``report.json``: its provenance, written by the build, read by the index.

:func:`report_provenance` says where a report's numbers come from (the spec, the code that built it
and the code that wrote its records, how old those records are, the machine, the wall times);
:func:`write_digest` writes a digest (NaN and infinities as strings) and :func:`load_digests` reads
every study's digest under a report root back (the index and the README are generated from them);
:func:`digest_staleness` asks git again how old a digest's records are. The git and machine
questions themselves are :mod:`cartpole_lab.provenance`'s.
"""

from __future__ import annotations

import datetime
import json
import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.csv_tables import resolve_table, table_reference
from cartpole_lab.provenance import code_version, machine_description, records_staleness
from cartpole_lab.report.loader import StudyRecords

logger = logging.getLogger(__name__)

SUMMARY_FILE = "report.json"
"""Machine-readable digest of a study report (headline rows, claims, provenance): read by the index."""
TABLES_DIR = "tables"
"""A study report's folder of CSV tables (``tables/KEY.csv``; the digest points at them)."""


def records_version(manifest: Mapping[str, Any]) -> str:
    """The code version that wrote a study's records: ``git_commit`` of the runner's ``study.json``;
    ``"not recorded"`` when it has none."""
    value = manifest.get("git_commit")
    return value if isinstance(value, str) and value else "not recorded"


def report_provenance(
    name: str, spec_path: str, records: StudyRecords, quick: bool, statistic: str
) -> dict[str, Any]:
    """``report.json``'s ``provenance`` (``report_seconds`` is added once the report is written).

    Keys: ``study``, ``spec``, ``code_version`` (this checkout,
    :func:`~cartpole_lab.provenance.code_version`), ``records_code_version``,
    ``training_code_commits_since``, ``training_code_changed_files`` and
    ``records_stale_text`` (:func:`~cartpole_lab.provenance.records_staleness`), ``date``, ``machine``,
    ``compute_seconds``, ``study_wall_seconds``, ``quick`` and ``statistic``.
    """
    made_by = records_version(records.manifest)
    staleness = records_staleness(made_by)
    return {
        "study": name,
        "spec": spec_path or "(from the records' manifest)",
        "code_version": code_version(),
        "records_code_version": made_by,
        **{key: value for key, value in staleness.items() if key != "records_commit"},
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine_description(),
        "compute_seconds": records.compute_s(),
        "study_wall_seconds": records.elapsed_s(),
        "quick": quick,
        "statistic": statistic,
    }


def _to_json(x: Any) -> Any:
    """``x`` with non-finite floats as strings (``"nan"``, ``"inf"``) and numpy scalars as Python's."""
    if isinstance(x, float):
        return x if math.isfinite(x) else str(x)
    if isinstance(x, Mapping):
        return {str(k): _to_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_json(v) for v in x]
    if isinstance(x, np.generic):
        return _to_json(x.item())
    return x


def _from_json(x: Any) -> Any:
    if isinstance(x, str) and x in ("nan", "inf", "-inf"):
        return float(x)
    if isinstance(x, Mapping):
        return {k: _from_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_from_json(v) for v in x]
    return x


def write_digest(directory: Path, digest: Mapping[str, Any]) -> Path:
    """Write ``directory / report.json`` (indented; ``"nan"``/``"inf"`` for non-finite numbers).

    A list of rows whose table the report wrote (``tables/KEY.csv`` for the digest's ``KEY``) is
    not written twice: the digest holds a reference to the CSV instead
    (:func:`~cartpole_lab.csv_tables.table_reference`), which :func:`load_digest` reads back.
    """
    out = dict(digest)
    for key, value in digest.items():
        relative = f"{TABLES_DIR}/{key}.csv"
        if _is_rows(value) and value and (directory / relative).is_file():
            out[key] = table_reference(directory, relative, value) or value
    path = directory / SUMMARY_FILE
    path.write_text(json.dumps(_to_json(out), indent=2) + "\n", encoding="utf-8")
    return path


def _is_rows(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(row, Mapping) for row in value)


def load_digest(directory: str | Path) -> dict[str, Any]:
    """A study report's ``report.json`` with its tables' rows in place (``"nan"``/``"inf"`` as floats).

    Raises
    ------
    OSError, ValueError
        No readable digest or table (``json.JSONDecodeError`` is a ``ValueError``).
    """
    root = Path(directory)
    digest = json.loads((root / SUMMARY_FILE).read_text(encoding="utf-8"))
    resolved: dict[str, Any] = _from_json({key: resolve_table(value, root) for key, value in digest.items()})
    return resolved


def load_digests(root: str | Path) -> list[dict[str, Any]]:
    """Every ``*/report.json`` under ``root`` (:func:`load_digest`), by study folder name."""
    out = []
    for path in sorted(Path(root).glob(f"*/{SUMMARY_FILE}")):
        try:
            out.append(load_digest(path.parent))
        except (OSError, ValueError) as exc:
            logger.warning("skipping %s: %s", path, exc)
    return out


def digest_staleness(digest: Mapping[str, Any], path: Path | None = None) -> dict[str, Any]:
    """:func:`~cartpole_lab.provenance.records_staleness` of a digest's records, asked now; the
    digest's stored answer (``provenance`` at build time) where git cannot say."""
    stored = digest.get("provenance")
    provenance: Mapping[str, Any] = stored if isinstance(stored, Mapping) else {}
    now = records_staleness(str(provenance.get("records_code_version", "")), path)
    if now["training_code_commits_since"] is None and isinstance(
        provenance.get("training_code_commits_since"), int
    ):
        now["training_code_commits_since"] = provenance["training_code_commits_since"]
        now["records_stale_text"] = str(provenance.get("records_stale_text", now["records_stale_text"]))
    return now
