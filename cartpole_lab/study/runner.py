"""Run a study: expand it, skip complete runs, execute the rest in parallel, commit the records.

Backends: ``local`` (a ``ProcessPoolExecutor`` of ``jobs`` spawned processes) and ``ray`` (tasks
on an existing cluster at ``address`` or on a local Ray instance). Both execute the same worker
function (:func:`cartpole_lab.study.worker.execute_task`) with one math thread per run, so a study
gives the same records under either backend and any ``jobs``; only wall-clock columns differ
(:data:`cartpole_lab.study.store.WALL_CLOCK_COLUMNS`, the ``timing`` key of the summaries).

The library is silent: progress goes to the ``on_event`` callback as plain dicts (the CLI renders
them with rich).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import queue as queue_module
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cartpole_lab._version import __version__
from cartpole_lab.errors import ConfigError, RecordsError
from cartpole_lab.provenance import head_commit
from cartpole_lab.study import store
from cartpole_lab.study.expand import Run, expand
from cartpole_lab.study.preflight import preflight
from cartpole_lab.study.spec import StudySpec
from cartpole_lab.study.trainers import supports_ensemble
from cartpole_lab.study.worker import (
    THREAD_VARIABLES,
    THREADS_PER_RUN,
    execute_task,
    init_worker,
    limit_threads,
)

EventFn = Callable[[dict[str, Any]], None]
BACKENDS = ("local", "ray")


class BrokenRecordsError(RecordsError):
    """Runs whose ``summary.json`` does not verify, with ``redo_broken=False`` (``--no-redo``)."""


@dataclass
class StudyResult:
    """What ``run_study`` did."""

    study: str
    records_dir: Path
    runs: list[Run]
    skipped: list[str] = field(default_factory=list)
    """Runs already complete before this call."""
    completed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    """Run id -> ``"Type: message"`` of the runs that failed in this call."""
    broken: dict[str, list[str]] = field(default_factory=dict)
    """Run id -> problems of the runs whose records did not verify (redone in this call)."""
    elsewhere: list[str] = field(default_factory=list)
    """Runs that another runner on the same directory completed while this one ran."""
    wall_seconds: float = 0.0


def default_jobs() -> int:
    """The number of usable cores."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def plan(spec: StudySpec, runs_dir: str | Path = "runs") -> tuple[list[Run], dict[str, store.RunStatus]]:
    """The study's runs and the status of each on disk."""
    directory = store.study_dir(runs_dir, spec.name, spec.is_quick)
    runs = expand(spec)
    return runs, {r.run_id: store.run_status(directory / r.run_id, r.config) for r in runs}


ENSEMBLE_OVERHEAD = 4.0
"""Cost of one step of a batched ensemble's shared work (the batched update, the loop), in units of
one seed's own work: about 3.7 for DDQN (one seed 0.47 ms per step, ten seeds 1.38 ms, see
``benchmarks/RESULTS.md``, Agents). Used by :func:`estimated_cost` only."""

TEACHER_FACTOR = 2.0
"""Cost factor of a method with a ``teacher``: training the teacher in the run (hill climbing),
its prefill and the longer episodes of a helped learner about double the run (``seed_report``:
121 s for ``ddqn-hc`` against 76 s for ``ddqn``)."""

EARLY_STOP_FACTOR = 0.75
"""Cost factor of a method that may stop once solved (``stop_on_solved`` not set to false):
``seed_report``'s ``ddqn-report`` took 0.64 of ``ddqn``, ``ddqn-hc-report`` 0.92 of ``ddqn-hc``."""


