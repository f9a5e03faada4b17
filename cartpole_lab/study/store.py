"""Run records on disk: one directory per run, written atomically, ``summary.json`` last.

Layout (see ``docs/studies.md``)::

    runs/<study>/                 (quick studies: runs/_quick/<study>/)
        study.json                the manifest: spec, run ids, code version (rewritten by each `study run`)
        <run_id>/
            config.json           the resolved run config (its hash is the end of the run id)
            episodes.csv          one row per training episode (agents; header only for controllers)
            evaluations.csv       one row per periodic greedy evaluation (agents)
            final.csv             one row per episode of the final evaluation, per condition
            model/                the trained model (agents), as the trainer saved it
            summary.json          WRITTEN LAST: the completion marker; its "checksums" give the
                                  SHA-256 of every file above, "config_sha256" that of the
                                  run's canonical config, and "record_checksum" that of the summary
                                  itself (its canonical JSON without that key, so the checksums
                                  are covered too); a run is complete only when they verify
            error.json            instead of summary.json when the run failed (retried on rerun)
        .claims/<run_id>.lock     the lock a runner holds while it executes that run (fcntl)

Every file is written to a temporary file in the same directory and moved into place with
``os.replace``, so a reader never sees half a file; the driver process is the only writer.

:func:`verify_run` is the one function that decides whether a run's records can be trusted;
``study status``, a resuming ``study run`` and ``report`` all ask it (through :func:`run_status`).
The hashes catch any edit of a file or of the summary that is not followed by recomputing every
hash above it, and the summary's final statistics must agree with ``final.csv``; they are not a
signature: someone who rewrites a file, its checksum, the summary's statistics and the record
hash alike is not detected (that needs a key the forger lacks). Runs recorded before
``record_checksum`` existed (legacy records) are verified by their file checksums and config hash
only; :func:`is_legacy_record` names them, and ``study status`` counts them.
"""

from __future__ import annotations

import contextlib
import csv
import enum
import fcntl
import hashlib
import io
import json
import math
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cartpole_lab.outputs import SAFE_RUN_ID, child_path, safe_name

RECORDS_SCHEMA = 1
"""Version of the records layout, in every ``summary.json`` and ``study.json``."""

CONFIG = "config.json"
EPISODES = "episodes.csv"
EVALUATIONS = "evaluations.csv"
FINAL = "final.csv"
MODEL_DIR = "model"
SUMMARY = "summary.json"
ERROR = "error.json"
MANIFEST = "study.json"
QUICK_DIR = "_quick"
CLAIMS_DIR = ".claims"

EPISODE_COLUMNS = (
    "episode",
    "env_steps",
    "return",
    "length",
    "terminated",
    "truncated",
    "epsilon",
    "loss",
    "wall_seconds",
)
"""Leading columns of ``episodes.csv`` (a trainer's extra keys follow, sorted by name)."""

EVALUATION_COLUMNS = (
    "eval_index",
    "train_episode",
    "env_steps",
    "episodes",
    "seed",
    "mean_return",
    "std_return",
    "min_return",
    "max_return",
    "mean_length",
    "teacher_steps",
    "wall_seconds",
    "eval_env_steps",
)
"""Leading columns of ``evaluations.csv``, one row per periodic greedy evaluation (extra keys follow)."""

FINAL_COLUMNS = ("condition", "checkpoint", "episode", "seed", "return", "length", "terminated", "truncated")
"""Leading columns of ``final.csv`` (further per-episode arrays of the harness follow). ``checkpoint``
is ``last`` (the policy at the end of training; controllers) or ``best`` (the best periodic greedy
evaluation's weights, on the run's own environment only)."""

WALL_CLOCK_COLUMNS = ("wall_seconds", "steps_per_second")
"""Columns and summary keys that measure time: the only ones allowed to differ between backends."""

RECORD_CHECKSUM = "record_checksum"
"""The ``summary.json`` key holding the SHA-256 of the summary's own canonical JSON (without it)."""

WALL_CLOCK_SUMMARY_KEYS = ("timing", "checksums", RECORD_CHECKSUM)
"""Top-level ``summary.json`` / ``error.json`` keys that hold wall-clock data (the checksums are
of files with wall-clock columns, the record hash covers the checksums and the timing)."""

SUMMARY_TOLERANCE = 1e-9
"""Relative tolerance between a summary's final ``mean_return`` and the mean of ``final.csv``'s."""


class RunStatus(enum.StrEnum):
    """State of a run's directory."""

    COMPLETE = "complete"
    BROKEN = "broken"
    """``summary.json`` exists but the files it vouches for do not verify (redone on rerun)."""
    FAILED = "failed"
    INCOMPLETE = "incomplete"
    MISSING = "missing"


