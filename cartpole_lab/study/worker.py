"""The worker side of the runner: execute one task (a run, or several seeds trained together).

A worker never writes into the study's records: it executes in a scratch directory and returns
:class:`~cartpole_lab.study.store.RunOutcome` objects (files as bytes, summary or error), which
the driver commits. So a killed worker or driver can never leave a run that looks complete, and a
Ray worker on another machine needs no shared filesystem.
"""

from __future__ import annotations

import contextlib
import os
import platform
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from queue import Full
from typing import Any

from cartpole_lab._version import __version__
from cartpole_lab.study import methods, store
from cartpole_lab.study.expand import Run

THREADS_PER_RUN = 1
"""Math-library threads per worker: runs are parallel across processes, not inside them."""

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")

_progress_queue: Any = None


def init_worker(progress_queue: Any = None) -> None:
    """Process initializer of the local pool: one math thread, where progress events go, and
    Ctrl-C left to the driver (which terminates the workers), so that it prints no tracebacks."""
    global _progress_queue
    _progress_queue = progress_queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()
    limit_threads()


PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux ``prctl``).

    A worker's parent is the fork server, which exits as soon as the driver dies: its "alive"
    pipe from the driver reaches end-of-file. Every forked worker inherits a copy of that pipe's
    write end, which would keep the server (and so the workers) alive; the worker closes it here.
    So a driver killed even by SIGKILL leaves no worker computing runs that nobody records. Where
    ``prctl`` is unavailable (not Linux) only the pipe is closed.
    """
    from multiprocessing import forkserver

    server: Any = getattr(forkserver, "_forkserver", None)
    alive = getattr(server, "_forkserver_alive_fd", None)
    if alive is not None:
        with contextlib.suppress(OSError):
            os.close(alive)
        server._forkserver_alive_fd = None
    parent = os.getppid()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def limit_threads() -> None:
    """Pin math libraries to :data:`THREADS_PER_RUN` threads (the same under every backend)."""
    for name in THREAD_VARIABLES:
        os.environ[name] = str(THREADS_PER_RUN)  # read by torch and BLAS when they are imported
    torch = sys.modules.get("torch")
    if torch is not None:  # already imported: tell it directly (importing it here would cost seconds)
        torch.set_num_threads(THREADS_PER_RUN)


def _emit(event: dict[str, Any]) -> None:
    queue = _progress_queue
    if queue is None:
        return
    try:
        queue.put_nowait(event)
    except (Full, ValueError, OSError):  # a full, closed or broken queue must never fail a run
        pass


def execute_task(runs: Sequence[Run], study: str, progress_queue: Any = None) -> list[store.RunOutcome]:
    """Execute ``runs`` (one run, or seeds of one agent method trained together) and return outcomes.

    Exceptions of a run (``Exception``, not ``KeyboardInterrupt``) become its ``error``; the
    other runs of the task are unaffected unless the trainer's ensemble fails as a whole.
    """
    global _progress_queue
    if progress_queue is not None:
        _progress_queue = progress_queue

    started = time.time()
    with tempfile.TemporaryDirectory(prefix="cartpole-lab-run-") as scratch:
        dirs = [Path(scratch) / run.run_id for run in runs]
        configs = [{**run.config, "run_id": run.run_id} for run in runs]
        for d in dirs:
            d.mkdir()
        for run in runs:
            _emit({"type": "run_started", "run_id": run.run_id, "episodes": _budget(run)})
        results: list[dict[str, Any] | BaseException]
        try:
            if len(runs) > 1:
                results = methods.execute_agent_ensemble(configs, dirs, _emit)
            else:
                results = [methods.METHOD_KINDS[runs[0].kind](configs[0], dirs[0], _emit)]
        except Exception as exc:  # recorded: each run's error.json has its type, message, traceback
            results = [exc] * len(runs)
        finished = time.time()
        return [
            _outcome(run, d, res, study, started, finished)
            for run, d, res in zip(runs, dirs, results, strict=True)
        ]


def _budget(run: Run) -> int | None:
    training = run.config.get("training")
    return training["episodes"] if training else None


def _outcome(
    run: Run,
    run_dir: Path,
    result: dict[str, Any] | BaseException,
    study: str,
    started: float,
    finished: float,
) -> store.RunOutcome:

    timing = {
        "started_at": datetime.fromtimestamp(started, UTC).isoformat(timespec="seconds"),
        "finished_at": datetime.fromtimestamp(finished, UTC).isoformat(timespec="seconds"),
        "wall_seconds": finished - started,
        "host": platform.node(),
        "pid": os.getpid(),
    }
    head = {
        "schema": store.RECORDS_SCHEMA,
        "run_id": run.run_id,
        "study": study,
        "method": run.method,
        "kind": run.kind,
        "variant": run.variant,
        "seed": run.seed,
        "package_version": __version__,
    }
    files = store.collect_files(run_dir)
    if isinstance(result, BaseException):
        error = {
            **head,
            "status": "failed",
            "error": {
                "type": type(result).__name__,
                "message": str(result),
                "traceback": "".join(traceback.format_exception(result)),
            },
            "timing": timing,
        }
        return store.RunOutcome(run.run_id, run.config, files=files, error=error)
    summary = {**head, "status": "complete", **result}
    summary["timing"] = {**timing, **result.get("timing", {})}
    summary["files"] = sorted([*files, store.CONFIG, store.SUMMARY])
    return store.RunOutcome(run.run_id, run.config, files=files, summary=summary)
