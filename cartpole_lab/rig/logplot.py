"""A figure of one loop log: x, theta, the force, deadline misses and link errors (PNG, headless).

``cartpole-lab plot LOG.csv`` draws five panels against time: the cart position, the pole angle
(degrees), the commanded and applied force with the excitation, each step's lateness with its
deadline misses marked, and the link's errors where the log has link columns (any column whose
name starts with ``link_`` or ``crc_``, e.g. those a serial rig's log carries). The file is
written by a temporary name and a rename, so a failed plot leaves nothing.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from cartpole_lab.errors import InputFileError
from cartpole_lab.sysid.log import MAX_LOG_BYTES

NEEDED = ("t_s", "x_m", "theta_rad", "force_cmd_N")
"""Columns a log must have to be plotted."""

LINK_PREFIXES = ("link_", "crc_")


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """Every numeric column of a loop CSV log, by name (a regular file; the needed ones present)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if not path.is_file():
        raise InputFileError(f"{path}: not a regular file")
    if path.stat().st_size > MAX_LOG_BYTES:
        raise InputFileError(f"{path}: larger than {MAX_LOG_BYTES} bytes")
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputFileError(f"{path}: not a CSV log ({exc.__class__.__name__})") from None
    if not rows:
        raise InputFileError(f"{path}: empty log")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in NEEDED if c not in header]
    if missing:
        raise InputFileError(f"{path}: missing column(s) {', '.join(missing)}")
    body = [r for r in rows[1:] if r]
    if len(body) < 2:
        raise InputFileError(f"{path}: {len(body)} data row(s), a plot needs at least 2")
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        values = []
        for line, row in enumerate(body, start=2):
            try:
                values.append(float(row[j]))
            except (ValueError, IndexError):
                if name in NEEDED:
                    raise InputFileError(f"{path}: line {line}: {name} is not a number") from None
                values = []
                break
        if values:
            out[name] = np.asarray(values)
    for name in NEEDED:
        bad = np.flatnonzero(~np.isfinite(out[name]))
        if bad.size:
            raise InputFileError(f"{path}: line {int(bad[0]) + 2}: {name} is not finite")
    return out


def plot_log(path: str | Path, out: str | Path, title: str | None = None) -> Path:
    """Draw the log at ``path`` into the PNG ``out``; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = read_columns(path)
    out = Path(out)
    t = cols["t_s"]
    link = [n for n in cols if n.startswith(LINK_PREFIXES)]
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    ax_x, ax_th, ax_f, ax_dl, ax_link = axes
    ax_x.plot(t, cols["x_m"], lw=1)
    ax_x.set_ylabel("x, m")
    ax_th.plot(t, np.degrees(cols["theta_rad"]), lw=1, color="tab:orange")
    ax_th.set_ylabel("θ, deg")
    ax_f.plot(t, cols["force_cmd_N"], lw=1, label="command")
    if "force_applied_N" in cols:
        ax_f.plot(t, cols["force_applied_N"], lw=1, alpha=0.7, label="applied")
    if "excitation_N" in cols and np.any(cols["excitation_N"] != 0):
        ax_f.plot(t, cols["excitation_N"], lw=0.8, alpha=0.6, label="excitation")
    ax_f.set_ylabel("F, N")
    ax_f.legend(loc="upper right", fontsize=8)
    misses = cols.get("deadline_miss")
    n_miss = int(np.sum(misses > 0)) if misses is not None else 0
    if "lateness_ms" in cols:
        ax_dl.plot(t, cols["lateness_ms"], lw=0.8, color="tab:gray", label="lateness")
    if misses is not None and n_miss:
        hit = misses > 0
        level = cols["lateness_ms"][hit] if "lateness_ms" in cols else np.ones(n_miss)
        ax_dl.scatter(t[hit], level, s=8, color="tab:red", label=f"deadline miss ({n_miss})", zorder=3)
    ax_dl.set_ylabel("late, ms")
    ax_dl.legend(loc="upper right", fontsize=8)
    ax_dl.set_title(
        f"deadline misses: {n_miss} of {len(t)} steps" if misses is not None else "no deadline column",
        fontsize=9,
    )
    if link:
        for name in link:
            ax_link.step(t, cols[name], where="post", lw=1, label=name)
        ax_link.legend(loc="upper left", fontsize=8)
        ax_link.set_title("link errors", fontsize=9)
    else:
        ax_link.text(
            0.5, 0.5, "no link columns in this log", ha="center", va="center", transform=ax_link.transAxes
        )
    ax_link.set_ylabel("count")
    ax_link.set_xlabel("t, s")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title or str(path), fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".png", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=100, format="png")
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return out


def summary(path: str | Path) -> dict[str, float]:
    """Steps, duration, deadline misses and the RMS of x and theta of a log (for the command's line)."""
    cols = read_columns(path)
    misses = cols.get("deadline_miss")
    return {
        "steps": float(len(cols["t_s"])),
        "seconds": float(cols["t_s"][-1] - cols["t_s"][0]),
        "deadline_misses": float(np.sum(misses > 0)) if misses is not None else math.nan,
        "x_rms_m": float(np.sqrt(np.mean(cols["x_m"] ** 2))),
        "theta_rms_deg": float(np.degrees(np.sqrt(np.mean(cols["theta_rad"] ** 2)))),
    }
