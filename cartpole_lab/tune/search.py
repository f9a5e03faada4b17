"""Optuna studies of a search space: storage, sampler, pruner, resuming, parallel workers.

A tuning study lives in an RDB storage: SQLite at ``runs/tune/<study-name>.db`` by default, or
any SQLAlchemy URL (``postgresql://...``) so several machines can share one study. The storage
keeps a heartbeat of each running trial: a trial whose process was killed stops beating, is
marked failed when a later run starts its next trial, and its parameters are tried once more
(Optuna's ``RetryFailedTrialCallback``). ``trials`` is the number of finished (complete or
pruned) trials the study should hold, so re-running the same command resumes where it stopped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym

from cartpole_lab.envs.registration import register_envs
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.report.measures import task_of
from cartpole_lab.tune.objective import InvalidTrialParameters, run_trial
from cartpole_lab.tune.objectives import DEFAULT_OBJECTIVE
from cartpole_lab.tune.report import objective_record
from cartpole_lab.tune.space import TuneSpace

log = logging.getLogger(__name__)

DEFAULT_DIR = Path("runs") / "tune"
"""Where the default SQLite storages live."""

HEARTBEAT_SECONDS = 60
"""How often a running trial records that it is alive."""

GRACE_SECONDS = 180
"""A running trial without a heartbeat for this long is taken as killed (failed, then retried)."""


@contextlib.contextmanager
def quiet_optuna() -> Iterator[None]:
    """Optuna's own INFO lines (study created, trial finished) silenced: library code does not print."""
    import optuna  # optuna: only tuning needs it

    previous = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(min(max(previous, optuna.logging.WARNING), optuna.logging.CRITICAL))
    try:
        yield
    finally:
        optuna.logging.set_verbosity(previous)


class _AfterInterruption(logging.Filter):
    """Drops Optuna's records once the objective was interrupted (Ctrl-C, SIGTERM): its warning
    that the trial failed carries the interruption's traceback; the command line says it stopped.
    The trial itself is stored as failed (Optuna's own handling), so the study stays consistent."""

    def __init__(self) -> None:
        super().__init__()
        self.interrupted = False

    def filter(self, record: logging.LogRecord) -> bool:
        return not self.interrupted


@contextlib.contextmanager
def _interruptible(objective: Callable[[Any], float]) -> Iterator[Callable[[Any], float]]:
    """``objective`` wrapped so that an interruption in it silences Optuna's trial-failed records
    (:class:`_AfterInterruption`) while the ``KeyboardInterrupt`` goes on to the caller."""
    quiet = _AfterInterruption()
    logger = logging.getLogger("optuna.study._optimize")
    logger.addFilter(quiet)

    def wrapped(trial: Any) -> float:
        try:
            return objective(trial)
        except KeyboardInterrupt:
            quiet.interrupted = True
            raise

    try:
        yield wrapped
    finally:
        logger.removeFilter(quiet)


def default_storage(study_name: str, root: str | Path = DEFAULT_DIR) -> str:
    """``sqlite:///runs/tune/<study_name>.db`` (the folder is created)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{root / study_name}.db"


class StorageError(ConfigError):
    """A tuning study's storage cannot be opened: a malformed or unsupported URL, a missing
    database driver, an SQLite file that is not a database, a path that cannot be written."""


def _sqlite_file(url: str) -> str | None:
    """The file of an ``sqlite:///PATH`` URL (``None`` for other URLs and in-memory SQLite)."""
    head = "sqlite:///"
    return url[len(head) :] or None if url.startswith(head) else None


def storage_error(url: str, exc: BaseException) -> StorageError:
    """The one-line :class:`StorageError` of ``exc``, naming the URL (and the SQLite file)."""
    text = " ".join(str(exc).split())
    text = text.split(" (Background on this error at:")[0]
    if text.startswith("(") and ") " in text:  # "(sqlite3.OperationalError) unable to open ..."
        text = text.split(") ", 1)[1]
    text = text.split(" [SQL:")[0]
    file = _sqlite_file(url)
    where = f"storage {url!r}" + (f" (file {file})" if file else "")
    if file and "not a database" in text:
        return StorageError(f"{where}: the file is not an SQLite database ({text})")
    if file and "unable to open" in text:
        return StorageError(f"{where}: cannot create or open the file ({text}); is its folder writable?")
    if isinstance(exc, ImportError):
        return StorageError(f"{where}: no database driver for this URL installed ({text})")
    return StorageError(f"{where}: cannot open the study storage: {type(exc).__name__}: {text}")