def estimated_cost(task: Sequence[Run]) -> float:
    """A rough relative cost of a task, used only to start the longest tasks first.

    The training budget (episodes; ``max_env_steps / 100`` without episodes; 1 for a run without
    training, such as a controller's evaluation) times ``ENSEMBLE_OVERHEAD + seeds`` for the
    seeds trained together in the task, times :data:`TEACHER_FACTOR` with a teacher and
    :data:`EARLY_STOP_FACTOR` when the method may stop once solved. Only the order of the tasks
    depends on it, never a record.
    """
    config = task[0].config
    training = config.get("training") or {}
    budget = training.get("episodes") or (training.get("max_env_steps") or 0) / 100 or 1
    options = config.get("options") or {}
    cost = float(budget) * (ENSEMBLE_OVERHEAD + len(task))
    if options.get("teacher") is not None:
        cost *= TEACHER_FACTOR
    if training and options.get("stop_on_solved", True) is not False:
        cost *= EARLY_STOP_FACTOR
    return cost


def make_tasks(runs: Sequence[Run], jobs: int) -> list[list[Run]]:
    """Group runs into tasks and order them longest first (:func:`estimated_cost`).

    Seeds of one agent method and variant go together when its trainer trains ensembles (one
    batched ensemble is much cheaper than its seeds apart); other runs go alone. The groups are
    split so that ``jobs`` workers finish together: into enough chunks to keep them all busy
    when there are fewer groups than workers; otherwise the cheapest groups in two halves until
    the number of ensemble tasks is a multiple of ``jobs`` (with 5 groups on 2 workers, the last
    group would otherwise run alone on one worker while the other idles). Then longest first, so
    that the short tasks fill the gaps at the end (longest-processing-time-first list scheduling).
    """
    groups: dict[tuple[str, str], list[Run]] = {}
    singles: list[list[Run]] = []
    for run in runs:
        key = run.group_key
        if key is not None and supports_ensemble(run.config["trainer"], allow_import=True):  # after preflight
            groups.setdefault(key, []).append(run)
        else:
            singles.append([run])
    chunks = dict.fromkeys(groups, max(1, math.ceil(jobs / len(groups))) if groups else 1)
    if jobs > 1 and len(groups) > jobs:
        splittable = [
            key for key in sorted(groups, key=lambda k: estimated_cost(groups[k])) if len(groups[key]) > 1
        ]
        for key in splittable[: -len(groups) % jobs]:
            chunks[key] = 2
    tasks: list[list[Run]] = []
    for key, members in groups.items():
        n = min(chunks[key], len(members))
        size = math.ceil(len(members) / n)
        tasks.extend(members[i : i + size] for i in range(0, len(members), size))
    return sorted(tasks + singles, key=estimated_cost, reverse=True)  # stable: ties keep their order


