"""The learning agents of :mod:`cartpole_lab.agents` as study methods: ``hill-climbing`` and ``ddqn``.

:data:`HILL_CLIMBING` and :data:`DDQN` are the entries that
:data:`cartpole_lab.study.trainers.BUILTIN_TRAINERS` names. A method's keys are the fields of
``HillClimbingConfig`` / ``DDQNConfig`` except those the study owns:

- ``episodes``, ``max_env_steps``: the study's ``[training]`` (or the method's ``training``);
- ``eval_every``, ``eval_episodes``, ``eval_seed``: the study's ``[evaluation]``;
- ``final_eval``: the runner evaluates every trained policy itself (``final.csv``);
- ``on_divergence``: a diverged seed is always a failed run and never stops the others.

``ddqn`` also takes ``preset`` (a name of :mod:`cartpole_lab.agents.presets`: its values are the
base, the method's other keys override them, and each run's config records the resolved values)
and ``teacher`` (for ``prefill_episodes`` and ``guided_steps``): any
``load_policy`` name or saved model, designed on the variant's ``design_params``, with
``teacher_options`` as its keyword arguments; or ``"hill-climbing"``: a hill-climbing teacher
trained first in the same run from the run's seed (``teacher_options`` = its ``HillClimbingConfig``
keys), whose environment steps are charged to the run. Seeds of one ``ddqn`` method and variant
are trained together by ``train_ddqn_ensemble`` (a seed's results do not depend on its companions).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError

from cartpole_lab.agents import DDQNConfig, HillClimbingConfig, save_model, train_hill_climbing
from cartpole_lab.agents.presets import preset_config
from cartpole_lab.agents.teachers import HC_TEACHER, make_teacher
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.policies import known_policies
from cartpole_lab.study.context import RunContext, TrainedAgent, selection_seed
from cartpole_lab.study.trainers import TrainerEntry

OWNED = {
    "episodes": "the study's [training] episodes",
    "max_env_steps": "the study's [training] max_env_steps",
    "eval_every": "the study's [evaluation] every",
    "eval_episodes": "the study's [evaluation] episodes",
    "eval_seed": "the study's [evaluation] seed",
    "eval_every_steps": "the study's [evaluation] every_steps",
    "final_eval": "the runner (it evaluates every trained policy)",
    "on_divergence": "the runner (a diverged seed is a failed run)",
}
"""Config fields a study sets itself, with where."""

TEACHER_KEYS = ("teacher", "teacher_options")
PRESET_KEY = "preset"
NOT_CONFIG = (*TEACHER_KEYS, PRESET_KEY)
"""A ``ddqn`` method's keys that are not ``DDQNConfig`` fields."""

# --- validation -----------------------------------------------------------------------------------


def _errors(title: str, errors: list[dict[str, Any]]) -> ValidationError:
    return ValidationError.from_exception_data(title, errors)


def _validate_config(cls: type, options: Mapping[str, Any], prefix: tuple = ()) -> None:
    """Validate ``options`` as ``cls`` fields with pydantic (types, then the config's own checks).

    At the top level the study's own keys (:data:`OWNED`) are refused; a teacher's options
    (``prefix``) may set its own budget (``episodes``) but not its evaluation.
    """
    names = {f.name for f in dataclasses.fields(cls)}
    owned = (
        OWNED if not prefix else {k: v for k, v in OWNED.items() if k not in ("episodes", "max_env_steps")}
    )
    problems: list[dict[str, Any]] = []
    for key, value in options.items():
        if key in owned:
            where = owned[key] if not prefix else "the runner (a teacher is not evaluated)"
            problems.append(
                {"type": "value_error", "loc": (*prefix, key), "input": value,
                 "ctx": {"error": ValueError(f"set by {where}, not by the method")}}
            )  # fmt: skip
        elif key not in names:
            problems.append({"type": "extra_forbidden", "loc": (*prefix, key), "input": value})
    if problems:
        raise _errors(cls.__name__, problems)
    try:
        TypeAdapter(cls).validate_python(dict(options))
    except ValidationError as exc:
        if not prefix:
            raise
        moved = [
            {"type": e["type"], "loc": (*prefix, *e["loc"]), "input": e.get("input"), "ctx": e.get("ctx", {})}
            for e in exc.errors(include_url=False)
        ]
        raise _errors(cls.__name__, moved) from None


def validate_hill_climbing(options: Mapping[str, Any]) -> None:
    """Check a ``hill-climbing`` method's keys (``HillClimbingConfig`` fields)."""
    _validate_config(HillClimbingConfig, options)


def _invalid(key: str, message: str, value: Any) -> ValidationError:
    """A problem of the method's key ``key``, located on it (as pydantic locates its own)."""
    error = {"type": "value_error", "loc": (key,), "input": value, "ctx": {"error": ValueError(message)}}
    return _errors("ddqn", [error])