@contextlib.contextmanager
def _opening(url: str) -> Iterator[None]:
    """Errors of opening the storage ``url`` as :class:`StorageError` (exit code 2 on the CLI)."""
    from sqlalchemy.exc import SQLAlchemyError

    try:
        yield
    except StorageError:
        raise
    except (SQLAlchemyError, ImportError, ValueError, OSError) as exc:
        raise storage_error(url, exc) from exc


def make_storage(
    url: str, heartbeat_interval: int = HEARTBEAT_SECONDS, grace_period: int = GRACE_SECONDS
) -> Any:
    """An ``optuna.storages.RDBStorage`` on ``url`` with heartbeats and one retry of killed trials.

    Raises
    ------
    StorageError
        ``url`` cannot be opened (the message names it, and its SQLite file).
    """
    import optuna  # optuna: only tuning needs it
    from optuna import storages

    file = _sqlite_file(url)
    if file is not None and Path(file).exists() and not Path(file).is_file():
        raise StorageError(f"storage {url!r}: {file} is not a regular file")

    engine_kwargs = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else None
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna's wording
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if hasattr(storages, "RetryHeartbeatStaleTrialCallback"):  # Optuna >= 4.9
            retry: dict[str, Any] = {
                "heartbeat_stale_trial_callback": storages.RetryHeartbeatStaleTrialCallback(max_retry=1)
            }
        else:
            retry = {"failed_trial_callback": storages.RetryFailedTrialCallback(max_retry=1)}
        with _opening(url):
            return storages.RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat_interval,
                grace_period=grace_period,
                **retry,
            )


def make_sampler(space: TuneSpace, worker: int = 0) -> Any:
    """The space's sampler; worker ``i`` of a parallel run is seeded ``seed + i``."""
    import optuna  # optuna: only tuning needs it

    s = space.sampler
    if s.kind == "random":
        return optuna.samplers.RandomSampler(seed=s.seed + worker)
    return optuna.samplers.TPESampler(seed=s.seed + worker, n_startup_trials=s.n_startup_trials)


def make_pruner(space: TuneSpace) -> Any:
    """The space's pruner (``MedianPruner`` with its settings, or none)."""
    import optuna  # optuna: only tuning needs it

    p = space.pruner
    if p.kind == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(
        n_startup_trials=p.n_startup_trials, n_warmup_steps=p.n_warmup_steps, interval_steps=1
    )


def space_record(space: TuneSpace) -> str:
    """The space as canonical JSON (stored in the study, compared on resume).

    The objective's ``name`` is left out when it is the default (``auc``): the record of a space
    that names no objective is the one stored before objectives had names, so those studies resume.
    """
    data = space.model_dump(mode="json")
    if data["objective"]["name"] == DEFAULT_OBJECTIVE:
        del data["objective"]["name"]
    return json.dumps(data, sort_keys=True)


def open_study(
    space: TuneSpace,
    storage: str | None = None,
    study_name: str | None = None,
    *,
    pruner: Any = None,
    worker: int = 0,
    heartbeat_interval: int = HEARTBEAT_SECONDS,
    grace_period: int = GRACE_SECONDS,
) -> Any:
    """Create or load the study ``study_name`` (default: the space's name) of ``space``.

    Raises
    ------
    ValueError
        The stored study was made with a different space (use another study name).
    """
    import optuna  # optuna: only tuning needs it

    name = study_name or space.name
    url = storage or default_storage(name)
    with quiet_optuna(), _opening(url):
        study = optuna.create_study(
            storage=make_storage(url, heartbeat_interval, grace_period),
            study_name=name,
            direction="maximize",
            sampler=make_sampler(space, worker),
            pruner=pruner if pruner is not None else make_pruner(space),
            load_if_exists=True,
        )
    record = space_record(space)
    stored = study.user_attrs.get("space")
    if stored is None:
        study.set_user_attr("space", record)
        study.set_user_attr("objective", objective_record(space))
    elif stored != record:
        raise ConfigError(
            f"study {name!r} in {url} was made with a different search space; give another --study-name"
        )
    return study


