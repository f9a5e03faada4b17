"""Where code and numbers come from: the git commit of the checkout, its dirty state, how old records are.

One module for every question the study runner and the report ask git and the machine (a leaf: it
imports nothing of the package, so both may use it):

- :func:`head_commit`: the checkout's ``HEAD`` commit, ``None`` outside git (the study runner
  writes it into a study's ``manifest.json`` as ``git_commit``);
- :func:`code_version`: the same with ``+dirty`` when the code or the study specs
  (:data:`CODE_PATHS`) have uncommitted changes, ``"unknown"`` outside git (a report's
  ``code_version``);
- :func:`records_staleness`: how many commits changed the training code
  (:data:`TRAINING_CODE_PATHS`) since the commit that made a study's run records;
- :func:`machine_description`: the CPU, cores, OS and Python of this machine.
"""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import Any

CODE_PATHS = ("cartpole_lab", "studies", "pyproject.toml", "constraints.txt")
"""What the numbers of a report depend on, relative to the checkout: ``+dirty`` means one of these
has uncommitted changes (the reports themselves, docs or benchmarks being edited do not count, so
building several reports in a row from a clean tree does not mark the later ones dirty)."""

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

_PACKAGE_DIR = Path(__file__).resolve().parent


def _git(where: Path, *args: str, timeout: float = 30) -> str:
    """The stripped standard output of ``git ARGS`` run in ``where`` (raises when git fails)."""
    return subprocess.run(
        ["git", *args], cwd=where, capture_output=True, text=True, timeout=timeout, check=True
    ).stdout.strip()


def head_commit(path: Path | None = None) -> str | None:
    """The ``HEAD`` commit of the checkout holding ``path`` (default: this package's); ``None``
    outside a git checkout or when git cannot say."""
    try:
        commit = _git(path or _PACKAGE_DIR, "rev-parse", "HEAD", timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return commit or None


def code_version(path: Path | None = None) -> str:
    """``<sha>`` of the checkout holding ``path`` (default: this package's), ``<sha>+dirty`` when its
    code or study specs have uncommitted changes (see :data:`CODE_PATHS`); ``unknown`` outside a
    git checkout."""
    where = path or _PACKAGE_DIR
    try:
        commit = _git(where, "rev-parse", "HEAD", timeout=10)
        top = Path(_git(where, "rev-parse", "--show-toplevel", timeout=10))
        dirty = _git(
            where,
            "status",
            "--porcelain",
            "--untracked-files=no",
            "--",
            *(str(top / code_path) for code_path in CODE_PATHS),
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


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
    where = path or _PACKAGE_DIR
    training_code = (*TRAINING_CODE_PATHS, *(f":(exclude){p}" for p in NOT_TRAINING_CODE))
    try:
        top = Path(_git(where, "rev-parse", "--show-toplevel"))
        count: int | None = int(
            _git(top, "rev-list", "--count", "--no-merges", f"{commit}..HEAD", "--", *training_code)
        )
        changed = (
            _git(top, "diff", "--name-only", commit, "HEAD", "--", *training_code).split() if count else []
        )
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


def machine_description() -> str:
    """CPU model, cores, OS and Python of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    system = f"{platform.system()} {platform.release()}"
    return f"{cpu}, {os.cpu_count()} logical cores, {system}, Python {platform.python_version()}"
