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

``SAC`` and ``TD3`` (continuous actions) also take a teacher: ``teacher``, ``teacher_options``
and the keys of :class:`cartpole_lab.agents.continuous.Teaching` (prefill, demonstration buffer,
behaviour cloning, guided starts), the teacher designed on the variant's ``design_params`` and
effects as a ddqn method's; its steps are charged (``teacher_steps`` in the records).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from cartpole_lab.agents import peers
from cartpole_lab.agents.continuous import Teaching, teacher_assist
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.study.agent_trainers import _Forward
from cartpole_lab.study.context import ProgressFn, RunContext, TrainedAgent, selection_seed
from cartpole_lab.study.methods import finish_agent
from cartpole_lab.validation import validation_messages

EVAL_EVERY_STEPS = "eval_every_steps"
"""The method key of the steps between greedy evaluations (not an SB3 hyper-parameter)."""


TEACHER_OPTIONS = "teacher_options"


def _teaching_keys() -> tuple[str, ...]:
    return (*Teaching.keys(), TEACHER_OPTIONS)


def split_options(
    options: Mapping[str, Any], study_every_steps: int | None = None
) -> tuple[dict[str, Any], int]:
    """A method's keys as (SB3 hyper-parameters, steps between evaluations).

    The steps between evaluations are the method's ``eval_every_steps``, else the study's
    ``[evaluation] every_steps`` (when set, so SB3 and DDQN share one schedule), else 1000.
    The teacher's keys (:func:`teaching_options`) are neither.
    """
    teaching = _teaching_keys()
    hp = {k: v for k, v in options.items() if k != EVAL_EVERY_STEPS and k not in teaching}
    every = options.get(EVAL_EVERY_STEPS, study_every_steps or peers.DEFAULT_EVAL_EVERY_STEPS)
    return hp, every


def teaching_options(options: Mapping[str, Any]) -> tuple[Teaching, dict[str, Any]]:
    """A method's teacher keys as (:class:`~cartpole_lab.agents.continuous.Teaching`, ``teacher_options``)."""
    names = Teaching.keys()
    teaching = Teaching(**{k: v for k, v in options.items() if k in names})
    teacher_options = options.get(TEACHER_OPTIONS) or {}
    if not isinstance(teacher_options, Mapping):
        raise ConfigError(
            f"{TEACHER_OPTIONS}: expected a table of the teacher's options, got {teacher_options!r}"
        )
    return teaching, dict(teacher_options)


def method_problems(
    algo: str,
    options: Mapping[str, Any],
    max_env_steps: int | None,
    actions: Mapping[str, tuple[str, str]] | None = None,
) -> list[str]:
    """What stops an ``sb3`` method from running, as ``key: problem`` lines (empty when it can run).

    A missing package is one line naming the install command; then the hyper-parameters are not
    checked (their names come from the installed classes). ``actions`` (where -> (env id, action
    kind ``"discrete"`` / ``"continuous"``)) are the variants it runs on: an algorithm that cannot
    act there is a problem of that variant. Teacher keys are checked too (SAC and TD3 only).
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
    for where, (env_id, kind) in (actions or {}).items():
        if algo in peers.CONTINUOUS_ONLY and kind != "continuous":
            problems.append(
                f"algo: SB3 {algo} is a continuous-action learner; {where} ({env_id}) has discrete actions"
            )
        elif algo in peers.DISCRETE_ONLY and kind != "discrete":
            problems.append(
                f"algo: SB3 {algo} is a discrete-action learner; {where} ({env_id}) has continuous actions"
            )
    try:
        teaching, _ = teaching_options(options)
    except ValidationError as exc:
        problems.extend(validation_messages(exc))
        return problems
    except ValueError as exc:
        problems.append(" ".join(str(exc).split()))
        return problems
    if teaching.uses_teacher and algo not in peers.CONTINUOUS_ONLY:
        problems.append(f"teacher: SB3 {algo} cannot be taught here (SAC and TD3 can)")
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
    assist = _assist(ctx, algo, gamma)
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
        assist=assist,
    )
    if ctx.nonfinite:
        raise TrainingDiverged(ctx.nonfinite)
    peers.save_sb3_model(result, ctx.model_dir, extra={"run_id": ctx.run_id})
    info = {k: v for k, v in result.summary().items() if k not in ("wall_seconds", "failed")}
    info.update(method=result.method, teacher=result.teacher, algo=algo, env_steps_total=_total_steps(result))
    if assist is not None:  # only for taught runs: the plain ones' summaries stay as they were
        info.update(teacher_steps=assist.teacher_steps(), prefill_steps=assist.prefill_steps)
    best = result.best_evaluation
    if best is not None:
        info["best_checkpoint"] = {
            "train_episode": best.episode,
            "env_steps": best.env_steps,
            "mean_return": best.mean_return,
        }
    return TrainedAgent(result.policy, info=info, best_policy=result.best_policy)


def _total_steps(result: peers.SB3TrainingResult) -> int:
    """Environment steps taken (the teacher's prefill included), unfinished episodes of the
    ``n_envs`` copies included."""
    prefill = int(result.config.get("teaching", {}).get("prefill_steps", 0))
    return prefill + int(result.model.num_timesteps)


def _assist(ctx: RunContext, algo: str, gamma: float | None) -> Any:
    """The run's :class:`~cartpole_lab.agents.continuous.TeacherAssist` (``None``: no teacher)."""
    teaching, teacher_options = teaching_options(ctx.options)
    if not teaching.uses_teacher:
        return None
    teacher = ctx.load_policy(str(teaching.teacher), **teacher_options)  # designed on the variant
    return teacher_assist(
        teaching,
        algo,
        seed=ctx.seed,
        env_id=ctx.env["id"],
        env_kwargs=ctx.shaped_env_kwargs(gamma),
        teacher_env_kwargs=ctx.env_kwargs(),
        teacher=teacher,
    )
