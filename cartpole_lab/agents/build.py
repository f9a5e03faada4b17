"""One run builder: what ``cartpole-lab train`` and a study's agent methods both train.

:func:`build_run` turns a trainer name (``hill-climbing`` or ``ddqn``), an optional preset, the
config keys, a teacher and its options, and the environment (id, effect and ``params`` keywords,
shaping) into an :class:`AgentRun`: the validated config and the keyword arguments of the
training and the teacher's environments. :meth:`AgentRun.make_teacher` makes one seed's teacher
and :meth:`AgentRun.train` trains seeds, charging each trained teacher's environment steps.

The rules of a run, each stated here once:

- which trainers there are, and which of them take a preset, a teacher, a shaping
  (:data:`TRAINERS`; the CLI's hybrids ``ddqn-hc`` / ``ddqn-lqr`` are :data:`HYBRIDS`);
- a preset is the base and the given keys override it (:func:`merge_preset`);
- which teachers exist: ``hill-climbing`` (trained first, from the learner's seed), a named
  policy, or a saved model (:func:`check_teacher`);
- a config that uses a teacher (prefill, guided starts) needs one, a teacher must be used, and
  teacher options need a teacher; when a teacher is given and neither the keys nor the preset set
  ``prefill_episodes``, ``prefill_default`` applies (the CLI's ``--prefill TEACHER``:
  :data:`DEFAULT_PREFILL_EPISODES`; a study sets its prefill itself);
- a trained teacher's environment steps are charged to its learner (:meth:`AgentRun.train`).

Problems are :class:`RunSpecError` (a ``ValueError``) located on the key at fault; a
:class:`Spelling` says how the surface names keys (a study: ``teacher``; the CLI: ``--prefill``).

Example::

    from cartpole_lab.agents.build import build_run
    run = build_run("ddqn", preset="dqfd", options={"episodes": 50}, teacher="lqr")
    teacher = run.make_teacher(seed=0)
    (result,) = run.train([0], teachers=[teacher])
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
from pydantic import ValidationError
from pydantic_core import InitErrorDetails

from cartpole_lab.agents import presets
from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
from cartpole_lab.agents.flat_names import FAMILIES, flat_name
from cartpole_lab.agents.hill_climbing import train_hill_climbing
from cartpole_lab.agents.results import Callback, TrainingResult
from cartpole_lab.agents.teachers import HC_TEACHER, Teacher, make_teacher
from cartpole_lab.envs.registration import DEFAULT_ENV_ID, resolve_env_id
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.policies import known_policies
from cartpole_lab.shaping.registry import NO_SHAPING, parse_shaping, shaping_env_kwargs
from cartpole_lab.validation import validation_messages

DEFAULT_PREFILL_EPISODES = 50
"""Episodes the CLI's ``--prefill TEACHER`` prefills when no flag and no preset says (the report's)."""

TRAIN_STEPS = 50_000
"""The step budget of :func:`cli_protocol` (environment steps, the teacher's counted)."""

SELECTION_SEED = 1_000_000
"""First episode seed of the selection evaluations of :func:`cli_protocol` (episode ``i``: ``+ i``)."""


def cli_protocol(max_return: float | None) -> dict[str, Any]:
    """How ``cartpole-lab train`` trains DDQN when no ``--episodes`` is given (flat saved form).

    A step budget of :data:`TRAIN_STEPS` environment steps, with a greedy evaluation every 1,000
    steps over 20 *selection* episodes (seeds from :data:`SELECTION_SEED`; never the episodes a
    model is tested on, ``cartpole-lab eval``'s default seeds 0-99 included), that stops at the
    first evaluation scoring ``max_return`` (the environment's maximum, 500 on CartPole-v1) on all
    of them, so the last checkpoint is one the selection episodes passed; the best checkpoint is
    kept beside it (the same one when training stopped so). No stop on the seed report's "solved"
    (195 over 100 training episodes), which stopped the old 300-episode default at a policy that
    scored 181 on unseen episodes. ``max_return`` ``None`` (an environment without a time limit):
    the whole budget. It is the base under the preset and the flags (``build_run(..., base=...)``),
    each flag overriding its part. ``docs/agents.md`` ("What `train ddqn` saves") has the measurement.
    """
    return {
        "episodes": TRAIN_STEPS,  # every episode is at least one step: the step budget ends first
        "max_env_steps": TRAIN_STEPS,
        "stop_on_solved": False,
        "eval_every": 0,
        "eval_every_steps": 1_000,
        "eval_episodes": 20,
        "eval_seed": SELECTION_SEED,
        "final_eval": True,
        "eval_stop_threshold": max_return,
    }


HYBRIDS: dict[str, str] = {"ddqn-hc": HC_TEACHER, "ddqn-lqr": "lqr"}
"""The CLI's hybrid methods: DDQN prefilled by this teacher (``ddqn --prefill TEACHER``)."""

Config = HillClimbingConfig | DDQNConfig


@dataclass(frozen=True)
class TrainerRules:
    """What a trainer takes.

    Attributes
    ----------
    name : str
        The trainer (``trainer = "ddqn"`` in a study, the CLI's method).
    config_class : type
        Its hyper-parameters.
    refuses : dict
        The keys it does not take (``preset``, ``teacher``, ``shaping``), with why.
    """

    name: str
    config_class: type[HillClimbingConfig] | type[DDQNConfig]
    refuses: Mapping[str, str] = field(default_factory=dict)

    def takes(self, key: str) -> bool:
        """Whether the trainer takes ``key`` (``"preset"``, ``"teacher"``, ``"shaping"``)."""
        return key not in self.refuses

    def config_keys(self) -> set[str]:
        """The keys its config takes (``accepted_names()``: its fields, and DDQN's flat names)."""
        return self.config_class.accepted_names()


TRAINERS: dict[str, TrainerRules] = {
    "hill-climbing": TrainerRules(
        "hill-climbing",
        HillClimbingConfig,
        refuses={
            "preset": "the presets are DDQN's (hill-climbing has none)",
            "teacher": "hill-climbing has no replay memory to prefill",
            "shaping": "hill climbing scores its candidates on the original return, a shaping would change "
            "nothing (use ddqn)",
        },
    ),
    "ddqn": TrainerRules("ddqn", DDQNConfig),
}
"""The trainers a run can have, by name."""


@dataclass(frozen=True)
class Spelling:
    """How a surface names the keys of a run in its messages.

    Attributes
    ----------
    names : dict
        Keys with a name of their own (the CLI: ``teacher`` is ``--prefill``).
    flags : bool
        Other keys as command-line flags (``guided_steps``: ``--guided-steps``), else as they are.
    """

    names: Mapping[str, str] = field(default_factory=dict)
    flags: bool = False

    def key(self, name: str) -> str:
        """How ``name`` is written."""
        if name in self.names:
            return self.names[name]
        return "--" + name.replace("_", "-") if self.flags else name

    def setting(self, name: str, value: str) -> str:
        """How setting ``name`` to ``value`` is written (``--prefill lqr``, ``teacher = "lqr"``)."""
        return f"{self.key(name)} {value}" if self.flags else f"{name} = {json.dumps(value)}"


STUDY_KEYS = Spelling()
"""A study method's keys (``teacher``, ``prefill_episodes``, ...)."""

CLI_FLAGS = Spelling(
    {"teacher": "--prefill", "teacher_options": "--teacher-option", "shaping_options": "--shaping-option"},
    flags=True,
)
"""The flags of ``cartpole-lab train``."""


class RunSpecError(ConfigError):
    """A run that cannot be built, located on the key at fault.

    ``str()`` is ``"location: message"`` (the location as the surface's :class:`Spelling` writes it).

    Attributes
    ----------
    key : str
        The key at fault, as a study names it (``"teacher"``, ``"preset"``, a config field).
    message : str
        What is wrong.
    value : object
        The value given for ``key`` (``None`` when it is missing).
    """

    def __init__(self, key: str, message: str, value: Any = None, text: str | None = None) -> None:
        self.key, self.message, self.value = key, message, value
        super().__init__(text or f"{key}: {message}")

    def validation_error(self) -> ValidationError:
        """The same problem as a ``pydantic.ValidationError`` located on :attr:`key`."""
        error: InitErrorDetails = {
            "type": "value_error",
            "loc": (self.key,),
            "input": self.value,
            "ctx": {"error": ValueError(self.message)},
        }
        return ValidationError.from_exception_data("run", [error])


def _refuse(
    key: str, message: str, value: Any, spelling: Spelling, location: str | None = None
) -> RunSpecError:
    """The problem ``message`` of ``key``, located as ``spelling`` writes it (or at ``location``)."""
    return RunSpecError(key, message, value, f"{location or spelling.key(key)}: {message}")


def trainer_rules(trainer: str) -> TrainerRules:
    """The rules of ``trainer``; an unknown name raises ``ValueError`` listing the known ones."""
    if trainer not in TRAINERS:
        raise ConfigError(f"unknown trainer {trainer!r} (known: {', '.join(TRAINERS)})")
    return TRAINERS[trainer]


def merge_preset(
    preset: Any, options: Mapping[str, Any], *, leave_out: Sequence[str] = (), spelling: Spelling = STUDY_KEYS
) -> dict[str, Any]:
    """The config keys of a run: :func:`cartpole_lab.agents.presets.merge_preset` (the values of
    ``preset`` but ``leave_out``, then ``options`` over them); a bad preset is a
    :class:`RunSpecError` on ``preset``."""
    try:
        return presets.merge_preset(preset, options, leave_out)
    except ValueError as exc:
        raise _refuse("preset", str(exc), preset, spelling) from None


def check_teacher(name: Any, spelling: Spelling = STUDY_KEYS) -> str:
    """``name`` if it is a teacher: ``hill-climbing``, a named policy or a saved model's folder."""
    if not isinstance(name, str):
        raise _refuse("teacher", f"expected a policy name, got {name!r}", name, spelling)
    if name != HC_TEACHER and name not in known_policies() and not Path(name).exists():
        known = f"{HC_TEACHER}, {', '.join(known_policies())}"
        raise _refuse("teacher", f"unknown policy {name!r} (known: {known})", name, spelling)
    return name


def _config(rules: TrainerRules, values: Mapping[str, Any], spelling: Spelling) -> Config:
    """``rules.config_class`` of ``values``; a key it has not, or a bad value, is a :class:`RunSpecError`."""
    wrong = sorted(k for k in values if k not in rules.config_keys())
    if wrong:
        location = ", ".join(spelling.key(k) for k in wrong)
        raise _refuse(wrong[0], f"not an option of {rules.name}", values[wrong[0]], spelling, location)
    try:
        converted: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return rules.config_class.from_dict(converted)  # the flat saved form, without a warning
    except ValidationError as exc:
        problems = []
        for line in validation_messages(exc):
            name, _, message = line.partition(": ")
            parts = name.split("[")[0].split(".")
            flat = flat_name(*parts[:2]) if len(parts) > 1 else None
            if flat is not None and flat in values:  # a family's key given by its flat name
                problems.append((flat, message))
            else:
                problems.append((".".join(parts[:2]) if parts[0] in FAMILIES else parts[0], message))
        key, first = problems[0]
        text = "; ".join(f"{spelling.key(name)}: {message}" for name, message in problems)
        raise RunSpecError(key, first, values.get(key), text) from None


def _teacher_rules(
    rules: TrainerRules,
    values: dict[str, Any],
    teacher: str | None,
    teacher_options: Any,
    prefill_default: int | None,
    spelling: Spelling,
) -> None:
    """Check the teacher against the config keys ``values`` (filling in ``prefill_default``)."""
    if not rules.takes("teacher"):
        return  # a teacher given to it is refused first, by build_run
    if teacher is None:
        if teacher_options is not None:
            hint = spelling.setting("teacher", "TEACHER")
            raise _refuse("teacher_options", f"given without a teacher ({hint})", teacher_options, spelling)
        return
    check_teacher(teacher, spelling)
    if teacher_options is not None and not isinstance(teacher_options, Mapping):
        raise _refuse(
            "teacher_options", f"expected a table, got {teacher_options!r}", teacher_options, spelling
        )
    if prefill_default is not None and "prefill_episodes" not in values:
        values["prefill_episodes"] = prefill_default


def _teacher_needed(
    values: Mapping[str, Any], given: Mapping[str, Any], preset: str | None, spelling: Spelling
) -> RunSpecError:
    """The problem of a config that uses a teacher without one.

    On the missing ``teacher``, naming the keys that ask for it; the text (the CLI's) is located
    on the flag that asked: an explicit ``--prefill-episodes`` / ``--guided-steps``, else the preset.
    """
    asking = [key for key in ("prefill_episodes", "guided_steps") if values.get(key)] or ["guided_steps"]
    example = f"{spelling.setting('teacher', 'TEACHER')}, e.g. {spelling.setting('teacher', 'lqr')}"
    explicit = [key for key in asking if given.get(key)]
    if explicit or preset is None:
        location = spelling.key((explicit or asking)[0])
    else:
        location = spelling.setting("preset", preset)
    message = f"expected a teacher policy for {' / '.join(asking)} ({example})"
    return RunSpecError("teacher", message, None, f"{location}: needs a teacher ({example})")


def _shaping(
    rules: TrainerRules,
    shaping: str | Mapping[str, Any] | None,
    shaping_options: Mapping[str, Any],
    env_id: str,
    gamma: float | None,
    spelling: Spelling,
) -> dict[str, Any]:
    """``shaping=`` / ``shaping_options=`` of the training env (``{}``: none)."""
    if (shaping is None or shaping == NO_SHAPING) and shaping_options:
        message = f"given without {spelling.key('shaping')}"
        raise _refuse("shaping_options", message, dict(shaping_options), spelling)
    name, options = parse_shaping(shaping, shaping_options)
    if name == NO_SHAPING:
        return {}
    if not rules.takes("shaping"):
        raise _refuse("shaping", rules.refuses["shaping"], name, spelling)
    kwargs = shaping_env_kwargs(name, options, gamma=gamma)
    if not env_id.startswith("cartpole_lab/"):
        try:
            gym.make(env_id, **kwargs).close()
        except TypeError:
            message = (
                f"env {env_id!r} takes no shaping; use a cartpole_lab environment "
                "(cartpole_lab/Balance-v0 is CartPole-v1 on the shared model)"
            )
            raise _refuse("shaping", message, name, spelling) from None
    return kwargs


@dataclass(frozen=True)
class AgentRun:
    """A run as built: ready to make its teachers and train.

    Attributes
    ----------
    trainer : str
        ``"hill-climbing"`` or ``"ddqn"``.
    config : HillClimbingConfig or DDQNConfig
        The hyper-parameters that train (preset, keys and prefill default resolved).
    env_id : str
        The training environment's Gymnasium id.
    env_kwargs : dict
        Its ``gymnasium.make`` keywords: effects, ``params`` and the shaping.
    teacher_env_kwargs : dict
        The teacher's environment: the same effects and ``params``, no shaping (hill climbing
        judges on the original return; ``lqr-delay`` is designed on the env's delay).
    teacher : str or None
        The teacher's name (``hill-climbing``, a policy name or a saved model).
    teacher_options : dict
        Its options (``HillClimbingConfig`` keys, or the policy's keyword arguments).
    preset : str or None
        The preset the config started from.
    """

    trainer: str
    config: Config
    env_id: str = DEFAULT_ENV_ID
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    teacher_env_kwargs: dict[str, Any] = field(default_factory=dict)
    teacher: str | None = None
    teacher_options: dict[str, Any] = field(default_factory=dict)
    preset: str | None = None

    def make_teacher(
        self,
        seed: int,
        *,
        params: CartPoleParams | None = None,
        callback: Callback | None = None,
        spelling: Spelling = STUDY_KEYS,
    ) -> Teacher | None:
        """Seed ``seed``'s teacher (``None`` without one): a hill-climbing teacher trains from ``seed``.

        ``params``: the model a named controller is designed on; ``callback``: the teacher's
        training records. A bad teacher option is a :class:`RunSpecError` on ``teacher_options``.
        """
        if self.teacher is None:
            return None
        try:
            return make_teacher(
                self.teacher,
                seed=seed,
                env_id=self.env_id,
                env_kwargs=self.teacher_env_kwargs,
                options=self.teacher_options,
                params=params,
                callback=callback,
            )
        except ValidationError as exc:
            lines = validation_messages(exc)
            text = "; ".join(f"{spelling.key('teacher_options')} {line}" for line in lines)
            raise RunSpecError("teacher_options", lines[0], dict(self.teacher_options), text) from None

    def train(
        self,
        seeds: Sequence[int],
        *,
        teachers: Sequence[Teacher | None] | None = None,
        callback: Callback | None = None,
    ) -> list[TrainingResult]:
        """Train one agent per seed (DDQN: all in one batched ensemble); one result per seed.

        ``teachers``: one per seed (:meth:`make_teacher`); each one's ``env_steps`` are charged to
        its seed's learner.
        """
        if self.trainer == "hill-climbing":
            assert isinstance(self.config, HillClimbingConfig)
            return [
                train_hill_climbing(
                    self.config, seed=seed, env_id=self.env_id, env_kwargs=self.env_kwargs, callback=callback
                )
                for seed in seeds
            ]
        from cartpole_lab.agents.ddqn import train_ddqn_ensemble  # lazy: torch loads only when DDQN trains

        assert isinstance(self.config, DDQNConfig)
        made = list(teachers) if teachers is not None else [None] * len(seeds)
        policies = None if self.teacher is None else [t.policy for t in made if t is not None]
        return train_ddqn_ensemble(
            self.config,
            seeds=list(seeds),
            env_id=self.env_id,
            env_kwargs=self.env_kwargs,
            teacher=policies,
            teacher_name=self.teacher,
            callback=callback,
            charge_steps=[0 if t is None else t.env_steps for t in made],
        )


def teacher_metadata(teacher: Teacher | None) -> dict[str, Any]:
    """What a saved model records of its teacher: ``teacher_training`` for a trained one, else nothing."""
    return (
        {"teacher_training": teacher.training} if teacher is not None and teacher.training is not None else {}
    )


def build_run(
    trainer: str,
    *,
    preset: str | None = None,
    options: Mapping[str, Any] | None = None,
    teacher: str | None = None,
    teacher_options: Mapping[str, Any] | None = None,
    env_id: str = DEFAULT_ENV_ID,
    effects: Mapping[str, Any] | None = None,
    shaping: str | Mapping[str, Any] | None = None,
    shaping_options: Mapping[str, Any] | None = None,
    prefill_default: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    base: Mapping[str, Any] | None = None,
    spelling: Spelling = STUDY_KEYS,
) -> AgentRun:
    """The run of ``trainer``, checked and resolved.

    Parameters
    ----------
    trainer : str
        A name of :data:`TRAINERS`.
    preset : str, optional
        A DDQN preset (:mod:`cartpole_lab.agents.presets`): the base of ``options``.
    options : dict, optional
        Config keys (fields of the trainer's config) over the preset's.
    teacher, teacher_options
        The teacher (``hill-climbing``, a policy name or a saved model) and its options.
    env_id : str
        Gymnasium id or short name (``"swingup"``) of the training environment.
    effects : dict, optional
        Its effect and ``params`` keywords (a ``cartpole_lab`` environment's; ``params`` as a dict).
    shaping, shaping_options
        A reward shaping (a name or a ``{"name": ..., **options}`` table); its discount is the
        learner's ``gamma``.
    prefill_default : int, optional
        ``prefill_episodes`` when a teacher is given and neither ``options`` nor the preset set it.
    overrides : dict, optional
        Config keys set by the caller itself (a study's budget and evaluation protocol), over
        everything, checked like ``options``.
    base : dict, optional
        Config keys under the preset and ``options``: the
        trainer's defaults for this surface (the CLI's :func:`cli_protocol`), each overridden by a
        preset or a key that sets it.
    spelling : Spelling
        How messages name the keys (:data:`STUDY_KEYS`, :data:`CLI_FLAGS`).

    Raises
    ------
    RunSpecError
        A key the trainer does not take, a bad value, a teacher rule broken.
    ValueError
        An unknown environment or shaping.
    """
    rules = trainer_rules(trainer)
    given = dict(options or {})
    if not rules.takes("teacher") and (teacher is not None or "prefill_episodes" in given):
        raise _refuse("teacher", rules.refuses["teacher"], teacher, spelling)
    if preset is not None and not rules.takes("preset"):
        raise _refuse("preset", rules.refuses["preset"], preset, spelling)
    values = {**dict(base or {}), **merge_preset(preset, given, spelling=spelling)}
    _teacher_rules(rules, values, teacher, teacher_options, prefill_default, spelling)
    config = _config(rules, {**values, **(overrides or {})}, spelling)
    if isinstance(config, DDQNConfig):
        if teacher is None and config.uses_teacher:
            raise _teacher_needed(values, given, preset, spelling)
        if teacher is not None and not config.uses_teacher:
            hint = f"set {spelling.key('prefill_episodes')} or {spelling.key('guided_steps')}"
            raise _refuse("teacher", f"{teacher!r} is unused: {hint}", teacher, spelling)
    env_id = resolve_env_id(env_id)
    effect_kwargs = dict(effects or {})
    if effect_kwargs and not env_id.startswith("cartpole_lab/"):
        message = "effect and --param flags need a cartpole_lab environment"
        raise _refuse("env", message, env_id, spelling, spelling.setting("env", env_id))
    gamma = config.gamma if isinstance(config, DDQNConfig) else None
    shaped = _shaping(rules, shaping, dict(shaping_options or {}), env_id, gamma, spelling)
    return AgentRun(
        trainer=trainer,
        config=config,
        env_id=env_id,
        env_kwargs={**effect_kwargs, **shaped},
        teacher_env_kwargs=effect_kwargs,
        teacher=teacher,
        teacher_options=dict(teacher_options or {}),
        preset=preset,
    )


__all__ = [
    "CLI_FLAGS",
    "DEFAULT_PREFILL_EPISODES",
    "HYBRIDS",
    "SELECTION_SEED",
    "STUDY_KEYS",
    "TRAINERS",
    "TRAIN_STEPS",
    "AgentRun",
    "RunSpecError",
    "Spelling",
    "TrainerRules",
    "build_run",
    "check_teacher",
    "cli_protocol",
    "merge_preset",
    "teacher_metadata",
    "trainer_rules",
]
