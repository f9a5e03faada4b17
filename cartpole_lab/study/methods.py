"""Executing one run of each method kind: ``execute(run_config, run_dir, progress) -> summary``.

Three kinds exist (:data:`METHOD_KINDS`):

``controller``
    Any :func:`cartpole_lab.load_policy` name (or saved model), designed on the variant's
    ``design_params`` and evaluated only.
``agent``
    A trainer (see :mod:`cartpole_lab.study.trainers`) gets a
    :class:`~cartpole_lab.study.context.RunContext` and returns a
    :class:`~cartpole_lab.study.context.TrainedAgent`; then the greedy policy (and the best
    checkpoint, if kept) is evaluated on the run's final episodes.
``sb3``
    A Stable-Baselines3 algorithm (see :mod:`cartpole_lab.study.sb3_trainer`), recorded and
    evaluated as an agent.

An executor writes its records into ``run_dir`` (a scratch directory of the worker; the runner
commits it) and returns the deterministic part of the summary.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.entry_points import resolve
from cartpole_lab.evaluation import evaluate
from cartpole_lab.study import store
from cartpole_lab.study.context import ProgressFn, RunContext, TrainedAgent, write_run_files
from cartpole_lab.study.environment import env_kwargs, make_controller
from cartpole_lab.study.spec import OWN_CONDITION
from cartpole_lab.study.trainers import get_trainer


def _per_episode_rows(result: Any) -> list[dict[str, Any]]:
    """One dict per episode of an ``EvaluationResult``: its fixed columns and every per-episode array."""
    n = result.episodes
    arrays = {
        f.name: getattr(result, f.name)
        for f in fields(result)
        if isinstance(getattr(result, f.name), np.ndarray) and getattr(result, f.name).shape[:1] == (n,)
    }
    rename = {"returns": "return", "lengths": "length"}
    rows = []
    for i in range(n):
        row: dict[str, Any] = {"episode": i, "seed": result.seed + i}
        for name, values in arrays.items():
            v = values[i]
            row[rename.get(name, name)] = v.item() if hasattr(v, "item") else v
        rows.append(row)
    return rows


def _stats(result: Any) -> dict[str, Any]:
    """Deterministic summary statistics of an evaluation (wall-clock keys removed)."""
    return {k: v for k, v in result.summary().items() if k not in store.WALL_CLOCK_COLUMNS}


def final_evaluation(
    policy: Any,
    config: Mapping[str, Any],
    progress: ProgressFn | None = None,
    checkpoint: str = "last",
) -> tuple[list[dict[str, Any]], dict[str, Any], float]:
    """Evaluate ``policy`` on the run's final episodes.

    The last checkpoint (``checkpoint="last"``) is evaluated on the run's environment and every
    evaluation condition; the best one (``"best"``) on the run's environment only, on the same
    episodes. Returns the rows of ``final.csv``, the per-condition statistics and the seconds it took.
    """
    ev = config["evaluation"]
    rows: list[dict[str, Any]] = []
    stats: dict[str, Any] = {}
    seconds = 0.0
    targets = [(OWN_CONDITION, config["env"])]
    if checkpoint == "last":
        targets += [(c["name"], c) for c in ev["conditions"]]
    for name, env in targets:
        if progress:
            progress({"type": "final_evaluation", "run_id": config.get("run_id"), "condition": name})
        result = evaluate(
            policy, env["id"], episodes=ev["final_episodes"], seed=ev["seed"], **env_kwargs(env)
        )
        seconds += result.wall_seconds
        rows.extend({"condition": name, "checkpoint": checkpoint, **row} for row in _per_episode_rows(result))
        stats[name] = _stats(result)
    return rows, stats, seconds


def execute_controller(
    config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Evaluate a controller: ``final.csv`` (and header-only training files); returns the summary."""
    policy = make_controller(config)
    rows, stats, seconds = final_evaluation(policy, config, progress)
    write_run_files(run_dir, [], [], rows)
    return {"final": stats, "timing": {"evaluation_seconds": seconds}}