def resolve_ddqn(options: Mapping[str, Any]) -> dict[str, Any]:
    """A ``ddqn`` method's options with its ``preset`` filled in: the preset's ``DDQNConfig`` values
    (but the study's own keys, :data:`OWNED`), then the method's keys over them. Without a preset,
    the options unchanged; an unknown preset raises ``ValueError`` (located on ``preset``)."""
    name = options.get(PRESET_KEY)
    if name is None:
        return dict(options)
    if not isinstance(name, str):
        raise _invalid(PRESET_KEY, f"expected a preset name, got {name!r}", name)
    try:
        values = preset_config(name)
    except ValueError as exc:
        raise _invalid(PRESET_KEY, str(exc), name) from None
    own = {k: v for k, v in options.items() if k != PRESET_KEY}
    return {PRESET_KEY: name, **{k: v for k, v in values.items() if k not in OWNED}, **own}


def validate_ddqn(options: Mapping[str, Any]) -> None:
    """Check a ``ddqn`` method's keys (``preset``, ``DDQNConfig`` fields, ``teacher``, its options)."""
    options = resolve_ddqn(options)
    config = {k: v for k, v in options.items() if k not in NOT_CONFIG}
    _validate_config(DDQNConfig, config)
    cfg = DDQNConfig.from_dict(config)
    teacher = options.get("teacher")
    teacher_options = options.get("teacher_options", {})
    needs = cfg.prefill_episodes > 0 or cfg.guided_steps > 0
    if teacher is None:
        if needs:
            raise _invalid("teacher", "expected a teacher policy for prefill_episodes / guided_steps", None)
        if "teacher_options" in options:
            raise _invalid("teacher_options", "given without a teacher", teacher_options)
        return
    if not isinstance(teacher, str):
        raise _invalid("teacher", f"expected a policy name, got {teacher!r}", teacher)
    if not needs:
        raise _invalid("teacher", f"{teacher!r} is unused: set prefill_episodes or guided_steps", teacher)
    if not isinstance(teacher_options, dict):
        raise _invalid("teacher_options", f"expected a table, got {teacher_options!r}", teacher_options)
    if teacher == HC_TEACHER:
        _validate_config(HillClimbingConfig, teacher_options, prefix=("teacher_options",))
    elif teacher not in known_policies():
        if not Path(teacher).exists():
            known = f"{HC_TEACHER}, {', '.join(known_policies())}"
            raise _invalid("teacher", f"unknown policy {teacher!r} (known: {known})", teacher)


# --- training ---------------------------------------------------------------------------------------


class _Forward:
    """``callback(seed, record)`` of the agents, writing into each seed's run context."""

    def __init__(self, ctxs: list[RunContext]) -> None:
        self.by_seed = {ctx.seed: ctx for ctx in ctxs}

    def __call__(self, seed: int, record: Any) -> None:
        ctx = self.by_seed[seed]
        if record.kind == "episode":
            ctx.log_episode(
                record.episode,
                record.env_steps,
                record.episode_return,
                record.length,
                record.terminated,
                record.truncated,
                epsilon=record.epsilon,
                loss=record.mean_loss,
                teacher_steps=record.teacher_steps,
                wall_seconds=record.wall_seconds,
            )
        else:
            ctx.record_evaluation(
                record.episode,
                record.env_steps,
                record.mean_return,
                episodes=record.episodes,
                seed=record.seed,
                std_return=record.std_return,
                min_return=record.min_return,
                max_return=record.max_return,
                mean_length=record.mean_length,
                teacher_steps=record.teacher_steps,
                wall_seconds=record.wall_seconds,
                eval_env_steps=record.eval_env_steps,
            )


def _protocol(ctx: RunContext, by_steps: bool = False) -> dict[str, Any]:
    """The agent's evaluation options from the study's protocol (``by_steps``: it has
    ``eval_every_steps``, which then replaces the evaluations every ``every`` episodes)."""
    ev = ctx.config["evaluation"]
    steps = ev.get("every_steps", 0) if by_steps else 0
    return {
        **({"eval_every_steps": steps} if by_steps else {}),
        "eval_every": 0 if steps else ev["every"],
        "eval_episodes": ev["episodes"],
        "eval_seed": selection_seed(ev),
        "final_eval": False,
    }


def _training_env(ctx: RunContext, gamma: float | None = None) -> tuple[str, dict[str, Any]]:
    """Env id and ``gymnasium.make`` keyword arguments of the training env, with the variant's shaping.

    The shaping's discount is the learner's ``gamma``; the agents' greedy evaluations on this env
    still report the original reward (``evaluate`` reads ``info["original_reward"]``).
    """
    return ctx.env["id"], ctx.shaped_env_kwargs(gamma)


