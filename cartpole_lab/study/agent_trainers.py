"""The learning agents of :mod:`cartpole_lab.agents` as study methods: ``hill-climbing`` and ``ddqn``.

:data:`HILL_CLIMBING` and :data:`DDQN` are the entries that
:data:`cartpole_lab.study.trainers.BUILTIN_TRAINERS` names. A method's keys are the fields of
``HillClimbingConfig`` / ``DDQNConfig`` except those the study owns:

- ``episodes``, ``max_env_steps``: the study's ``[training]`` (or the method's ``training``);
- ``evaluation`` ``every``, ``every_steps``, ``episodes``, ``seed`` (flat: ``eval_every``, ...): the
  study's ``[evaluation]``; a ``ddqn`` method's own ``evaluation = { stop_threshold = ... }`` is its
  ``DDQNConfig.evaluation.stop_threshold``;
- ``evaluation.final`` (``final_eval``): the runner evaluates every trained policy itself (``final.csv``);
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

import warnings
from collections.abc import Mapping
from typing import Any

from pydantic import TypeAdapter, ValidationError
from pydantic_core import ErrorDetails, InitErrorDetails, PydanticCustomError

from cartpole_lab.agents import DDQNConfig, HillClimbingConfig, save_model
from cartpole_lab.agents.build import (
    TRAINERS,
    AgentRun,
    RunSpecError,
    build_run,
    merge_preset,
    teacher_metadata,
)
from cartpole_lab.agents.flat_names import FAMILIES, flat_name, flatten_names, nest_names, warn_flat_names
from cartpole_lab.agents.presets import DeprecatedPresetWarning, saved_name
from cartpole_lab.agents.teachers import HC_TEACHER
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.study.context import RunContext, TrainedAgent, selection_seed
from cartpole_lab.study.trainers import TrainerEntry

OWNED = {  # by flat name: a family's key (evaluation = { every = ... }) is checked by its flat name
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


def _errors(title: str, errors: list[InitErrorDetails]) -> ValidationError:
    return ValidationError.from_exception_data(title, errors)


def _validate_config(
    cls: type[HillClimbingConfig] | type[DDQNConfig],
    options: Mapping[str, Any],
    prefix: tuple[str, ...] = (),
    spelled: Mapping[str, Any] | None = None,
) -> None:
    """Validate ``options`` as ``cls`` fields with pydantic (types, then the config's own checks).

    At the top level the study's own keys (:data:`OWNED`) are refused; a teacher's options
    (``prefix``) may set its own budget (``episodes``) but not its evaluation. ``spelled``: the
    keys as the study wrote them (default ``options``; a preset resolved into ``options`` is
    not), which the problems are located on.
    """
    spelled = options if spelled is None else spelled
    names = cls.accepted_names()
    owned = (
        OWNED if not prefix else {k: v for k, v in OWNED.items() if k not in ("episodes", "max_env_steps")}
    )
    problems: list[InitErrorDetails] = []
    for loc, value in _keys(spelled):
        key = flat_name(*loc) if len(loc) == 2 else loc[0]
        if key in owned:
            where = owned[key] if not prefix else "the runner (a teacher is not evaluated)"
            problems.append(
                {
                    "type": "value_error",
                    "loc": (*prefix, *loc),
                    "input": value,
                    "ctx": {"error": ValueError(f"set by {where}, not by the method")},
                }
            )
        elif len(loc) == 1 and key not in names:
            problems.append({"type": "extra_forbidden", "loc": (*prefix, *loc), "input": value})
    if problems:
        raise _errors(cls.__name__, problems)
    try:
        TypeAdapter(cls).validate_python(nest_names(options))  # flat names: warned of by the caller
    except ValidationError as exc:
        located = [(*prefix, *_as_given(e["loc"], spelled)) for e in exc.errors(include_url=False)]
        if located == [e["loc"] for e in exc.errors(include_url=False)]:
            raise
        moved: list[InitErrorDetails] = [
            {"type": _error_type(e), "loc": loc, "input": e.get("input"), "ctx": e.get("ctx", {})}
            for e, loc in zip(exc.errors(include_url=False), located, strict=True)
        ]
        raise _errors(cls.__name__, moved) from None


def _error_type(error: ErrorDetails) -> str | PydanticCustomError:
    """An error's type to raise it again: a config's own check (a ``value_error`` without an
    exception) as the custom error it is, with its message."""
    ctx = error.get("ctx", {})
    if error["type"] == "value_error" and "error" not in ctx:
        return PydanticCustomError("value_error", error["msg"].replace("{", "{{").replace("}", "}}"), ctx)
    return error["type"]


def _keys(options: Mapping[str, Any]) -> list[tuple[tuple[str, ...], Any]]:
    """Each key of ``options`` as a location: a family's table (``target = { update = ... }``)
    by its keys (``("target", "update")``), any other key by itself."""
    out: list[tuple[tuple[str, ...], Any]] = []
    for key, value in options.items():
        if key in FAMILIES and isinstance(value, Mapping):
            out.extend(((key, str(sub)), item) for sub, item in value.items())
        else:
            out.append(((key,), value))
    return out


def _as_given(loc: tuple[int | str, ...], options: Mapping[str, Any]) -> tuple[int | str, ...]:
    """A pydantic error's location as the study wrote it: a family's key by its flat name where
    the flat name was given (``eval_episodes``), else its nested path (``evaluation.episodes``)."""
    if len(loc) >= 2 and isinstance(loc[0], str) and isinstance(loc[1], str):
        flat = flat_name(loc[0], loc[1])
        if flat is not None and flat in options:
            return (flat, *loc[2:])
    return loc


def validate_hill_climbing(options: Mapping[str, Any]) -> None:
    """Check a ``hill-climbing`` method's keys (``HillClimbingConfig`` fields)."""
    _validate_config(HillClimbingConfig, options)


def resolve_ddqn(options: Mapping[str, Any], *, warn: bool = True) -> dict[str, Any]:
    """A ``ddqn`` method's options with its ``preset`` filled in: the preset's ``DDQNConfig`` values
    (but the study's own keys, :data:`OWNED`), then the method's keys over them. Without a preset,
    the options unchanged. The result is in the flat saved form (a family's table, ``target = {
    update = ... }``, as its flat names, ``target_update``), the form a run's id is hashed on, so a
    study written either way has the same run ids; a renamed preset is recorded by its old name
    (:func:`cartpole_lab.agents.presets.saved_name`), so its runs keep their ids. An unknown preset
    raises ``ValueError`` (located on ``preset``). ``warn=False``: no deprecation warning for an old
    preset name (options already resolved, which record it)."""
    name = options.get(PRESET_KEY)
    if name is None:
        return flatten_names(options)
    own = {k: v for k, v in options.items() if k != PRESET_KEY}
    try:
        with warnings.catch_warnings():
            if not warn:
                warnings.simplefilter("ignore", DeprecatedPresetWarning)
            values = merge_preset(name, own, leave_out=tuple(OWNED))
        return {PRESET_KEY: saved_name(name) if isinstance(name, str) else name, **values}
    except RunSpecError as exc:
        raise exc.validation_error() from None


def validate_ddqn(options: Mapping[str, Any]) -> None:
    """Check a ``ddqn`` method's keys (``preset``, ``DDQNConfig`` fields, ``teacher``, its options);
    a flat name of a family (``target_update``) gives a deprecation warning naming its new key."""
    given = {k: v for k, v in options.items() if k not in NOT_CONFIG}
    warn_flat_names(given)
    nest_names(given)  # a key given both ways (eval_every and evaluation.every) is refused
    options = resolve_ddqn(options)
    config = {k: v for k, v in options.items() if k not in NOT_CONFIG}
    _validate_config(DDQNConfig, config, spelled=given)
    teacher_options = options.get("teacher_options")
    try:
        build_run("ddqn", options=config, teacher=options.get("teacher"), teacher_options=teacher_options)
    except RunSpecError as exc:
        raise exc.validation_error() from None
    if options.get("teacher") == HC_TEACHER:
        _validate_config(HillClimbingConfig, teacher_options or {}, prefix=("teacher_options",))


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
                **record.safety_columns(),  # only behind a safety wrapper
            )
        else:
            ctx.record_evaluation(record.episode, record.env_steps, **record.statistics())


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