def run_study(
    spec: StudySpec,
    *,
    runs_dir: str | Path = "runs",
    jobs: int | None = None,
    backend: str = "local",
    address: str | None = None,
    on_event: EventFn | None = None,
    spec_path: str | Path | None = None,
    redo_broken: bool = True,
) -> StudyResult:
    """Run every run of ``spec`` that is not complete yet; return what happened.

    Complete runs (a ``summary.json`` whose checksums and config verify, see
    :func:`~cartpole_lab.study.store.verify_run`) are skipped; broken, failed and incomplete
    ones are run again from scratch. Each run is claimed with a file lock before it is executed
    (:class:`~cartpole_lab.study.store.RunClaim`): several runners on one runs directory share
    the work, none executes a run that another holds or has completed, and one whose runs are all
    held by others waits for them (taking over any whose runner died). A run that raises or
    reports a non-finite loss is recorded as failed (``error.json``) and the study goes on.

    Parameters
    ----------
    spec : StudySpec
        The study, already resolved for ``--quick`` if wanted.
    runs_dir : path
        Root of the records (``runs/``).
    jobs : int, optional
        Parallel workers (default: the number of cores).
    backend : {"local", "ray"}
        Process pool on this machine, or Ray.
    address : str, optional
        Ray cluster address (``ray`` backend); a local Ray instance with ``jobs`` CPUs otherwise.
    on_event : callable, optional
        Receives progress events: ``study_started``, ``run_started``, ``episode``,
        ``evaluation``, ``final_evaluation``, ``run_finished``, ``run_failed``, ``study_finished``.
    spec_path : path, optional
        The study file, recorded in the manifest.

    redo_broken : bool
        Redo runs whose records do not verify (default); ``False`` raises
        :class:`BrokenRecordsError` naming them instead (nothing has run).

    Raises
    ------
    StudySpecError
        A method or environment that does not exist or rejects its options (nothing has run).
    BrokenRecordsError
        ``redo_broken=False`` and some records do not verify.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    jobs = jobs or default_jobs()
    if jobs <= 0:
        raise ConfigError(f"jobs: expected a positive integer, got {jobs!r}")
    emit = on_event or (lambda event: None)
    start = time.perf_counter()
    preflight(spec, str(spec_path) if spec_path else None)
    directory = store.study_dir(runs_dir, spec.name, spec.is_quick)
    runs, status = plan(spec, runs_dir)
    directory.mkdir(parents=True, exist_ok=True)
    store.write_manifest(directory, _manifest(spec, runs, spec_path))
    result = StudyResult(spec.name, directory, runs)
    for r in runs:
        if status[r.run_id] is store.RunStatus.BROKEN:
            result.broken[r.run_id] = store.verify_run(directory / r.run_id, r.config)
    if result.broken and not redo_broken:
        first, problems = next(iter(result.broken.items()))
        raise BrokenRecordsError(
            f"{len(result.broken)} run(s) of {spec.name} have records that do not verify, e.g. {first}: "
            f"{problems[0]} (run without --no-redo to redo them)"
        )
    for run_id, problems in result.broken.items():
        emit({"type": "run_broken", "run_id": run_id, "problems": problems})
    result.skipped = [r.run_id for r in runs if status[r.run_id] is store.RunStatus.COMPLETE]
    todo = [r for r in runs if status[r.run_id] is not store.RunStatus.COMPLETE]
    tasks = make_tasks(todo, jobs)
    emit(
        {
            "type": "study_started",
            "study": spec.name,
            "total": len(runs),
            "skipped": len(result.skipped),
            "todo": len(todo),
            "broken": len(result.broken),
            "jobs": jobs,
            "backend": backend,
        }
    )
    if tasks:
        pool: _Backend = _LocalBackend(jobs) if backend == "local" else _RayBackend(jobs, address)
        finished = False
        try:
            _drive(pool, tasks, spec.name, directory, jobs, emit, result, status)
            finished = True
        finally:
            pool.close(stop_workers=not finished)
    result.wall_seconds = time.perf_counter() - start
    emit(
        {
            "type": "study_finished",
            "study": spec.name,
            "completed": len(result.completed),
            "failed": len(result.failed),
            "skipped": len(result.skipped),
            "elsewhere": len(result.elsewhere),
            "wall_seconds": result.wall_seconds,
        }
    )
    return result


def _drive(
    pool: _Backend,
    tasks: list[list[Run]],
    study: str,
    directory: Path,
    jobs: int,
    emit: EventFn,
    result: StudyResult,
    planned: dict[str, store.RunStatus],
) -> None:
    pending = deque(tasks)
    inflight: dict[Any, list[Run]] = {}
    finished: set[str] = set()
    claims: dict[str, store.RunClaim] = {}
    waiting: list[Run] = []  # held by another runner: retried until done there or free
    last_retry = time.monotonic()

    def forward_events() -> None:
        # Progress events travel apart from results: drop the late ones of finished runs, so
        # that every consumer sees run_started ... run_finished in order.
        for event in pool.events():
            if event.get("run_id") not in finished:
                emit(event)

    def done_elsewhere(run_id: str) -> tuple[store.RunStatus, ...]:
        if planned.get(run_id) is store.RunStatus.FAILED:
            return (store.RunStatus.COMPLETE,)
        return (store.RunStatus.COMPLETE, store.RunStatus.FAILED)

    def claimed(task: list[Run]) -> list[Run]:
        mine = []
        for run in task:
            claim = store.RunClaim.try_take(directory, run.run_id)
            if claim is None:
                waiting.append(run)
            elif store.run_status(directory / run.run_id, run.config) in done_elsewhere(run.run_id):
                claim.release()  # another runner finished it (or saw it fail) since we planned
                result.elsewhere.append(run.run_id)
                emit({"type": "run_elsewhere", "run_id": run.run_id})
            else:
                claims[run.run_id] = claim
                mine.append(run)
        return mine

    try:
        while pending or inflight or waiting:
            while pending and len(inflight) < jobs:
                task = claimed(pending.popleft())
                if task:
                    inflight[pool.submit(task, study)] = task
            if not pending and waiting and time.monotonic() - last_retry > 0.5:
                pending.extend([run] for run in waiting)
                waiting.clear()
                last_retry = time.monotonic()
            forward_events()
            if not inflight:
                time.sleep(0.1)
                continue
            done = pool.wait(list(inflight), timeout=0.1)
            if done:
                forward_events()
            for handle, outcomes in done:
                task = inflight.pop(handle)
                if isinstance(outcomes, BaseException):
                    outcomes = [_crashed(run, outcomes) for run in task]
                for outcome in outcomes:
                    store.commit_run(directory / outcome.run_id, outcome)
                    finished.add(outcome.run_id)
                    claims.pop(outcome.run_id).release()
                    if outcome.error is not None:
                        err = outcome.error["error"]
                        message = f"{err['type']}: {err['message']}"
                        result.failed[outcome.run_id] = message
                        emit({"type": "run_failed", "run_id": outcome.run_id, "error": message})
                    else:
                        result.completed.append(outcome.run_id)
                        emit(
                            {
                                "type": "run_finished",
                                "run_id": outcome.run_id,
                                "final": outcome.summary["final"],
                            }
                        )
        forward_events()
    finally:
        for claim in claims.values():
            claim.release()


def _crashed(run: Run, exc: BaseException) -> store.RunOutcome:
    error = {
        "schema": store.RECORDS_SCHEMA,
        "run_id": run.run_id,
        "method": run.method,
        "kind": run.kind,
        "variant": run.variant,
        "seed": run.seed,
        "status": "failed",
        "error": {"type": type(exc).__name__, "message": f"the worker died: {exc}", "traceback": ""},
    }
    return store.RunOutcome(run.run_id, run.config, error=error)


def _manifest(spec: StudySpec, runs: list[Run], spec_path: str | Path | None) -> dict[str, Any]:

    return {
        "study": spec.name,
        "description": spec.description,
        "quick": spec.is_quick,
        "spec_path": str(spec_path) if spec_path else None,
        "spec": spec.model_dump(mode="json", exclude={"quick"}),
        "runs": [
            {"run_id": r.run_id, "method": r.method, "kind": r.kind, "variant": r.variant, "seed": r.seed}
            for r in runs
        ],
        "package_version": __version__,
        "git_commit": _git_commit(),
        "written_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _git_commit() -> str | None:
    """The checkout's ``HEAD`` commit for the manifest (``None`` outside git)."""
    return head_commit()


