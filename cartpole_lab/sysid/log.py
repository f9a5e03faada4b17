"""Trajectory logs of the fixed-rate loop (``cartpole-lab loop --log``), read for identification.

The schema is the loop's: :data:`cartpole_lab.rig.loop.LOG_COLUMNS` (re-exported here as
:data:`LOG_COLUMNS`), defined once where the log is written.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cartpole_lab.errors import ConfigError, InputFileError
from cartpole_lab.rig.loop import LOG_COLUMNS as LOG_COLUMNS  # re-exported: the loop owns the log it writes

STATE_COLUMNS: tuple[str, ...] = ("x_m", "x_dot_m_s", "theta_rad", "theta_dot_rad_s")
"""The four state columns: the observation the plant reported at each step."""


@dataclass(frozen=True)
class TrajectoryLog:
    """One logged run: observations and forces, one row per control step.

    Attributes
    ----------
    t : ndarray (N,)
        Observation timestamps, s.
    obs : ndarray (N, 4)
        Observed states ``[x, x_dot, theta, theta_dot]`` (noise and quantisation included).
    force_cmd : ndarray (N,)
        Force sent to the plant at each step, N, held for one ``dt``.
    force_applied : ndarray (N,)
        Force the plant reports it applied, N (equal to ``force_cmd`` where it cannot know).
    """

    t: np.ndarray
    obs: np.ndarray
    force_cmd: np.ndarray
    force_applied: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t)
        if n < 3:
            raise ConfigError(f"log: expected at least 3 rows, got {n}")
        if self.obs.shape != (n, 4) or self.force_cmd.shape != (n,) or self.force_applied.shape != (n,):
            raise ConfigError("log: columns of different lengths")
        for name in ("t", "obs", "force_cmd", "force_applied"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ConfigError(f"log: non-finite values in {name}")
        if np.any(np.diff(self.t) <= 0):
            raise ConfigError("log: t_s must increase from row to row")

    @property
    def dt(self) -> float:
        """The control period, s: the median spacing of the timestamps."""
        return round(float(np.median(np.diff(self.t))), 9)

    @property
    def applied_logged(self) -> bool:
        """Whether ``force_applied`` carries information of its own (differs from the command)."""
        return bool(np.any(np.abs(self.force_applied - self.force_cmd) > 1e-9))

    def __len__(self) -> int:
        return len(self.t)


def read_log(path: str | Path) -> TrajectoryLog:
    """Read a loop log (CSV, one header row naming :data:`LOG_COLUMNS`; extra columns ignored).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        Naming the missing column or the row that is not a number.
    """
    path = Path(path)
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise InputFileError(f"{path}: empty log")
        header = [h.strip() for h in header]
        needed = ("t_s", *STATE_COLUMNS, "force_cmd_N", "force_applied_N")
        missing = [c for c in needed if c not in header]
        if missing:
            raise InputFileError(f"{path}: missing column(s) {', '.join(missing)}")
        index = [header.index(c) for c in needed]
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not row:
                continue
            try:
                rows.append([float(row[i]) for i in index])
            except (ValueError, IndexError):
                raise InputFileError(
                    f"{path}: line {line_no}: expected numbers in {', '.join(needed)}"
                ) from None
    data = np.asarray(rows, dtype=np.float64).reshape(-1, len(needed))
    return TrajectoryLog(t=data[:, 0], obs=data[:, 1:5], force_cmd=data[:, 5], force_applied=data[:, 6])


def write_log(path: str | Path, log: TrajectoryLog, excitation: np.ndarray | None = None) -> None:
    """Write ``log`` in the loop's CSV schema (:data:`LOG_COLUMNS`; the timing columns as an ideal loop's).

    Compute time, deadline misses, lateness and step time are zero; ``t_sched_s`` is ``t``.
    """
    n = len(log)
    exc = np.zeros(n) if excitation is None else np.asarray(excitation, dtype=np.float64)
    with Path(path).open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(LOG_COLUMNS)
        for k in range(n):
            writer.writerow(
                [
                    k,
                    repr(float(log.t[k])),
                    *(repr(float(v)) for v in log.obs[k]),
                    repr(float(log.force_cmd[k])),
                    repr(float(log.force_applied[k])),
                    repr(float(exc[k])),
                    0.0,
                    0,
                    repr(float(log.t[k])),
                    0.0,
                    0.0,
                ]
            )