def _finish(ctx: RunContext, result: Any, extra: dict[str, Any] | None = None) -> TrainedAgent:
    if result.failed:
        raise TrainingDiverged(result.failed)
    if ctx.nonfinite:
        raise TrainingDiverged(ctx.nonfinite)
    save_model(result, ctx.model_dir, extra={"run_id": ctx.run_id, **(extra or {})})
    info = {k: v for k, v in result.summary().items() if k not in ("wall_seconds", "failed")}
    best = result.best_evaluation
    if best is not None:
        info["best_checkpoint"] = {
            "train_episode": best.episode,
            "env_steps": best.env_steps,
            "mean_return": best.mean_return,
        }
    return TrainedAgent(
        result.policy,
        info={"method": result.method, "teacher": result.teacher, **info, **(extra or {})},
        best_policy=result.best_policy,
    )


def train_hill_climbing_run(ctx: RunContext) -> TrainedAgent:
    """One ``hill-climbing`` run."""
    if ctx.max_env_steps is not None:
        raise ConfigError("hill-climbing: max_env_steps is not supported (budget in episodes only)")
    agent_run = hill_climbing_run(ctx)
    ctx.raise_on_nonfinite = False
    (result,) = agent_run.train([ctx.seed], callback=_Forward([ctx]))
    return _finish(ctx, result)


