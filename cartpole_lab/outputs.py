"""Where commands write: no overwrite without ``force``, no partial files, no empty or escaping names.

Every command that writes a file or a directory goes through this module (see ``docs/cli.md``,
"Outputs"):

- :func:`check_target` refuses, unless ``force`` is given, a saved model directory (a directory
  with ``metadata.json``), a path inside one, an existing file and a non-empty directory, each
  with a one-line :class:`OutputExistsError` naming the path; an empty path is always refused.
- :func:`atomic_write_bytes` / :func:`atomic_write_text` / :func:`atomic_write_json` and the
  context managers :func:`staged_file` and :func:`staged_dir` write to a temporary name in the
  same directory and move it into place with :func:`os.replace` only when the writing succeeded:
  an exception (a full disk, an interrupt) leaves the target as it was and no temporary behind.
- :func:`safe_name` checks a name that becomes a path component (study, tune and run names)
  against :data:`SAFE_NAME`; :func:`child_path` joins names under a root and checks that the
  result stays under it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from cartpole_lab.errors import ConfigError

MODEL_MARKER = "metadata.json"
"""The file that makes a directory a saved model directory."""

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
"""Names that may become one path component: a letter or digit, then up to 63 letters, digits,
``_ . + -`` (no separator, no leading dot, so never ``..`` or a hidden file)."""


SAFE_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,199}$")
"""A study run's id (``<method>-<variant>-s<seed>-<hash>``, built of :data:`SAFE_NAME` parts)."""


class OutputExistsError(ConfigError):
    """An output path that would overwrite something (a saved model, a file, a non-empty directory)."""


def path_argument(text: str) -> str:
    """An ``argparse`` ``type=`` for a path flag: refuses an empty or blank string.

    Raises
    ------
    argparse.ArgumentTypeError
        ``text`` is empty or only blanks.
    """
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return text


def path_argument_path(text: str) -> Path:
    """:func:`path_argument` returning a :class:`~pathlib.Path`."""
    return Path(path_argument(text))


def require_path(path: str | Path | None, flag: str) -> Path:
    """``path`` as a :class:`~pathlib.Path`; a one-line :class:`ConfigError` naming ``flag`` if empty."""
    if path is None or not str(path).strip():
        raise ConfigError(f"{flag}: expected a path, got an empty string")
    return Path(path)


def enclosing_model_dir(path: str | Path) -> Path | None:
    """The saved model directory that ``path`` is or lies in (``None``: none).

    A model directory is a directory holding :data:`MODEL_MARKER` with a saved model's
    ``"method"`` key (so a project that merely has a ``metadata.json`` at its root is not one);
    ``path`` need not exist.
    """
    here = Path(os.path.abspath(path))
    for candidate in (here, *here.parents):
        if _is_model_dir(candidate):
            return candidate
    return None


def _is_model_dir(directory: Path) -> bool:
    marker = directory / MODEL_MARKER
    if not marker.is_file():
        return False
    try:
        meta = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(meta, dict) and "method" in meta


def check_target(
    path: str | Path | None,
    *,
    force: bool = False,
    flag: str = "--out",
    kind: Literal["file", "dir"] = "file",
    owned_by: str | None = None,
) -> Path:
    """Check that writing ``path`` overwrites nothing, unless ``force``; returns it as a Path.

    Parameters
    ----------
    path : str or Path
        The file or directory the command is about to write.
    force : bool
        Allow replacing an existing file, a non-empty directory or a saved model.
    flag : str
        The command-line flag that named ``path`` (in the messages).
    kind : {"file", "dir"}
        What the command writes there.
    owned_by : str, optional
        For ``kind="dir"``: a file name that marks a directory this command wrote itself (e.g.
        ``report.json``); such a directory may be rewritten without ``force``.

    Raises
    ------
    ConfigError
        ``path`` is empty, or of the wrong kind (a directory for a file, a file for a directory).
    OutputExistsError
        Without ``force``: ``path`` is or lies in a saved model directory, or is an existing
        file, or a non-empty directory (not marked ``owned_by``).
    """
    target = require_path(path, flag)
    for parent in Path(os.path.abspath(target)).parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag} {target}: {parent} is not a directory")
            break
    if kind == "file" and target.is_dir():
        raise ConfigError(f"{flag} {target}: is a directory, expected a file name")
    if kind == "dir" and target.exists() and not target.is_dir():
        raise ConfigError(f"{flag} {target}: exists and is not a directory")
    if force:
        return target
    model = enclosing_model_dir(target)
    if model is not None:
        where = (
            "is a saved model directory"
            if model == Path(os.path.abspath(target))
            else (f"lies in the saved model directory {model}")
        )
        raise OutputExistsError(f"{flag} {target}: {where}; give --force to overwrite it")
    if kind == "file" and target.exists():
        raise OutputExistsError(f"{flag} {target}: exists; give --force to overwrite it")
    if kind == "dir" and target.is_dir() and any(target.iterdir()):
        if owned_by is None or not (target / owned_by).is_file():
            raise OutputExistsError(f"{flag} {target}: exists and is not empty; give --force to overwrite it")
    return target


