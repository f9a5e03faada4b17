"""Where a report's numbers come from: the digests (``report.json``) and how old their records are.

:func:`load_digests` reads every study's ``report.json`` under a report root (the index and the
README are generated from them); :func:`records_staleness` asks git how many commits changed the
training code (:data:`TRAINING_CODE_PATHS`) since the commit that made a study's run records.
"""

from __future__ import annotations

import json
import logging
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

SUMMARY_FILE = "report.json"
"""Machine-readable digest of a study report (headline rows, claims, provenance): read by the index."""

TRAINING_CODE_PATHS = (
    "cartpole_lab/agents",
    "cartpole_lab/envs",
    "cartpole_lab/model",
    "cartpole_lab/controllers",
    "cartpole_lab/shaping",
    "cartpole_lab/study",
    "cartpole_lab/evaluation.py",
    "cartpole_lab/policies.py",
)
"""The code a study's run records depend on, relative to the checkout: the learners, the
environments and the model they step, the controllers (teachers and controller methods), the
shaping wrappers, the study runner and trainers, and the greedy evaluation and policy loading they
call. A commit touching one of these after the records were made makes the records stale
(:func:`records_staleness`); the report code, docs, study specs and benchmarks do not, nor do
:data:`NOT_TRAINING_CODE` and merge commits (their changes are counted in the commits merged)."""

NOT_TRAINING_CODE = (
    "cartpole_lab/study/spec.py",
    "cartpole_lab/study/preflight.py",
    "cartpole_lab/study/best.py",
)
"""Study modules under :data:`TRAINING_CODE_PATHS` that no run executes: the spec's parser (a
change to what a run gets changes its config, hence its run id, and the runner redoes it), the
pre-flight checks and ``study export-best``."""


def _git(where: Path, *args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=where, capture_output=True, text=True, timeout=30, check=True
    ).stdout.strip()


def records_staleness(records_version: str, path: Path | None = None) -> dict[str, Any]:
    """How far the training code moved since the commit that made a study's run records.

    Parameters
    ----------
    records_version : str
        The records' code version (``report.json`` provenance ``records_code_version``: a commit,
        possibly with ``+dirty``).
    path : Path, optional
        A directory inside the git checkout to ask (default: this package's).

    Returns
    -------
    dict
        ``records_commit`` (the commit, ``+dirty`` stripped), ``training_code_commits_since`` (how
        many commits after it, up to ``HEAD``, touch :data:`TRAINING_CODE_PATHS`; ``None`` when git
        cannot say: no checkout, no commit recorded, or a commit it does not know) and
        ``records_stale_text`` (``"records made by <commit>, training code changed since in N
        commits (FILES)"``, naming up to three of the files that differ; ``"records current"`` at 0;
        a sentence saying it is unknown otherwise), and ``training_code_changed_files``.
    """
    commit = str(records_version).split("+", 1)[0].strip()
    if not commit or not all(c in "0123456789abcdefABCDEF" for c in commit):
        return {
            "records_commit": commit,
            "training_code_commits_since": None,
            "records_stale_text": "records' commit not recorded: staleness unknown",
        }
    where = path or Path(__file__).resolve().parent
    try:
        top = Path(_git(where, "rev-parse", "--show-toplevel"))
        count: int | None = int(
            _git(
                top,
                "rev-list",
                "--count",
                "--no-merges",
                f"{commit}..HEAD",
                "--",
                *TRAINING_CODE_PATHS,
                *(f":(exclude){p}" for p in NOT_TRAINING_CODE),
            )
        )
        changed = (
            _git(top, "diff", "--name-only", commit, "HEAD", "--", *TRAINING_CODE_PATHS,
                 *(f":(exclude){p}" for p in NOT_TRAINING_CODE)).split()
            if count
            else []
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError, ValueError):
        count, changed = None, []
    if count is None:
        text = f"records made by {commit[:12]}, a commit this checkout's git does not know: staleness unknown"
    elif count == 0:
        text = "records current"
    else:
        names = ", ".join(f.removeprefix("cartpole_lab/") for f in changed[:3])
        more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
        text = (
            f"records made by {commit[:12]}, training code changed since in {count} "
            f"commit{'s' if count != 1 else ''}" + (f" ({names}{more})" if changed else "")
        )
    return {
        "records_commit": commit,
        "training_code_commits_since": count,
        "training_code_changed_files": changed,
        "records_stale_text": text,
    }


def digest_staleness(d: Mapping[str, Any], path: Path | None = None) -> dict[str, Any]:
    """:func:`records_staleness` of a digest's records, asked now; the digest's stored answer
    (``provenance`` at build time) where git cannot say."""
    prov = d.get("provenance", {}) if isinstance(d.get("provenance"), Mapping) else {}
    now = records_staleness(str(prov.get("records_code_version", "")), path)
    if now["training_code_commits_since"] is None and isinstance(
        prov.get("training_code_commits_since"), int
    ):
        now["training_code_commits_since"] = prov["training_code_commits_since"]
        now["records_stale_text"] = str(prov.get("records_stale_text", now["records_stale_text"]))
    return now


def _from_json(x: Any) -> Any:
    if isinstance(x, str) and x in ("nan", "inf", "-inf"):
        return float(x)
    if isinstance(x, Mapping):
        return {k: _from_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_from_json(v) for v in x]
    return x


def load_digests(root: str | Path) -> list[dict[str, Any]]:
    """Every ``*/report.json`` under ``root``, by study folder name (``"nan"``/``"inf"`` as floats)."""
    out = []
    for path in sorted(Path(root).glob(f"*/{SUMMARY_FILE}")):
        try:
            out.append(_from_json(json.loads(path.read_text(encoding="utf-8"))))
        except (OSError, json.JSONDecodeError) as exc:
            logger.warning("skipping %s: %s", path, exc)
    return out
