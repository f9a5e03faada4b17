"""Reading a file the user named: only regular files, of a bounded size, as UTF-8 text.

A path may name a device (``/dev/zero`` never ends), a FIFO (a read blocks until a writer comes)
or a file far larger than any input of the project; each is refused before it is read, with a
one-line :class:`cartpole_lab.errors.InputFileError` naming the file. Text that is not UTF-8 is
named the same way.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from cartpole_lab.errors import InputFileError

MAX_INPUT_BYTES = 256 * 2**20
"""Largest input file read whole (256 MiB: far above any model, metadata or log of the project)."""


__all__ = ["MAX_INPUT_BYTES", "InputFileError", "check_regular", "read_bytes", "read_text"]


def check_regular(path: str | Path, max_bytes: int = MAX_INPUT_BYTES) -> Path:
    """``path`` if it is a regular file of at most ``max_bytes``; else :class:`InputFileError`
    (``FileNotFoundError`` when it does not exist, as ``open`` would raise)."""
    p = Path(path)
    info = os.stat(p)
    if not stat.S_ISREG(info.st_mode):
        kind = "a directory" if stat.S_ISDIR(info.st_mode) else "a device, FIFO or socket"
        raise InputFileError(f"{p}: not a regular file ({kind})")
    if info.st_size > max_bytes:
        raise InputFileError(f"{p}: {info.st_size:,} bytes, more than the {max_bytes:,} an input may have")
    return p


def read_bytes(path: str | Path, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The content of regular file ``path`` (:func:`check_regular`), read at most ``max_bytes``."""
    p = check_regular(path, max_bytes)
    with p.open("rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:  # it grew while being read
        raise InputFileError(f"{p}: more than the {max_bytes:,} bytes an input may have")
    return data


def read_text(path: str | Path, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """:func:`read_bytes` decoded as UTF-8 (:class:`InputFileError` naming the file and the byte)."""
    data = read_bytes(path, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"{path}: not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})"
        ) from None
