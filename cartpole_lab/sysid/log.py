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

READ_COLUMNS: tuple[str, ...] = ("t_s", *STATE_COLUMNS, "force_cmd_N", "force_applied_N")
"""The columns :func:`read_log` reads, in order."""

PHYSICAL_LIMITS: dict[str, float] = {
    "t_s": 1e7,
    "x_m": 100.0,
    "x_dot_m_s": 100.0,
    "theta_rad": 1e4,
    "theta_dot_rad_s": 1e3,
    "force_cmd_N": 1e5,
    "force_applied_N": 1e5,
}
"""The largest magnitude a physical sample of each column may have (a value beyond is refused)."""

MAX_LOG_BYTES = 256 * 2**20
"""The largest log :func:`read_log` reads (256 MiB)."""

MAX_LOG_ROWS = 100_000
"""The most rows :func:`read_log` reads (over half an hour at 50 Hz; a fit of more would take hours)."""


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
        check_physical(np.column_stack([self.t, self.obs, self.force_cmd, self.force_applied]))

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


def check_physical(data: np.ndarray, lines: np.ndarray | None = None, where: str = "log") -> None:
    """Refuse samples that no rig produces, naming the column and the row.

    ``data`` holds :data:`READ_COLUMNS` in order, one row per step; ``lines`` the file's line
    number of each row (the message names the line where given, else the row index).
    Non-finite values, magnitudes beyond :data:`PHYSICAL_LIMITS` and timestamps that do not
    increase raise :class:`~cartpole_lab.errors.InputFileError`.
    """

    def place(row: int) -> str:
        return f"line {int(lines[row])}" if lines is not None else f"row {row}"

    for j, column in enumerate(READ_COLUMNS):
        values = data[:, j]
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise InputFileError(
                f"{where}: {place(int(bad[0]))}: {column} is {float(values[bad[0]])!r}, not a finite number "
                f"({bad.size} such row(s))"
            )
        limit = PHYSICAL_LIMITS[column]
        bad = np.flatnonzero(np.abs(values) > limit)
        if bad.size:
            raise InputFileError(
                f"{where}: {place(int(bad[0]))}: {column} = {values[bad[0]]:g} is out of range "
                f"(|{column}| <= {limit:g}; {bad.size} such row(s))"
            )
    steps = np.diff(data[:, 0])
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        raise InputFileError(
            f"{where}: {place(int(bad[0]) + 1)}: t_s = {data[bad[0] + 1, 0]:g} does not increase "
            f"(the row before: {data[bad[0], 0]:g})"
        )


def read_log(path: str | Path) -> TrajectoryLog:
    """Read a loop log (CSV, one header row naming :data:`LOG_COLUMNS`; extra columns ignored).

    Only regular files of at most :data:`MAX_LOG_BYTES` and :data:`MAX_LOG_ROWS` rows are read;
    every sample is checked by :func:`check_physical`.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    InputFileError
        A file that is not a regular file, too large, not a CSV text, or lacks a column; a value
        that is not a number, not finite or out of range (naming its column and line).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if not path.is_file():
        raise InputFileError(f"{path}: not a regular file (a device, pipe or directory is not a log)")
    size = path.stat().st_size
    if size > MAX_LOG_BYTES:
        raise InputFileError(f"{path}: {size} bytes, more than the {MAX_LOG_BYTES} a log may have")
    needed = READ_COLUMNS
    rows: list[list[float]] = []
    lines: list[int] = []
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                raise InputFileError(f"{path}: empty log")
            header = [h.strip() for h in header]
            missing = [c for c in needed if c not in header]
            if missing:
                raise InputFileError(f"{path}: missing column(s) {', '.join(missing)}")
            index = [header.index(c) for c in needed]
            for row in reader:
                if not row:
                    continue
                line_no = reader.line_num
                if len(rows) >= MAX_LOG_ROWS:
                    raise InputFileError(f"{path}: more than {MAX_LOG_ROWS} rows (line {line_no})")
                try:
                    rows.append([float(row[i]) for i in index])
                except (ValueError, IndexError):
                    raise InputFileError(
                        f"{path}: line {line_no}: expected numbers in {', '.join(needed)}"
                    ) from None
                lines.append(line_no)
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not a UTF-8 text CSV (byte {exc.start} cannot be decoded)") from None
    except csv.Error as exc:
        raise InputFileError(f"{path}: not a CSV log ({exc})") from None
    data = np.asarray(rows, dtype=np.float64).reshape(-1, len(needed))
    if len(data) < 3:
        raise InputFileError(f"{path}: {len(data)} data row(s), a log needs at least 3")
    check_physical(data, np.asarray(lines), str(path))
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
