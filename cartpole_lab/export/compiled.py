"""Compile exported C with the system compiler and call it through ``ctypes``.

Used by the tests (the C against the Python policy) and by ``benchmarks/bench_export.py``.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from cartpole_lab.export.c_code import HEADER_NAME, SOURCE_NAME

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fPIC", "-shared")
"""Flags of :func:`compile_c`: strict C99, every warning an error."""


def find_compiler() -> str | None:
    """Path of the system C compiler (``cc``, else ``gcc`` or ``clang``), or ``None``."""
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def compile_c(directory: str | Path, output: str | Path | None = None, compiler: str | None = None) -> Path:
    """Build the exported ``cartpole_policy.c`` in ``directory`` into a shared library.

    Raises
    ------
    RuntimeError
        No C compiler, or the compiler failed (its messages included).
    """
    directory = Path(directory)
    cc = compiler or find_compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (cc, gcc, clang)")
    out = Path(output) if output is not None else directory / "libcartpole_policy.so"
    cmd = [cc, *CFLAGS, "-I", str(directory), str(directory / SOURCE_NAME), "-o", str(out), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return out


class CompiledPolicy:
    """An exported policy compiled into a shared library, acting through ``ctypes``.

    It owns one ``cartpole_policy_state`` (allocated here, of the size the library reports) and
    passes it to every call.

    Parameters
    ----------
    library : str or Path
        The shared library built by :func:`compile_c`.
    discrete : bool
        Whether it exports ``cartpole_policy_action`` (else ``cartpole_policy_force``).
    stateful : bool
        Whether the policy carries state between calls (the header's ``CARTPOLE_POLICY_STATEFUL``).
    """

    def __init__(self, library: str | Path, discrete: bool, stateful: bool = False, n_obs: int = 4) -> None:
        self.lib = ctypes.CDLL(str(library))
        self.discrete = bool(discrete)
        self._stateful = bool(stateful)
        self.n_obs = int(n_obs)
        self._obs = (ctypes.c_float * self.n_obs)()
        size_fn = self.lib.cartpole_policy_state_size
        size_fn.restype = ctypes.c_uint
        size_fn.argtypes = []
        self._state = ctypes.create_string_buffer(int(size_fn()))
        if self.discrete:
            self._fn = self.lib.cartpole_policy_action
            self._fn.restype = ctypes.c_int
        else:
            self._fn = self.lib.cartpole_policy_force
            self._fn.restype = ctypes.c_float
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_float * self.n_obs]
        self._reset = self.lib.cartpole_policy_reset
        self._reset.restype = None
        self._reset.argtypes = [ctypes.c_void_p]
        self._reset(self._state)

    @property
    def stateful(self) -> bool:
        """Whether the policy carries state between calls."""
        return self._stateful

    @property
    def flags(self) -> int:
        """``st->flags`` (bit 1: a non-finite observation was given since the reset)."""
        # flags is the struct's last member, an unsigned int: read it from the end, less padding
        raw = bytes(self._state)
        width = ctypes.sizeof(ctypes.c_uint)
        end = len(raw) - (len(raw) % ctypes.alignment(ctypes.c_uint))
        return int.from_bytes(raw[end - width : end], "little")

    def reset(self) -> None:
        """Call ``cartpole_policy_reset`` on the owned state (zeroes it and the flags)."""
        self._reset(self._state)

    def act(self, obs: np.ndarray) -> int | float:
        """The action index (discrete) or the force, N (continuous) for one observation."""
        values = np.asarray(obs, dtype=np.float64).ravel()
        if values.size != self.n_obs:
            raise ValueError(f"expected an observation of {self.n_obs} floats, got {values.size}")
        o = self._obs
        for i, v in enumerate(values):
            o[i] = float(v)
        action: int | float = self._fn(self._state, o)
        return action

    def act_sequence(self, states: np.ndarray) -> np.ndarray:
        """Outputs for ``states`` (N, 4) fed one after another (the policy's state carries over)."""
        out = np.empty(len(states), dtype=np.int64 if self.discrete else np.float64)
        for i, s in enumerate(np.asarray(states, dtype=np.float32)):
            out[i] = self.act(s)
        return out


def load_compiled(directory: str | Path) -> CompiledPolicy:
    """Compile the export in ``directory`` and load it (discrete or continuous, stateful or not,
    from its header)."""
    directory = Path(directory)
    header = (directory / HEADER_NAME).read_text()
    discrete = "#define CARTPOLE_POLICY_DISCRETE 1" in header
    stateful = "#define CARTPOLE_POLICY_STATEFUL 1" in header
    found = re.search(r"#define CARTPOLE_POLICY_N_OBS (\d+)", header)
    return CompiledPolicy(compile_c(directory), discrete, stateful, int(found.group(1)) if found else 4)
