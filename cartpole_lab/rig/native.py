"""The loop's inner step in C: the exported policy (and estimator) compiled at run time, via ``ctypes``.

:func:`compiled_policy` exports a policy to C (:mod:`cartpole_lab.export`), builds it with the
system compiler into a cache directory keyed by the export's content hash (built once, reused
after), and returns a policy whose ``act`` calls the C function. :func:`compiled_estimator`
does the same for a velocity estimator (:func:`cartpole_lab.rig.estimation.estimator_c_sources`).
The loop then spends per step only the plant's and ``ctypes``' time in Python, not the
policy's numpy (``docs/loop.md`` has the rates this reaches).

The cache is ``$CARTPOLE_LAB_CACHE`` or ``~/.cache/cartpole-lab`` (``native/<hash>/``); builds
go to a temporary name and are renamed, so concurrent runs do not see half a library.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.export import CompiledPolicy, c_sources, describe_policy, find_compiler
from cartpole_lab.export.compiled import CFLAGS
from cartpole_lab.rig.estimation import (
    ESTIMATOR_SOURCE,
    FilteredDifference,
    KalmanEstimator,
    estimator_c_sources,
)


def cache_root() -> Path:
    """Where compiled libraries are kept: ``$CARTPOLE_LAB_CACHE`` or ``~/.cache/cartpole-lab``."""
    env = os.environ.get("CARTPOLE_LAB_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "cartpole-lab"


def build_library(sources: dict[str, str], main_source: str, cache_dir: Path | None = None) -> Path:
    """Compile ``sources`` (file name to text) into a shared library in the cache; its path.

    The directory is named by the SHA-256 of the sources, so a library is built once per content.

    Raises
    ------
    ConfigError
        No C compiler on the machine, or the compiler failed (its first message included).
    """
    digest = hashlib.sha256("\0".join(f"{k}\0{v}" for k, v in sorted(sources.items())).encode()).hexdigest()
    directory = (cache_dir or cache_root()) / "native" / digest[:20]
    library = directory / "lib.so"
    if library.is_file():
        return library
    cc = find_compiler()
    if cc is None:
        raise ConfigError("--native: no C compiler found (cc, gcc, clang); install gcc")
    directory.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        path = directory / name
        if not path.is_file():
            path.write_text(text)
    fd, tmp = tempfile.mkstemp(prefix=".lib.", suffix=".so", dir=directory)
    os.close(fd)
    cmd = [cc, *CFLAGS, "-I", str(directory), str(directory / main_source), "-o", tmp, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        Path(tmp).unlink(missing_ok=True)
        first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
        raise ConfigError(f"--native: the C compiler failed: {first}")
    os.replace(tmp, library)
    return library


class NativePolicy:
    """An exported, compiled policy with the loop's policy API (``act``, ``reset(n)``)."""

    def __init__(self, compiled: CompiledPolicy, description: dict[str, Any]) -> None:
        self.compiled = compiled
        self.description = description
        self.act = compiled.act  # bound once: the loop's per-step call goes straight to ctypes

    def reset(self, n: int = 1) -> None:
        """Reset the C policy's state (one policy: ``n`` must be 1)."""
        if n != 1:
            raise ConfigError(f"a native policy acts for one plant, not {n}")
        self.compiled.reset()


def compiled_policy(policy: Any, cache_dir: Path | None = None) -> NativePolicy:
    """``policy`` exported to C, compiled (cached) and loaded: ``act`` calls the C law."""
    desc = describe_policy(policy)
    sources = c_sources(desc)
    main = next(name for name in sources if name.endswith(".c"))
    library = build_library(sources, main, cache_dir)
    discrete = desc.get("output") == "action"
    return NativePolicy(CompiledPolicy(library, discrete), desc)


class CompiledEstimator:
    """A velocity estimator running in C (``cartpole_estimator_update``), same API as the Python one."""

    def __init__(
        self, estimator: FilteredDifference | KalmanEstimator, cache_dir: Path | None = None
    ) -> None:
        sources = estimator_c_sources(estimator)
        self.lib = ctypes.CDLL(str(build_library(sources, ESTIMATOR_SOURCE, cache_dir)))
        self.kind = estimator.kind
        self.dt = estimator.dt
        self._state = (ctypes.c_float * 4)()
        self._out = (ctypes.c_float * 4)()
        self._reset = self.lib.cartpole_estimator_reset
        self._reset.restype = None
        self._reset.argtypes = [ctypes.c_void_p, ctypes.c_float, ctypes.c_float]
        self._update = self.lib.cartpole_estimator_update
        self._update.restype = ctypes.c_int
        self._update.argtypes = [
            ctypes.c_void_p,
            ctypes.c_float,
            ctypes.c_float,
            ctypes.c_float,
            ctypes.c_float * 4,
        ]

    def reset(self, x: float, theta: float) -> np.ndarray:
        """At rest at ``(x, theta)``."""
        self._reset(ctypes.addressof(self._state), x, theta)
        return np.array(self._state[:], dtype=np.float64)

    def update(self, x: float, theta: float, force: float) -> np.ndarray:
        """One step of the C estimator."""
        self._update(ctypes.addressof(self._state), x, theta, force, self._out)
        return np.array(self._out[:], dtype=np.float64)
