"""The report: figures, tables and claims regenerated from a study's run records.

Build one with :func:`build_report` (or ``cartpole-lab report studies/NAME.toml``). The layout of
the records is known to :mod:`cartpole_lab.report.loader` only; the statistics are in
:mod:`cartpole_lab.report.stats`. Names are imported lazily, so ``cartpole_lab.report.stats``
does not pull in matplotlib.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "BuiltReport": "build",
    "build_report": "build",
    "write_index": "readme",
    "RunRecord": "loader",
    "StudyRecords": "loader",
    "load_run": "loader",
    "load_study_records": "loader",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"cartpole_lab.report.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'cartpole_lab.report' has no attribute {name!r}")