@dataclass
class RunOutcome:
    """What executing one run produced, handed from the worker to the writer.

    ``files`` maps paths relative to the run directory to their bytes; exactly one of
    ``summary`` and ``error`` is set.
    """

    run_id: str
    config: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    error: dict[str, Any] | None = None


def study_dir(runs_dir: str | Path, study: str, quick: bool = False) -> Path:
    """Where a study's runs live: ``runs/<study>`` or, for quick ones, ``runs/_quick/<study>``."""
    root = Path(runs_dir)
    return child_path(root / QUICK_DIR if quick else root, study, what="study name")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory + ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def json_bytes(data: Any) -> bytes:
    """Indented, key-sorted JSON (NaN and infinities become ``null``)."""
    return (json.dumps(_finite(data), indent=2, sort_keys=True) + "\n").encode()


def atomic_write_json(path: Path, data: Any) -> None:
    """:func:`atomic_write_bytes` of :func:`json_bytes`."""
    atomic_write_bytes(path, json_bytes(data))


def read_json(path: Path) -> Any:
    """Parsed JSON of ``path``."""
    return json.loads(path.read_text(encoding="utf-8"))


def csv_bytes(rows: Sequence[Mapping[str, Any]], leading: Sequence[str]) -> bytes:
    """CSV of ``rows``: the ``leading`` columns, then any other keys of the rows, sorted.

    Missing values are empty cells; floats are written with ``repr`` (round-trip exact); NaN is
    written as ``nan``.
    """
    extra = sorted({k for row in rows for k in row} - set(leading))
    columns = [*leading, *extra]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return out.getvalue().encode()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value)
    if hasattr(value, "item"):  # numpy scalar
        return _cell(value.item())
    return str(value)


