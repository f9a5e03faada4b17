"""The ``sb3`` method kind: a Stable-Baselines3 algorithm trained and judged like the agents.

A method ``{kind = "sb3", algo = "PPO", ...}`` trains :func:`cartpole_lab.agents.peers.train_sb3`
on the run's environment (the variant's options and shaping, built as for the agents), for the
study's ``[training] max_env_steps`` environment steps (all ``n_envs`` copies counted; the run also
stops after ``[training] episodes`` episodes), with greedy evaluations on the study's selection
episodes every ``eval_every_steps`` steps (a method key, default 1000) from step 0. The records
are the agents' (``episodes.csv``, ``evaluations.csv`` with ``teacher_steps = 0``, ``final.csv``
with the last and best checkpoints, ``summary.json``, the model under ``model/``), so the report
shows these runs with no special case. The method's other keys replace rl-baselines3-zoo's
hyper-parameters (:data:`cartpole_lab.agents.peers.ZOO_HYPERPARAMS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cartpole_lab.agents import peers
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.study.agent_trainers import _Forward
from cartpole_lab.study.context import ProgressFn, RunContext, TrainedAgent, selection_seed
from cartpole_lab.study.methods import finish_agent

EVAL_EVERY_STEPS = "eval_every_steps"
"""The method key of the steps between greedy evaluations (not an SB3 hyper-parameter)."""


def split_options(
    options: Mapping[str, Any], study_every_steps: int | None = None
) -> tuple[dict[str, Any], int]:
    """A method's keys as (SB3 hyper-parameters, steps between evaluations).

    The steps between evaluations are the method's ``eval_every_steps``, else the study's
    ``[evaluation] every_steps`` (when set, so SB3 and DDQN share one schedule), else 1000.
    """
    hp = {k: v for k, v in options.items() if k != EVAL_EVERY_STEPS}
    every = options.get(EVAL_EVERY_STEPS, study_every_steps or peers.DEFAULT_EVAL_EVERY_STEPS)
    return hp, every


def method_problems(algo: str, options: Mapping[str, Any], max_env_steps: int | None) -> list[str]:
    """What stops an ``sb3`` method from running, as ``key: problem`` lines (empty when it can run).

    A missing package is one line naming the install command; then the hyper-parameters are not
    checked (their names come from the installed classes).
    """
    problems = []
    if max_env_steps is None:
        problems.append(
            "training.max_env_steps: an sb3 method needs a budget in environment steps "
            "([training] max_env_steps or the method's training.max_env_steps)"
        )
    hp, every = split_options(options)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        problems.append(f"{EVAL_EVERY_STEPS}: expected a positive integer, got {every!r}")
    missing = peers.missing_packages(algo)
    if missing:
        problems.append(
            f"algo: SB3 {algo} needs the package{'s' if len(missing) > 1 else ''} {', '.join(missing)}, "
            f"not installed: {peers.INSTALL}"
        )
        return problems
    try:
        peers.resolve_hyperparams(algo, hp)
    except ValueError as exc:
        problems.append(str(exc))
    return problems


def execute_sb3(
    config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None
) -> dict[str, Any]:
    """Train and evaluate one ``sb3`` run (the kind's executor); returns the summary."""
    ctx = RunContext(config, run_dir, progress)
    try:
        trained = train_sb3_run(ctx)
    except Exception:  # keep what was recorded so far, then fail the run
        ctx.write_partial()
        raise
    return finish_agent(ctx, trained, progress)


def train_sb3_run(ctx: RunContext) -> TrainedAgent:
    """Train the run's SB3 algorithm, records forwarded into ``ctx``; saves the model."""
    algo = ctx.config["algo"]
    if ctx.max_env_steps is None:
        raise ConfigError("an sb3 method needs [training] max_env_steps (its budget in environment steps)")
    ev = ctx.config["evaluation"]
    hp, every = split_options(ctx.options, ev.get("every_steps"))
    gamma = peers.resolve_hyperparams(algo, hp).get("gamma", peers.default_hyperparam(algo, "gamma"))
    ctx.raise_on_nonfinite = False
    result = peers.train_sb3(
        algo,
        seed=ctx.seed,
        env_id=ctx.env["id"],
        env_kwargs=ctx.shaped_env_kwargs(gamma),
        eval_env_kwargs=ctx.env_kwargs(),
        hyperparams=hp,
        budget_steps=ctx.max_env_steps,
        max_episodes=ctx.episodes,
        eval_every_steps=every,
        eval_episodes=ev["episodes"],
        eval_seed=selection_seed(ev),
        callback=_Forward([ctx]),
    )
    if ctx.nonfinite:
        raise TrainingDiverged(ctx.nonfinite)
    peers.save_sb3_model(result, ctx.model_dir, extra={"run_id": ctx.run_id})
    info = {k: v for k, v in result.summary().items() if k not in ("wall_seconds", "failed")}
    info.update(method=result.method, teacher=None, algo=algo, env_steps_total=_total_steps(result))
    best = result.best_evaluation
    if best is not None:
        info["best_checkpoint"] = {
            "train_episode": best.episode,
            "env_steps": best.env_steps,
            "mean_return": best.mean_return,
        }
    return TrainedAgent(result.policy, info=info, best_policy=result.best_policy)


def _total_steps(result: peers.SB3TrainingResult) -> int:
    """Environment steps taken, unfinished episodes of the ``n_envs`` copies included."""
    return int(result.model.num_timesteps)