# --- backends -------------------------------------------------------------------------------------


class _Backend:
    def submit(self, task: list[Run], study: str) -> Any:
        raise NotImplementedError

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, Any]]:
        """Finished handles with their outcome list (or the exception that killed the task)."""
        raise NotImplementedError

    def events(self) -> list[dict[str, Any]]:
        raise NotImplementedError

    def close(self, stop_workers: bool) -> None:
        """Release the workers; ``stop_workers``: stop the tasks in flight too (interrupted)."""
        raise NotImplementedError


_PRELOAD = ["cartpole_lab", "cartpole_lab.study.worker", "cartpole_lab.study.methods", "control"]
"""What the fork server imports once for every worker: the package, and python-control, which the
package imports only when a controller is designed (every study's LQR methods need it)."""


def _worker_context() -> multiprocessing.context.BaseContext:
    """Workers forked from a fork server that has imported the package once (fast to start, and
    no state inherited from the driver, as with Ray); the server starts with one math thread."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(_PRELOAD)
    from multiprocessing import forkserver

    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: str(THREADS_PER_RUN) for name in THREAD_VARIABLES})
    try:
        forkserver.ensure_running()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    return context


class _LocalBackend(_Backend):
    """Worker processes forked from a fork server (see :func:`_worker_context`)."""

    def __init__(self, jobs: int) -> None:
        self._context = _worker_context()
        self._queue = self._context.Queue()
        self._jobs = jobs
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self._jobs, mp_context=self._context, initializer=init_worker, initargs=(self._queue,)
        )

    def submit(self, task: list[Run], study: str) -> Future[list[store.RunOutcome]]:
        try:
            return self._pool.submit(execute_task, task, study)
        except BrokenProcessPool:
            self._pool = self._new_pool()
            return self._pool.submit(execute_task, task, study)

    def wait(
        self, handles: list[Future[list[store.RunOutcome]]], timeout: float
    ) -> list[tuple[Future[list[store.RunOutcome]], Any]]:
        done, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        out: list[tuple[Future[list[store.RunOutcome]], list[store.RunOutcome] | BaseException]] = []
        for f in done:
            try:
                out.append((f, f.result()))
            except BrokenProcessPool as exc:
                out.append((f, exc))
        if any(isinstance(r, BrokenProcessPool) for _, r in out):
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
        return out

    def events(self) -> list[dict[str, Any]]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue_module.Empty:
                return out

    def close(self, stop_workers: bool) -> None:
        if not stop_workers:
            self._pool.shutdown(wait=True)
            self._queue.close()
            return
        # Interrupted: the workers must not go on computing runs that nobody will record.
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=5)
        self._queue.close()


def _ray_task(task: list[Run], study: str, progress_queue: Any) -> list[store.RunOutcome]:

    limit_threads()
    return execute_task(task, study, progress_queue)


class _RayBackend(_Backend):
    """Ray tasks of one CPU each; outcomes come back to the driver, which writes the records."""

    def __init__(self, jobs: int, address: str | None) -> None:
        try:
            import ray
            from ray.util.queue import Queue
        except ImportError as exc:  # pragma: no cover - ray is in the dev extra
            raise ConfigError("backend ray: the 'ray' package is not installed (pip install ray)") from exc
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
            else:
                ray.init(
                    num_cpus=jobs, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False
                )
            self._started = True
        self._queue = Queue(actor_options={"num_cpus": 0})
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        self._submitted: list[Any] = []

    def submit(self, task: list[Run], study: str) -> Any:
        ref = self._remote.remote(task, study, self._queue)
        self._submitted.append(ref)
        return ref

    def wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, Any]]:
        ray = self._ray
        done, _ = ray.wait(handles, num_returns=1, timeout=timeout)
        out = []
        for ref in done:
            try:
                out.append((ref, ray.get(ref)))
            except (ray.exceptions.RayError, OSError) as exc:  # a dead worker or node
                out.append((ref, exc))
        return out

    def events(self) -> list[dict[str, Any]]:
        from ray.util.queue import Empty

        out = []
        while not self._queue.empty():
            try:
                out.extend(self._queue.get_nowait_batch(self._queue.qsize()))
            except (Empty, self._ray.exceptions.RayError):  # emptied meanwhile, or the queue is gone
                break
        return out

    def close(self, stop_workers: bool) -> None:
        try:
            if stop_workers:  # on a cluster the tasks would otherwise go on
                for ref in self._submitted:
                    try:
                        self._ray.cancel(ref, force=True)
                    except self._ray.exceptions.RayError:  # already finished or gone
                        pass
            self._queue.shutdown()
        finally:
            if self._started:
                self._ray.shutdown()