def _temporary_name(path: Path) -> Path:
    """A hidden name beside ``path`` that keeps its suffix (writers that pick a format by it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


@contextlib.contextmanager
def staged_file(path: str | Path, keep_on: tuple[type[BaseException], ...] = ()) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; moved onto ``path`` when the block succeeds.

    On an exception (``KeyboardInterrupt`` included) the temporary file is removed and ``path``
    is left as it was, except for the exception types in ``keep_on`` (e.g. a live log stopped by
    ``KeyboardInterrupt``): then what was written is moved into place before the exception goes on.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_name(target)
    try:
        yield tmp
        if tmp.exists():  # a block that wrote nothing leaves the target alone
            os.replace(tmp, target)
    except keep_on:
        if tmp.is_file() and tmp.stat().st_size:
            os.replace(tmp, target)
        raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory (fsync'ed)."""
    with staged_file(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """:func:`atomic_write_text` of indented JSON (``allow_nan=False``: a NaN is an error, not a file)."""
    return atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


@contextlib.contextmanager
def staged_dir(path: str | Path, replace: bool = False) -> Iterator[Path]:
    """A temporary directory beside ``path`` to fill; put in place when the block succeeds.

    When ``path`` does not exist (or is empty) the temporary directory is renamed onto it. An
    existing directory keeps its other files: each file written is moved onto its place with
    :func:`os.replace`; with ``replace`` (a saved model rewritten by ``train``) it is replaced as a
    whole instead (the old one moved aside, then removed), so no file of the old model stays
    beside the new one. On an exception the temporary directory is removed and ``path`` is left
    as it was. Check the target with :func:`check_target` first.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 would become the output's mode
    try:
        yield tmp
        _put_in_place(tmp, target, replace)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _put_in_place(tmp: Path, target: Path, replace: bool) -> None:
    if target.is_dir() and not any(target.iterdir()):
        target.rmdir()
    if not target.exists():
        os.replace(tmp, target)
        return
    if replace:
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
        old.rmdir()
        os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            os.replace(old, target)
            raise
        shutil.rmtree(old, ignore_errors=True)
        return
    for source in sorted(p for p in tmp.rglob("*") if p.is_file()):
        dest = target / source.relative_to(tmp)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(source, dest)


def safe_name(name: str, what: str = "name", pattern: re.Pattern[str] = SAFE_NAME) -> str:
    """``name`` if it matches ``pattern`` (:data:`SAFE_NAME`), else a one-line :class:`ConfigError`."""
    if not isinstance(name, str) or not pattern.fullmatch(name):
        longest = 64 if pattern is SAFE_NAME else 200
        raise ConfigError(
            f"{what} {name!r}: expected a letter or digit, then up to {longest - 1} letters, digits or "
            "_ . + - (no path separators)"
        )
    return name


def child_path(root: str | Path, *names: str, what: str = "name") -> Path:
    """``root / name / ...`` for safe names, checked to stay under ``root`` once resolved.

    Raises
    ------
    ConfigError
        A name is not safe (:func:`safe_name`) or the joined path leaves ``root`` (a symbolic link).
    """
    base = Path(root)
    path = base.joinpath(*(safe_name(n, what) for n in names))
    if not path.resolve().is_relative_to(base.resolve()):
        raise ConfigError(f"{what} {'/'.join(names)!r}: {path} leaves {base}")
    return path


def relocate(path: Path, staged: Path, target: Path) -> Path:
    """Where ``path``, written under the staging directory ``staged``, lies once moved to ``target``."""
    try:
        return target / path.relative_to(staged)
    except ValueError:
        return path


__all__ = [
    "MODEL_MARKER",
    "SAFE_NAME",
    "SAFE_RUN_ID",
    "OutputExistsError",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_target",
    "child_path",
    "enclosing_model_dir",
    "path_argument",
    "path_argument_path",
    "relocate",
    "require_path",
    "safe_name",
    "staged_dir",
    "staged_file",
]
