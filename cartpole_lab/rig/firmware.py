"""The reference firmware (``firmware/`` in the source tree): find it, build its host build.

The rig side of the serial protocol is portable C99 in ``firmware/core`` (frame parser and CRC,
the idle / run / stopped / fault state machine, the watchdog, the e-stop and limit-switch inputs,
the handshake); ``firmware/host/rig_host.c`` runs that core on a POSIX machine against the
simulated cart-pole (``firmware/core/cp_model.c``, generated from the model's equations by
:mod:`cartpole_lab.export.c_model`) in real time behind a pseudo-terminal, and
``firmware/arduino/cartpole_rig`` wraps the same core for an Arduino. :func:`build_host_rig`
compiles the host build with the system compiler; ``cartpole-lab fake-rig --pty --firmware``
runs it. See ``docs/hardware.md``.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cartpole_lab.errors import ConfigError
from cartpole_lab.export.compiled import find_compiler

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
"""The firmware's sources (a source checkout; a wheel does not ship them)."""

CORE_SOURCES = ("core/cp_frame.c", "core/cp_rig.c", "core/cp_model.c")
HOST_SOURCE = "host/rig_host.c"
STRICT_CFLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2")
"""The flags of every firmware build: strict C99, every warning an error."""

HOST_PARAMS = ("gravity", "cart_mass", "pole_mass", "pole_half_length", "cart_friction", "pole_friction")
"""The physical parameters the host build takes (``--param NAME=VALUE``)."""


class FirmwareError(ConfigError):
    """The firmware's sources are missing, or there is no compiler, or it did not compile."""


@dataclass(frozen=True)
class SectionSizes:
    """A build's memory use, bytes: ``flash`` = .text + .data, static ``ram`` = .data + .bss (the
    stack comes on top)."""

    text: int
    data: int
    bss: int

    @property
    def flash(self) -> int:
        """Program flash used."""
        return self.text + self.data

    @property
    def ram(self) -> int:
        """Static RAM used."""
        return self.data + self.bss


def firmware_dir() -> Path:
    """``firmware/`` of the source tree; :class:`FirmwareError` where it is not there."""
    if not (FIRMWARE_DIR / HOST_SOURCE).is_file():
        raise FirmwareError(
            f"the firmware sources are not at {FIRMWARE_DIR} (they ship with a source checkout, not a wheel)"
        )
    return FIRMWARE_DIR


def build_host_rig(out_dir: str | Path, compiler: str | None = None) -> Path:
    """Compile the host build into ``out_dir/rig_host`` (strict C99, warnings are errors); its path.

    Raises
    ------
    FirmwareError
        No sources, no C compiler, or a compiler error (its messages included).
    """
    root = firmware_dir()
    cc = compiler or find_compiler()
    if cc is None:
        raise FirmwareError("no C compiler found (cc, gcc, clang): the firmware's host build needs one")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    binary = out / "rig_host"
    sources = [str(root / s) for s in (*CORE_SOURCES, HOST_SOURCE)]
    cmd = [cc, *STRICT_CFLAGS, "-I", str(root / "core"), *sources, "-o", str(binary), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FirmwareError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return binary


def cached_host_rig(cache_dir: str | Path | None = None, compiler: str | None = None) -> Path:
    """The host build for the current sources, compiled once into a cache and reused.

    The cache is ``cache_dir`` (default ``$XDG_CACHE_HOME/cartpole-lab/firmware`` or
    ``~/.cache/cartpole-lab/firmware``), one folder per SHA-256 of the sources and the compiler's
    path; a build goes to a temporary folder first and is moved in whole, so two processes
    building at once do not see a half-written binary.
    """
    root = firmware_dir()
    cc = compiler or find_compiler()
    if cc is None:
        raise FirmwareError("no C compiler found (cc, gcc, clang): the firmware's host build needs one")
    digest = hashlib.sha256(cc.encode())
    for name in sorted((*CORE_SOURCES, HOST_SOURCE, "core/cp_frame.h", "core/cp_rig.h", "core/cp_model.h")):
        digest.update(name.encode() + b"\0" + (root / name).read_bytes())
    base = (
        Path(cache_dir)
        if cache_dir is not None
        else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "cartpole-lab" / "firmware"
    )
    target = base / digest.hexdigest()[:16]
    binary = target / "rig_host"
    if binary.is_file():
        return binary
    base.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix="build-", dir=base))
    build_host_rig(staging, cc)
    try:
        os.replace(staging, target)
    except OSError:  # another process got there first: use its build
        if not binary.is_file():
            raise
    return binary