def check_env(space: TuneSpace) -> None:
    """:class:`ConfigError` naming the space's ``env`` unless it is a registered environment with
    a maximum return (what the objective normalises by): checked before any trial, whose failure
    Optuna would only log."""
    register_envs()
    try:
        gym.spec(space.env)
    except gym.error.Error as exc:
        raise ConfigError(
            f"space {space.name!r}: env {space.env!r} is not a registered environment ({exc})"
        ) from None
    if not math.isfinite(task_of(space.env).max_return):
        raise ConfigError(
            f"space {space.name!r}: env {space.env!r} has no maximum return (max_episode_steps) "
            "to normalise by"
        )


def finished_trials(study: Any) -> int:
    """Complete and pruned trials of ``study``."""
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def tune(
    space: TuneSpace,
    trials: int,
    storage: str | None = None,
    study_name: str | None = None,
    *,
    jobs: int = 1,
    pruner: Any = None,
    callback: Callable[[Any, Any], None] | None = None,
    heartbeat_interval: int = HEARTBEAT_SECONDS,
    grace_period: int = GRACE_SECONDS,
) -> Any:
    """Run the study until it holds ``trials`` finished trials; returns the ``optuna.Study``.

    Parameters
    ----------
    space : TuneSpace
        The search space (:func:`cartpole_lab.tune.load_space`).
    trials : int
        Finished (complete or pruned) trials the study should hold; a resumed study runs only
        the rest, ``0`` runs none. Failed trials (a diverged training, a killed process) do not
        count. With ``jobs > 1`` up to ``jobs - 1`` extra trials may finish.
    storage : str, optional
        An RDB URL; default ``sqlite:///runs/tune/<study_name>.db``.
    study_name : str, optional
        Default: the space's name.
    jobs : int
        Trials run in parallel, one process each, sharing the storage (one torch thread each).
    pruner : optuna pruner, optional
        Overrides the space's ``[pruner]``.
    callback : callable, optional
        ``callback(study, frozen_trial)`` after each trial (of this process; ``jobs = 1`` only).
    """
    if trials < 0:
        raise ConfigError(f"trials: expected a non-negative integer, got {trials}")
    if jobs < 1:
        raise ConfigError(f"jobs: expected a positive integer, got {jobs}")
    check_env(space)
    name = study_name or space.name
    url = storage or default_storage(name)
    study = open_study(
        space, url, name, pruner=pruner, heartbeat_interval=heartbeat_interval, grace_period=grace_period
    )
    remaining = trials - finished_trials(study)
    if remaining <= 0:
        return study
    if jobs == 1:
        _optimize(study, space, trials, remaining, [callback] if callback else [])
        return study
    ctx = multiprocessing.get_context("spawn")
    workers = [
        ctx.Process(
            target=_worker,
            args=(
                space.model_dump(mode="json"),
                url,
                name,
                trials,
                remaining,
                i,
                heartbeat_interval,
                grace_period,
            ),
        )
        for i in range(min(jobs, remaining))
    ]
    for w in workers:
        w.start()
    try:
        for w in workers:
            w.join()
    finally:
        for w in workers:
            if w.is_alive():
                w.terminate()
                w.join()
    bad = [w.exitcode for w in workers if w.exitcode not in (0, None)]
    if bad:
        raise RuntimeError(f"{len(bad)} tuning worker(s) failed (exit codes {bad})")
    return study


def _optimize(study: Any, space: TuneSpace, trials: int, remaining: int, callbacks: list[Any]) -> None:
    """Run trials until the study holds ``trials`` finished ones.

    A failed trial (diverged, or an invalid sampled combination) does not count as finished, so
    more are started, up to ``3 * trials`` attempts in this process (a space where most
    combinations fail stops instead of sampling for ever).
    """
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    stop = MaxTrialsCallback(trials, states=(TrialState.COMPLETE, TrialState.PRUNED))
    attempts, left = 0, remaining
    with quiet_optuna(), _interruptible(lambda trial: run_trial(trial, space)) as objective:
        while left > 0 and attempts < 3 * trials:
            study.optimize(
                objective,
                n_trials=left,
                callbacks=[stop, *callbacks],
                catch=(TrainingDiverged, InvalidTrialParameters),
                gc_after_trial=False,
            )
            attempts += left
            left = trials - finished_trials(study)


def _worker(
    space_data: dict[str, Any],
    url: str,
    name: str,
    trials: int,
    remaining: int,
    index: int,
    heartbeat: int,
    grace: int,
) -> None:
    """One process of a parallel run (its own sampler seed ``seed + index``)."""
    space = TuneSpace.model_validate(space_data)
    study = open_study(space, url, name, worker=index, heartbeat_interval=heartbeat, grace_period=grace)
    _optimize(study, space, trials, remaining, [])