def ddqn_run(ctx: RunContext) -> AgentRun:
    """The run of a ``ddqn`` method's context: its keys (preset resolved), the study's budget and
    protocol over them, the variant's env, effects and shaping (on the learner's ``gamma``)."""
    options = resolve_ddqn(ctx.options, warn=False)  # already resolved when expanded; a no-op then
    return build_run(
        "ddqn",
        options={k: v for k, v in options.items() if k not in NOT_CONFIG},
        overrides={
            "episodes": ctx.episodes,
            "max_env_steps": ctx.max_env_steps,
            "on_divergence": "record",
            **nest_names(_protocol(ctx, by_steps=True)),  # DDQN's evaluation = {...}
        },
        teacher=options.get("teacher"),
        teacher_options=options.get("teacher_options"),
        env_id=ctx.env["id"],
        effects=ctx.env_kwargs(),  # the teacher's env too (hill climbing learns on the original reward)
        shaping=ctx.shaping,
    )


def hill_climbing_run(ctx: RunContext) -> AgentRun:
    """The run of a ``hill-climbing`` method's context (the study's budget and protocol over its keys)."""
    return build_run(
        "hill-climbing",
        options=ctx.options,
        overrides={"episodes": ctx.episodes, **_protocol(ctx)},
        env_id=ctx.env["id"],
        effects=ctx.env_kwargs(),  # registered with shaping=False
    )


def train_ddqn_run(ctx: RunContext) -> TrainedAgent:
    """One ``ddqn`` run (an ensemble of one)."""
    (out,) = train_ddqn_ensemble_runs([ctx])
    if isinstance(out, BaseException):
        raise out
    return out


def train_ddqn_ensemble_runs(ctxs: list[RunContext]) -> list[TrainedAgent | BaseException]:
    """Several seeds of one ``ddqn`` method and variant, trained together."""
    first = ctxs[0]
    for ctx in ctxs[1:]:
        if (
            ctx.options != first.options
            or ctx.env != first.env
            or ctx.shaping != first.shaping
            or ctx.config["training"] != first.config["training"]
        ):
            raise ValueError("an ensemble must share its method, variant and budget")
    agent_run = ddqn_run(first)
    # each seed's own teacher (a trained one from its own seed), designed on the variant's model
    teachers = [agent_run.make_teacher(ctx.seed, params=ctx.design_params()) for ctx in ctxs]
    for ctx in ctxs:
        ctx.raise_on_nonfinite = False
    results = agent_run.train([ctx.seed for ctx in ctxs], teachers=teachers, callback=_Forward(ctxs))
    out: list[TrainedAgent | BaseException] = []
    for ctx, result, teacher in zip(ctxs, results, teachers, strict=True):
        try:
            out.append(_finish(ctx, result, teacher_metadata(teacher)))
        except Exception as exc:  # recorded as this seed's error (its error.json, with the traceback)
            out.append(exc)
    return out


# --- the entries -------------------------------------------------------------------------------------

# Which trainer takes a shaping is the builder's rule (TRAINERS): shaping=False makes a study asking
# hill climbing for one fail preflight. DDQN trains on the shaped reward.
HILL_CLIMBING = TrainerEntry(
    "hill-climbing",
    train_hill_climbing_run,
    validate=validate_hill_climbing,
    shaping=TRAINERS["hill-climbing"].takes("shaping"),
)
"""The ``hill-climbing`` trainer."""

DDQN = TrainerEntry(
    "ddqn",
    train_ddqn_run,
    validate=validate_ddqn,
    train_ensemble=train_ddqn_ensemble_runs,
    shaping=TRAINERS["ddqn"].takes("shaping"),
    resolve=resolve_ddqn,
)
"""The ``ddqn`` trainer (seeds of one method and variant trained together)."""