def _finite(data: Any) -> Any:
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, Mapping):
        return {str(k): _finite(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_finite(v) for v in data]
    if hasattr(data, "item") and hasattr(data, "dtype"):
        return _finite(data.item())
    return data


def run_status(run_dir: Path, config: Mapping[str, Any] | None = None) -> RunStatus:
    """State of one run directory: complete (verified summary), broken, failed (error), incomplete,
    missing. ``config``: the run's expected config (see :func:`verify_run`)."""
    if (run_dir / SUMMARY).is_file():
        return RunStatus.BROKEN if verify_run(run_dir, config) else RunStatus.COMPLETE
    if (run_dir / ERROR).is_file():
        return RunStatus.FAILED
    if run_dir.is_dir():
        return RunStatus.INCOMPLETE
    return RunStatus.MISSING


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def config_sha256(config: Mapping[str, Any]) -> str:
    """SHA-256 of a run config's canonical JSON (key-sorted, compact)."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return sha256_hex(text.encode())


def record_checksum(summary: Mapping[str, Any]) -> str:
    """SHA-256 of a summary's canonical JSON without its :data:`RECORD_CHECKSUM` key.

    Computed on the summary as written (NaN and infinities as ``null``), so the value read back
    from ``summary.json`` gives the same hash.
    """
    body = {k: v for k, v in _finite(dict(summary)).items() if k != RECORD_CHECKSUM}
    return config_sha256(body)


def is_legacy_record(run_dir: Path) -> bool:
    """Whether ``run_dir``'s summary predates :data:`RECORD_CHECKSUM` (its summary is not hashed)."""
    try:
        summary = read_json(run_dir / SUMMARY)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(summary, dict) and RECORD_CHECKSUM not in summary


def verify_run(run_dir: Path, config: Mapping[str, Any] | None = None) -> list[str]:
    """Why the completion marker of ``run_dir`` cannot be trusted (empty: it verifies).

    ``summary.json`` must be a JSON object with status ``complete`` whose ``record_checksum`` is
    the hash of the rest of it (:func:`record_checksum`); every file its ``checksums`` name must
    exist with that SHA-256; ``config.json`` must hold the config whose hash is
    ``config_sha256`` and, when ``config`` is given, equal it; the summary's final
    ``mean_return`` per condition and checkpoint must equal the mean of ``final.csv``'s returns.
    A legacy summary (no ``record_checksum``, see :func:`is_legacy_record`) is checked without the
    record hash; one of an older version still, without checksums, for its ``files`` list.
    """
    summary_path = run_dir / SUMMARY
    try:
        summary = read_json(summary_path)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [f"{summary_path}: unreadable ({' '.join(str(exc).split())})"]
    if not isinstance(summary, dict) or summary.get("status") != "complete":
        return [f"{summary_path}: not a completion marker (no status 'complete')"]
    problems: list[str] = []
    if RECORD_CHECKSUM in summary and summary[RECORD_CHECKSUM] != record_checksum(summary):
        problems.append(f"{summary_path}: changed since the run completed (its record SHA-256 differs)")
    checksums = summary.get("checksums")
    if isinstance(checksums, dict) and checksums:
        for rel, digest in sorted(checksums.items()):
            path = run_dir / rel
            if ".." in Path(rel).parts or not path.is_file():
                problems.append(f"{path}: missing")
            elif sha256_hex(path.read_bytes()) != digest:
                problems.append(f"{path}: changed since the run completed (SHA-256 differs)")
    else:
        listed = summary.get("files")
        if not isinstance(listed, list) or not listed:
            return [f"{summary_path}: lists no files (neither 'checksums' nor 'files')"]
        for rel in listed:
            if not isinstance(rel, str) or not (run_dir / rel).is_file():
                problems.append(f"{run_dir / str(rel)}: missing")
    if problems:
        return problems
    try:
        on_disk = read_json(run_dir / CONFIG)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return [f"{run_dir / CONFIG}: unreadable ({' '.join(str(exc).split())})"]
    expected_hash = summary.get("config_sha256")
    try:
        actual_hash = config_sha256(on_disk) if isinstance(on_disk, dict) else None
    except ValueError:
        actual_hash = None
    if expected_hash is not None and actual_hash != expected_hash:
        problems.append(f"{run_dir / CONFIG}: not the config the run completed with")
    if config is not None and _finite(on_disk) != _finite(dict(config)):
        problems.append(f"{run_dir / CONFIG}: not this run's config")
    problems.extend(_summary_disagreements(run_dir, summary))
    return problems


def _summary_disagreements(run_dir: Path, summary: Mapping[str, Any]) -> list[str]:
    """Final statistics of ``summary`` that ``final.csv`` does not bear out (mean return per
    condition, for the last checkpoint under ``final`` and the best under ``final_best``)."""
    path = run_dir / FINAL
    if not path.is_file():
        return []
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        return [f"{path}: unreadable ({' '.join(str(exc).split())})"]
    returns: dict[tuple[str, str], list[float]] = {}
    for row in rows:
        try:
            value = float(row.get("return") or "nan")
        except ValueError:
            return [f"{path}: a return that is not a number ({row.get('return')!r})"]
        key = (str(row.get("condition", "")), str(row.get("checkpoint") or "last"))
        returns.setdefault(key, []).append(value)
    problems = []
    for section, checkpoint in (("final", "last"), ("final_best", "best")):
        stats = summary.get(section)
        if not isinstance(stats, Mapping):
            continue
        for condition, values in stats.items():
            claimed = values.get("mean_return") if isinstance(values, Mapping) else None
            found = returns.get((str(condition), checkpoint))
            if not isinstance(claimed, int | float) or isinstance(claimed, bool) or not found:
                continue
            mean = math.fsum(found) / len(found)
            if not math.isclose(claimed, mean, rel_tol=SUMMARY_TOLERANCE, abs_tol=SUMMARY_TOLERANCE):
                problems.append(
                    f"{run_dir / SUMMARY}: {section}.{condition}.mean_return {claimed:g} disagrees with "
                    f"{FINAL} ({mean:g} over {len(found)} {checkpoint} episodes)"
                )
    return problems


def commit_run(run_dir: Path, outcome: RunOutcome) -> None:
    """Write a run's records: clear the directory, the files, then ``summary.json`` (or ``error.json``).

    A kill at any point leaves either a complete run or a directory without ``summary.json``,
    which the next ``study run`` restarts. ``run_dir``'s name must be a run id
    (:data:`cartpole_lab.outputs.SAFE_RUN_ID`): the directory is removed first.
    """
    safe_name(run_dir.name, "run id", SAFE_RUN_ID)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    atomic_write_json(run_dir / CONFIG, outcome.config)
    for rel, data in sorted(outcome.files.items()):
        if rel in (SUMMARY, ERROR, CONFIG):
            continue
        atomic_write_bytes(run_dir / rel, data)
    if outcome.error is not None:
        atomic_write_json(run_dir / ERROR, outcome.error)
    else:
        written = {CONFIG: json_bytes(outcome.config)}
        written.update(
            {rel: data for rel, data in outcome.files.items() if rel not in (SUMMARY, ERROR, CONFIG)}
        )
        summary = dict(outcome.summary or {})
        summary["checksums"] = {rel: sha256_hex(data) for rel, data in sorted(written.items())}
        summary["config_sha256"] = config_sha256(outcome.config)
        summary[RECORD_CHECKSUM] = record_checksum(summary)
        atomic_write_json(run_dir / SUMMARY, summary)


def seal_run(run_dir: Path, summary: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write ``summary.json`` over the files now in ``run_dir``, as :func:`commit_run` would.

    For records written by hand (tools, tests, a migration): ``summary`` (default: the present
    ``summary.json``, else ``{}``) gains status ``complete``, the SHA-256 of every other file,
    the config hash and its :data:`RECORD_CHECKSUM`. Returns the summary written.
    """
    if summary is None:
        summary = read_json(run_dir / SUMMARY) if (run_dir / SUMMARY).is_file() else {}
    sealed = {k: v for k, v in dict(summary).items() if k != RECORD_CHECKSUM}
    sealed.setdefault("status", "complete")
    files = {rel: data for rel, data in collect_files(run_dir).items() if rel not in (SUMMARY, ERROR)}
    sealed["checksums"] = {rel: sha256_hex(data) for rel, data in sorted(files.items())}
    if CONFIG in files:
        sealed["config_sha256"] = config_sha256(json.loads(files[CONFIG]))
    sealed[RECORD_CHECKSUM] = record_checksum(sealed)
    atomic_write_json(run_dir / SUMMARY, sealed)
    return sealed


class RunClaim:
    """An exclusive ``fcntl`` lock on one run of a study directory, held while a runner executes it.

    Locks live in ``<study dir>/.claims/<run_id>.lock``; the kernel drops them when the process
    dies, so a killed runner never leaves a run claimed. Several runners (or machines sharing the
    directory over a filesystem with POSIX locks) take only runs nobody holds.
    """

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def try_take(cls, directory: Path, run_id: str) -> RunClaim | None:
        """The claim of ``run_id``, or ``None`` when another process holds it."""
        path = directory / CLAIMS_DIR / f"{run_id}.lock"
        while True:
            path.parent.mkdir(parents=True, exist_ok=True)
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except FileNotFoundError:  # another runner removed the empty .claims meanwhile
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return None
            try:  # a holder may have removed the file between our open and our lock: retry
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                return cls(path, fd)
            os.close(fd)

    def release(self) -> None:
        """Remove the lock file and unlock (idempotent)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None
        with contextlib.suppress(OSError):
            self.path.parent.rmdir()  # only when empty: the last runner leaves no .claims behind


def collect_files(root: Path) -> dict[str, bytes]:
    """Every file under ``root``, by path relative to it (POSIX separators)."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def write_manifest(directory: Path, manifest: Mapping[str, Any]) -> None:
    """Write ``study.json`` atomically."""
    atomic_write_json(directory / MANIFEST, {"schema": RECORDS_SCHEMA, **manifest})


def stale_run_dirs(directory: Path, current: Iterable[str]) -> list[str]:
    """Run directories of ``directory`` that belong to no current run (an older config)."""
    keep = set(current)
    if not directory.is_dir():
        return []
    return sorted(
        p.name
        for p in directory.iterdir()
        if p.is_dir() and p.name not in keep and not p.name.startswith(".")
    )


def comparable_records(directory: Path) -> dict[str, dict[str, Any]]:
    """Every file of every run of a study directory, with the wall-clock data removed.

    Two executions of the same study (any ``--jobs``, any backend) must give equal results: CSVs
    as lists of row dicts without :data:`WALL_CLOCK_COLUMNS`; JSON and JSON-lines files (summary,
    error, a model's metadata) parsed, without the keys of :data:`WALL_CLOCK_COLUMNS` and
    :data:`WALL_CLOCK_SUMMARY_KEYS` at any depth; other files (weights) as bytes. ``study.json``
    is not included.
    """
    out: dict[str, dict[str, Any]] = {}
    for run_dir in sorted(p for p in Path(directory).iterdir() if p.is_dir() and not p.name.startswith(".")):
        files: dict[str, Any] = {}
        for path in sorted(run_dir.rglob("*")):
            if not path.is_file():
                continue
            rel = path.relative_to(run_dir).as_posix()
            if path.suffix == ".csv":
                rows = list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))
                files[rel] = [{k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in rows]
            elif path.suffix == ".json":
                files[rel] = _without_wall_clock(read_json(path))
            elif path.suffix == ".jsonl":
                lines = path.read_text(encoding="utf-8").splitlines()
                files[rel] = [_without_wall_clock(json.loads(line)) for line in lines if line.strip()]
            else:
                files[rel] = path.read_bytes()
        out[run_dir.name] = files
    return out


def _without_wall_clock(data: Any) -> Any:
    drop = set(WALL_CLOCK_COLUMNS) | set(WALL_CLOCK_SUMMARY_KEYS)
    if isinstance(data, dict):
        return {k: _without_wall_clock(v) for k, v in data.items() if k not in drop}
    if isinstance(data, list):
        return [_without_wall_clock(v) for v in data]
    return data