def execute_agent(
    config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Train with the run's trainer, then evaluate the greedy policy; returns the summary."""
    entry = get_trainer(config["trainer"], allow_import=True)  # a run the driver's preflight let through
    ctx = RunContext(config, run_dir, progress)
    try:
        trained = entry.train(ctx)
    except Exception:  # keep what was recorded so far, then fail the run
        ctx.write_partial()
        raise
    return finish_agent(ctx, trained, progress)


def finish_agent(
    ctx: RunContext, trained: TrainedAgent, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Final evaluation and records of a trained run; returns the summary."""
    rows, stats, seconds = final_evaluation(trained.policy, ctx.config, progress)
    best_stats = None
    if trained.best_policy is not None:
        best_rows, best_stats, best_seconds = final_evaluation(
            trained.best_policy, ctx.config, progress, checkpoint="best"
        )
        rows += best_rows
        seconds += best_seconds
    write_run_files(ctx.run_dir, ctx.episode_rows, ctx.evaluation_rows, rows)
    last = ctx.episode_rows[-1] if ctx.episode_rows else {}
    training = {
        "episodes": len(ctx.episode_rows),
        "env_steps": int(last.get("env_steps", 0)),
        "evaluations": ctx._eval_index,
        **trained.info,
    }
    wall = float(last.get("wall_seconds") or 0.0)  # seconds since training began
    timing = {"evaluation_seconds": seconds + ctx.evaluation_seconds, "training_seconds": wall}
    summary = {"final": stats, "training": training, "timing": timing}
    if best_stats is not None:
        summary["final_best"] = best_stats
    return summary


SB3_EXECUTOR = "cartpole_lab.study.sb3_trainer:execute_sb3"
"""Entry point of the ``sb3`` kind's executor (resolved when an sb3 run executes, so that the
study package does not import the agents to list or check anything else)."""


def execute_sb3(
    config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Train a Stable-Baselines3 algorithm, then evaluate its greedy policy like an agent's
    (:func:`cartpole_lab.study.sb3_trainer.execute_sb3`); returns the summary."""
    summary: dict[str, Any] = resolve(SB3_EXECUTOR)(config, run_dir, progress)
    return summary


def execute_agent_ensemble(
    configs: Sequence[Mapping[str, Any]], run_dirs: Sequence[Path], progress: ProgressFn | None = None
) -> list[dict[str, Any] | BaseException]:
    """Train several seeds of one agent method together (the trainer's ``train_ensemble``)."""
    entry = get_trainer(configs[0]["trainer"], allow_import=True)  # as execute_agent
    ctxs = [RunContext(c, d, progress) for c, d in zip(configs, run_dirs, strict=True)]
    if entry.train_ensemble is None or len(ctxs) == 1:
        results: list[TrainedAgent | BaseException] = []
        for ctx in ctxs:
            try:
                results.append(entry.train(ctx))
            except Exception as exc:  # recorded in the run's error.json (traceback too); the others go on
                results.append(exc)
    else:
        results = list(entry.train_ensemble(ctxs))
    out: list[dict[str, Any] | BaseException] = []
    for ctx, res in zip(ctxs, results, strict=True):
        if isinstance(res, BaseException):
            ctx.write_partial()
            out.append(res)
            continue
        try:
            out.append(finish_agent(ctx, res, progress))
        except Exception as exc:  # recorded in the run's error.json (traceback too); the others go on
            out.append(exc)
    return out


MethodKind = Callable[[Mapping[str, Any], Path, ProgressFn | None], dict[str, Any]]


METHOD_KINDS: dict[str, MethodKind] = {
    "controller": execute_controller,
    "agent": execute_agent,
    "sb3": execute_sb3,
}
"""Method kind -> ``execute(run_config, run_dir, progress) -> summary``."""