def _finish(ctx: RunContext, result: Any, extra: dict[str, Any] | None = None) -> TrainedAgent:
    if result.failed:
        raise TrainingDiverged(result.failed)
    if ctx.nonfinite:
        raise TrainingDiverged(ctx.nonfinite)
    save_model(result, ctx.model_dir, extra={"run_id": ctx.run_id, **(extra or {})})
    info = {k: v for k, v in result.summary().items() if k not in ("wall_seconds", "failed")}
    best = result.best_evaluation
    if best is not None:
        info["best_checkpoint"] = {"train_episode": best.episode, "env_steps": best.env_steps,
                                   "mean_return": best.mean_return}  # fmt: skip
    return TrainedAgent(
        result.policy,
        info={"method": result.method, "teacher": result.teacher, **info, **(extra or {})},
        best_policy=result.best_policy,
    )


def train_hill_climbing_run(ctx: RunContext) -> TrainedAgent:
    """One ``hill-climbing`` run."""
    if ctx.max_env_steps is not None:
        raise ConfigError("hill-climbing: max_env_steps is not supported (budget in episodes only)")
    cfg = HillClimbingConfig.from_dict({**ctx.options, "episodes": ctx.episodes, **_protocol(ctx)})
    env_id, env_kwargs = ctx.env["id"], ctx.env_kwargs()  # registered with shaping=False
    ctx.raise_on_nonfinite = False
    result = train_hill_climbing(
        cfg, seed=ctx.seed, env_id=env_id, env_kwargs=env_kwargs, callback=_Forward([ctx])
    )
    return _finish(ctx, result)


def train_ddqn_run(ctx: RunContext) -> TrainedAgent:
    """One ``ddqn`` run (an ensemble of one)."""
    (out,) = train_ddqn_ensemble_runs([ctx])
    if isinstance(out, BaseException):
        raise out
    return out


def train_ddqn_ensemble_runs(ctxs: list[RunContext]) -> list[TrainedAgent | BaseException]:
    """Several seeds of one ``ddqn`` method and variant, trained together."""
    from cartpole_lab.agents.ddqn import train_ddqn_ensemble  # lazy: torch loads only when DDQN trains

    first = ctxs[0]
    for ctx in ctxs[1:]:
        if (
            ctx.options != first.options
            or ctx.env != first.env
            or ctx.shaping != first.shaping
            or ctx.config["training"] != first.config["training"]
        ):
            raise ValueError("an ensemble must share its method, variant and budget")
    resolved = resolve_ddqn(first.options)  # already resolved when expanded; a no-op then
    options = {k: v for k, v in resolved.items() if k not in NOT_CONFIG}
    cfg = DDQNConfig.from_dict(
        {**options, "episodes": first.episodes, "max_env_steps": first.max_env_steps,
         "on_divergence": "record", **_protocol(first, by_steps=True)}
    )  # fmt: skip
    env_id, env_kwargs = _training_env(first, gamma=cfg.gamma)
    plain_kwargs = first.env_kwargs()  # the hill-climbing teacher learns on the original reward
    teacher_name = first.options.get("teacher")
    teacher_options = dict(first.options.get("teacher_options", {}))
    teachers: list[Any] | None = None
    charges = [0] * len(ctxs)
    extras: list[dict[str, Any]] = [{} for _ in ctxs]
    if teacher_name is not None:
        teachers = []
        for i, ctx in enumerate(ctxs):  # each seed's own teacher (a trained one from its own seed)
            teacher = make_teacher(
                teacher_name,
                seed=ctx.seed,
                env_id=env_id,
                env_kwargs=plain_kwargs,
                options=teacher_options,
                params=ctx.design_params(),
            )
            teachers.append(teacher.policy)
            charges[i] = teacher.env_steps
            if teacher.training is not None:
                extras[i] = {"teacher_training": teacher.training}
    for ctx in ctxs:
        ctx.raise_on_nonfinite = False
    results = train_ddqn_ensemble(
        cfg,
        seeds=[ctx.seed for ctx in ctxs],
        env_id=env_id,
        env_kwargs=env_kwargs,
        teacher=teachers,
        teacher_name=teacher_name,
        callback=_Forward(ctxs),
        charge_steps=charges,
    )
    out: list[TrainedAgent | BaseException] = []
    for ctx, result, extra in zip(ctxs, results, extras, strict=True):
        try:
            out.append(_finish(ctx, result, extra))
        except Exception as exc:  # recorded as this seed's error (its error.json, with the traceback)
            out.append(exc)
    return out


# --- the entries -------------------------------------------------------------------------------------

# Hill climbing scores its candidates on the original return, so a shaping would change nothing:
# shaping=False makes a study asking for it fail preflight. DDQN trains on the shaped reward.
HILL_CLIMBING = TrainerEntry(
    "hill-climbing", train_hill_climbing_run, validate=validate_hill_climbing, shaping=False
)
"""The ``hill-climbing`` trainer."""

DDQN = TrainerEntry(
    "ddqn",
    train_ddqn_run,
    validate=validate_ddqn,
    train_ensemble=train_ddqn_ensemble_runs,
    shaping=True,
    resolve=resolve_ddqn,
)
"""The ``ddqn`` trainer (seeds of one method and variant trained together)."""
