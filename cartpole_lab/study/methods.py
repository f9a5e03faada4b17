"""Method plugins: how one run of each method kind is executed.

Two kinds exist:

``controller``
    Any :func:`cartpole_lab.load_policy` name (or saved model), designed on the variant's
    ``design_params`` and evaluated only.
``agent``
    A *trainer* looked up by name in a registry that agent modules fill with
    :func:`register_trainer` (``cartpole_lab.agents`` is imported on first use), or given as
    ``package.module:callable``. The trainer gets a :class:`RunContext` and returns a
    :class:`TrainedAgent`; the runner then evaluates the greedy policy.

Each kind is a callable ``execute(run_config, run_dir, progress) -> summary dict`` registered in
:data:`METHOD_KINDS`. It writes its records into ``run_dir`` (a scratch directory of the worker;
the runner commits it) and returns the deterministic part of the summary.
"""

from __future__ import annotations

import importlib
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ValidationError

from cartpole_lab.study import records
from cartpole_lab.study.spec import (
    OWN_CONDITION,
    StudySpec,
    StudySpecError,
    attach_field,
    validation_messages,
)

ProgressFn = Callable[[dict[str, Any]], None]
"""Receives progress events (plain dicts) from a running run; must not block."""


PROGRESS_INTERVAL_S = 0.2
"""Smallest interval between two ``episode`` progress events of one run."""


class NonFiniteLossError(ArithmeticError):
    """A trainer reported a NaN or infinite loss (or return): the run is recorded as failed."""


# --- what trainers implement --------------------------------------------------------------------


@dataclass
class TrainedAgent:
    """What a trainer returns.

    Attributes
    ----------
    policy : Policy
        The greedy policy at the end of training (the last checkpoint), evaluated by the runner.
    info : dict
        JSON-able facts about the training for ``summary.json`` (``teacher_steps``,
        ``gradient_steps``, ...). The model itself is saved by the trainer into ``ctx.model_dir``.
    """

    policy: Any
    info: dict[str, Any] = field(default_factory=dict)
    best_policy: Any = None
    """The best checkpoint (selected on the periodic greedy evaluations), if the trainer kept one;
    the runner scores it on the same final episodes as ``policy`` (``checkpoint = "best"`` rows)."""


@runtime_checkable
class Trainer(Protocol):
    """A training method: ``trainer(ctx) -> TrainedAgent``.

    Contract: randomness only from ``ctx.seed``; one ``ctx.log_episode(...)`` per training
    episode (teacher/prefill episodes included or not, but their steps counted in ``env_steps``);
    ``ctx.evaluate(policy, episode, env_steps)`` whenever ``ctx.evaluation_due(episode)``; stop after
    ``ctx.episodes`` episodes or ``ctx.max_env_steps`` steps; save the model under
    ``ctx.model_dir``; never print.
    """

    def __call__(self, ctx: RunContext) -> TrainedAgent: ...


@dataclass(frozen=True)
class TrainerEntry:
    """A registered trainer.

    Attributes
    ----------
    name : str
        Name used in study files (``trainer = "ddqn"``).
    train : Trainer
        Trains one run.
    validate : pydantic model class or callable, optional
        The hyper-parameters' model (validated with ``model_validate(options)``; best: the
        messages then know each field's constraints), or ``validate(options)`` raising
        ``pydantic.ValidationError`` / ``ValueError``. Called before anything runs, so errors
        point at ``methods[i].<key>``.
    train_ensemble : callable, optional
        ``train_ensemble(ctxs) -> list[TrainedAgent | BaseException]``: trains the runs of several
        seeds of one method and variant together (one process, batched). A seed's result must not
        depend on which other seeds are in ``ctxs``; an exception in the list fails that run only.
    """

    name: str
    train: Callable[[RunContext], TrainedAgent]
    validate: type[BaseModel] | Callable[[dict[str, Any]], Any] | None = None
    train_ensemble: Callable[[list[RunContext]], list[TrainedAgent | BaseException]] | None = None
    shaping: bool = True
    """Whether the trainer applies ``ctx.shaping``; if not, a variant with shaping fails preflight."""


_TRAINERS: dict[str, TrainerEntry] = {}


def register_trainer(
    name: str,
    train: Callable[[RunContext], TrainedAgent],
    *,
    validate: type[BaseModel] | Callable[[dict[str, Any]], Any] | None = None,
    train_ensemble: Callable[[list[RunContext]], list[TrainedAgent | BaseException]] | None = None,
    shaping: bool = True,
) -> TrainerEntry:
    """Register a trainer under ``name`` (see :class:`TrainerEntry`); returns the entry."""
    entry = TrainerEntry(name, train, validate, train_ensemble, shaping)
    _TRAINERS[name] = entry
    return entry


def known_trainers() -> list[str]:
    """Registered trainer names."""
    _ensure_agents()
    return sorted(_TRAINERS)


def get_trainer(name: str) -> TrainerEntry:
    """The trainer registered as ``name``, or the object at ``package.module:callable``.

    The object at a ``module:callable`` path may be a :class:`TrainerEntry` or a plain trainer.

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones) or a path that does not import.
    """
    _ensure_agents()
    if name in _TRAINERS:
        return _TRAINERS[name]
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"trainer {name!r} cannot be imported ({exc})") from None
        return obj if isinstance(obj, TrainerEntry) else TrainerEntry(name, obj)
    known = ", ".join(sorted(_TRAINERS)) or "none registered yet"
    raise ValueError(f"unknown trainer {name!r} (known: {known})")


def _ensure_agents() -> None:
    from cartpole_lab.study.agent_trainers import register_available

    register_available()  # hill-climbing and ddqn, once cartpole_lab.agents provides them


# --- the environment of a run ------------------------------------------------------------------


def env_kwargs(env: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments of ``gymnasium.make`` for a resolved env (``config["env"]`` or a condition).

    The effect options as given, plus ``params`` (``CartPoleParams`` fields as a dict) when the
    plant differs from CartPole-v1's constants (Gymnasium's own ``CartPole-v1`` cannot take
    other parameters).
    """
    from cartpole_lab.model.params import CartPoleParams

    kwargs = dict(env["options"])
    params = CartPoleParams.from_dict(env["params"])
    if params != CartPoleParams():
        if env["id"] == "CartPole-v1":
            raise ValueError(
                "env CartPole-v1 has Gymnasium's fixed constants: use cartpole_lab/Balance-v0 "
                "for other physical parameters"
            )
        kwargs["params"] = params.to_dict()  # the envs take a dict too; it stays JSON-able (metadata)
    return kwargs


def design_params(env: Mapping[str, Any]) -> Any:
    """The :class:`CartPoleParams` that model-based designs (controllers, teachers) are built on."""
    from cartpole_lab.model.params import CartPoleParams

    return CartPoleParams.from_dict(env["design_params"])


def shaping_kwargs(shaping: Mapping[str, Any], gamma: float | None = None) -> dict[str, Any]:
    """``shaping=`` / ``shaping_options=`` of ``gymnasium.make`` for a variant's ``shaping`` table.

    The table is ``{name = NAME, option = value, ...}`` (see ``docs/shaping.md``); empty or
    ``name = "none"``: no shaping (``{}``). ``gamma`` (the learner's discount) is the shaping's
    discount unless the table sets one. Unknown names raise ``ValueError`` listing the known ones.
    """
    from cartpole_lab.shaping import shaping_env_kwargs

    return shaping_env_kwargs(dict(shaping), gamma=gamma)


def make_env(env: Mapping[str, Any], **extra: Any) -> Any:
    """``gymnasium.make`` of a resolved env."""
    import gymnasium as gym

    import cartpole_lab  # noqa: F401  (registers the cartpole_lab/ environments)

    return gym.make(env["id"], **env_kwargs(env), **extra)


def _action_kind(env: Mapping[str, Any]) -> tuple[str, tuple[float, ...] | None]:
    from cartpole_lab.policies import action_kwargs_for

    e = make_env(env)
    try:
        kwargs = action_kwargs_for(e)
    except ValueError:
        raise ValueError(f"{env['id']} has {e.action_space} actions: give the method's 'forces'") from None
    finally:
        e.close()
    return kwargs["action"], kwargs.get("forces")


def make_controller(config: Mapping[str, Any]) -> Any:
    """The policy of a controller run: ``load_policy`` designed on the variant's design params."""
    from cartpole_lab.policies import load_policy

    action = config["action"]
    forces = tuple(config["forces"]) if config.get("forces") is not None else None
    if action == "auto":
        action, env_forces = _action_kind(config["env"])
        forces = forces if forces is not None else env_forces
    from cartpole_lab.controllers.delay import env_designed_options

    # lqr-delay: designed on the variant's delay unless its options name a latency
    options = env_designed_options(config["policy"], env_kwargs(config["env"]), config["options"])
    return load_policy(
        config["policy"],
        params=design_params(config["env"]),
        action=action,
        forces=forces,
        **options,
    )


# --- evaluation records ---------------------------------------------------------------------------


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
    return {k: v for k, v in result.summary().items() if k not in records.WALL_CLOCK_COLUMNS}


def selection_seed(evaluation: Mapping[str, Any]) -> int:
    """First episode seed of a run's periodic greedy evaluations (disjoint from the final ones).

    Records written before the protocol had ``selection_seed`` used the final evaluation's seed.
    """
    return int(evaluation.get("selection_seed", evaluation["seed"]))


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
    from cartpole_lab.evaluation import evaluate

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


# --- the run context trainers see -----------------------------------------------------------------


class RunContext:
    """Everything a trainer needs for one run, and where it reports.

    Attributes
    ----------
    run_id, config : str, dict
        The run and its resolved config (see ``docs/studies.md``).
    seed : int
        The run's seed: the only source of randomness.
    options : dict
        The method's hyper-parameters as written in the study.
    episodes, max_env_steps : int, int or None
        The training budget.
    env : dict
        The resolved environment (``id``, ``params``, ``design_params``, ``options``).
    shaping : dict
        Reward-shaping options for training (metrics stay on the original reward).
    model_dir : Path
        Where to save the trained model.
    """

    def __init__(self, config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None) -> None:
        self.config = dict(config)
        self.run_id: str = config["run_id"]
        self.seed: int = config["seed"]
        self.options: dict[str, Any] = dict(config["options"])
        self.episodes: int = config["training"]["episodes"]
        self.max_env_steps: int | None = config["training"].get("max_env_steps")
        self.env: dict[str, Any] = config["env"]
        self.shaping: dict[str, Any] = dict(config.get("shaping", {}))
        self.run_dir = run_dir
        self.model_dir = run_dir / records.MODEL_DIR
        self.model_dir.mkdir(parents=True, exist_ok=True)
        self.episode_rows: list[dict[str, Any]] = []
        self.evaluation_rows: list[dict[str, Any]] = []
        self.evaluation_seconds = 0.0
        self.raise_on_nonfinite = True
        self.nonfinite: str | None = None
        self._progress = progress
        self._last_event = 0.0
        self._eval_index = 0

    # environment helpers
    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``gymnasium.make`` for the training environment (no shaping)."""
        return env_kwargs(self.env)

    def shaped_env_kwargs(self, gamma: float | None = None) -> dict[str, Any]:
        """:meth:`env_kwargs` plus the variant's shaping (``shaping=``, ``shaping_options=``).

        ``gamma`` is the learner's discount (the shaping's, unless the variant sets one).
        """
        return {**env_kwargs(self.env), **shaping_kwargs(self.shaping, gamma)}

    def make_env(self, **extra: Any) -> Any:
        """The training environment (``gymnasium.make``; the trainer applies ``shaping``)."""
        return make_env(self.env, **extra)

    def design_params(self) -> Any:
        """The model teachers and model-based parts are designed on (``CartPoleParams``)."""
        return design_params(self.env)

    def load_policy(self, name: str, **kwargs: Any) -> Any:
        """A teacher or other named policy, designed on :meth:`design_params`."""
        from cartpole_lab.controllers.delay import env_designed_options
        from cartpole_lab.policies import load_policy

        options = env_designed_options(name, self.env_kwargs(), kwargs)  # lqr-delay's latency
        return load_policy(name, params=self.design_params(), **options)

    # records
    def log_episode(
        self,
        episode: int,
        env_steps: int,
        return_: float,
        length: int,
        terminated: bool,
        truncated: bool,
        **extra: Any,
    ) -> None:
        """Record one training episode (``return_`` on the original reward).

        ``episode`` counts from 1; ``env_steps`` is cumulative and includes teacher steps. Extra
        keys (``epsilon``, ``loss`` (mean of the episode), ``wall_seconds`` (since training
        began), ``teacher_steps``, ...) become columns.

        Raises
        ------
        NonFiniteLossError
            ``loss`` or ``return_`` is NaN or infinite: the run fails with this error. (With
            ``raise_on_nonfinite = False``, e.g. inside an ensemble's callback, it is only noted
            in ``nonfinite`` and the trainer adapter fails the run at the end.)
        """
        row = {
            "episode": int(episode),
            "env_steps": int(env_steps),
            "return": float(return_),
            "length": int(length),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            **extra,
        }
        self.episode_rows.append(row)
        loss = extra.get("loss")
        for key, value in (("loss", loss), ("return", return_)):
            if value is not None and not math.isfinite(float(value)) and self.nonfinite is None:
                self.nonfinite = f"episode {episode}: {key} is {float(value)}"
                if self.raise_on_nonfinite:
                    raise NonFiniteLossError(self.nonfinite)
        now = time.monotonic()
        if self._progress and (now - self._last_event >= PROGRESS_INTERVAL_S or episode >= self.episodes):
            self._last_event = now
            self._progress(
                {
                    "type": "episode",
                    "run_id": self.run_id,
                    "episode": int(episode),
                    "episodes": self.episodes,
                    "return": float(return_),
                }
            )

    def evaluation_due(self, episode: int) -> bool:
        """Whether a greedy evaluation is due after training episode ``episode`` (every K)."""
        return episode > 0 and episode % self.config["evaluation"]["every"] == 0

    def evaluate(self, policy: Any, episode: int, env_steps: int) -> Any:
        """Greedy evaluation of ``policy`` over M episodes (the protocol's), recorded; returns the result."""
        from cartpole_lab.evaluation import evaluate

        ev = self.config["evaluation"]
        result = evaluate(
            policy, self.env["id"], episodes=ev["episodes"], seed=selection_seed(ev), **self.env_kwargs()
        )
        self.evaluation_seconds += result.wall_seconds
        summary = result.summary()
        self.record_evaluation(
            episode,
            env_steps,
            **{k: summary[k] for k in ("episodes", "seed", "mean_return", "std_return", "min_return",
                                       "max_return", "mean_length")},
            wall_seconds=result.wall_seconds,
        )  # fmt: skip
        return result

    def record_evaluation(self, episode: int, env_steps: int, mean_return: float, **stats: Any) -> None:
        """Record a greedy evaluation made by the trainer itself (``evaluate`` calls this too).

        ``stats``: ``episodes``, ``seed``, ``std_return``, ``min_return``, ``max_return``,
        ``mean_length``, ``wall_seconds`` where known, and any other keys (extra columns).
        """
        self.evaluation_rows.append(
            {
                "eval_index": self._eval_index,
                "train_episode": int(episode),
                "env_steps": int(env_steps),
                "mean_return": float(mean_return),
                **stats,
            }
        )
        self._eval_index += 1
        if self._progress:
            self._progress(
                {"type": "evaluation", "run_id": self.run_id, "episode": int(episode),
                 "mean_return": float(mean_return)}
            )  # fmt: skip

    def write_partial(self) -> None:
        """Write the episodes and evaluations recorded so far (a failed run keeps them for diagnosis)."""
        _write_common(self.run_dir, self.episode_rows, self.evaluation_rows, [])


# --- executing runs -------------------------------------------------------------------------------


def execute_controller(config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None) -> dict:
    """Evaluate a controller: ``final.csv`` (and header-only training files); returns the summary."""
    policy = make_controller(config)
    rows, stats, seconds = final_evaluation(policy, config, progress)
    _write_common(run_dir, [], [], rows)
    return {"final": stats, "timing": {"evaluation_seconds": seconds}}


def execute_agent(config: Mapping[str, Any], run_dir: Path, progress: ProgressFn | None = None) -> dict:
    """Train with the run's trainer, then evaluate the greedy policy; returns the summary."""
    entry = get_trainer(config["trainer"])
    ctx = RunContext(config, run_dir, progress)
    try:
        trained = entry.train(ctx)
    except Exception:
        ctx.write_partial()
        raise
    return finish_agent(ctx, trained, progress)


def finish_agent(ctx: RunContext, trained: TrainedAgent, progress: ProgressFn | None = None) -> dict:
    """Final evaluation and records of a trained run; returns the summary."""
    rows, stats, seconds = final_evaluation(trained.policy, ctx.config, progress)
    best_stats = None
    if trained.best_policy is not None:
        best_rows, best_stats, best_seconds = final_evaluation(
            trained.best_policy, ctx.config, progress, checkpoint="best"
        )
        rows += best_rows
        seconds += best_seconds
    _write_common(ctx.run_dir, ctx.episode_rows, ctx.evaluation_rows, rows)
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


def execute_agent_ensemble(
    configs: Sequence[Mapping[str, Any]], run_dirs: Sequence[Path], progress: ProgressFn | None = None
) -> list[dict | BaseException]:
    """Train several seeds of one agent method together (the trainer's ``train_ensemble``)."""
    entry = get_trainer(configs[0]["trainer"])
    ctxs = [RunContext(c, d, progress) for c, d in zip(configs, run_dirs, strict=True)]
    if entry.train_ensemble is None or len(ctxs) == 1:
        results: list[TrainedAgent | BaseException] = []
        for ctx in ctxs:
            try:
                results.append(entry.train(ctx))
            except Exception as exc:  # one run's failure is recorded; the others go on
                results.append(exc)
    else:
        results = list(entry.train_ensemble(ctxs))
    out: list[dict | BaseException] = []
    for ctx, res in zip(ctxs, results, strict=True):
        if isinstance(res, BaseException):
            ctx.write_partial()
            out.append(res)
            continue
        try:
            out.append(finish_agent(ctx, res, progress))
        except Exception as exc:
            out.append(exc)
    return out


def supports_ensemble(trainer: str) -> bool:
    """Whether the trainer trains several seeds at once."""
    try:
        return get_trainer(trainer).train_ensemble is not None
    except ValueError:
        return False


def _write_common(run_dir: Path, episodes: list, evaluations: list, final: list) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    records.atomic_write_bytes(
        run_dir / records.EPISODES, records.csv_bytes(episodes, records.EPISODE_COLUMNS)
    )
    records.atomic_write_bytes(
        run_dir / records.EVALUATIONS, records.csv_bytes(evaluations, records.EVALUATION_COLUMNS)
    )
    records.atomic_write_bytes(run_dir / records.FINAL, records.csv_bytes(final, records.FINAL_COLUMNS))


MethodKind = Callable[[Mapping[str, Any], Path, ProgressFn | None], dict]

METHOD_KINDS: dict[str, MethodKind] = {"controller": execute_controller, "agent": execute_agent}
"""Method kind -> ``execute(run_config, run_dir, progress) -> summary``."""


# --- checks before anything runs ------------------------------------------------------------------


def check_study(spec: StudySpec) -> list[str]:
    """Problems that stop ``spec`` from running today (empty when it can run); see :func:`preflight`."""
    from cartpole_lab.policies import known_policies
    from cartpole_lab.study.expand import resolve_env

    problems: list[str] = []
    envs: list[tuple[str, dict[str, Any]]] = [
        (f"variants[{i}]", resolve_env(v)) for i, v in enumerate(spec.variants)
    ]
    envs += [
        (f"evaluation.conditions[{i}]", resolve_env(c)) for i, c in enumerate(spec.evaluation.conditions)
    ]
    env_ok: dict[str, bool] = {}
    for path, env in envs:
        try:
            make_env(env).close()
            env_ok[path] = True
        except Exception as exc:  # any failure to build is a problem of the spec
            env_ok[path] = False
            if type(exc).__name__ in ("NamespaceNotFound", "NameNotFound", "VersionNotFound"):
                problems.append(
                    f"{path}.env: unknown environment {env['id']!r} (not registered with Gymnasium)"
                )
            else:
                problems.append(f"{path}: cannot make env {env['id']!r} with its options: {_one_line(exc)}")
    for j, variant in enumerate(spec.variants):
        if not variant.shaping or not env_ok.get(f"variants[{j}]", False):
            continue
        try:
            extra = shaping_kwargs(variant.shaping)
            if extra:
                make_env(envs[j][1], **extra).close()
        except TypeError as exc:
            if "shaping" not in str(exc):
                raise
            problems.append(
                f"variants[{j}].shaping: env {envs[j][1]['id']!r} takes no shaping (use a cartpole_lab/... "
                "environment, e.g. cartpole_lab/Balance-v0 for CartPole-v1)"
            )
        except ValueError as exc:
            problems.append(f"variants[{j}].shaping: {_one_line(exc)}")
    for i, method in enumerate(spec.methods):
        path = f"methods[{i}]"
        if method.kind == "controller":
            known = known_policies()
            if method.policy not in known and not Path(method.policy).exists():
                problems.append(
                    f"{path}.policy: unknown controller {method.policy!r} "
                    f"(known: {', '.join(known)}; or the path of a saved model)"
                )
                continue
            index = next(
                (
                    j
                    for j, v in enumerate(spec.variants)
                    if method.variants is None or v.name in method.variants
                ),
                0,
            )
            if not env_ok.get(f"variants[{index}]", False):
                continue
            config = {
                "policy": method.policy,
                "action": method.action,
                "forces": method.forces,
                "options": method.options,
                "env": resolve_env(spec.variants[index]),
            }
            try:
                make_controller(config)
            except Exception as exc:
                problems.append(_controller_problem(path, method.policy, method.options, exc))
        else:
            try:
                entry = get_trainer(method.trainer)
            except ValueError as exc:
                problems.append(f"{path}.trainer: {exc}")
                continue
            if not entry.shaping:
                for j, variant in enumerate(spec.variants):
                    used = method.variants is None or variant.name in method.variants
                    if used and variant.shaping:
                        problems.append(
                            f"variants[{j}].shaping: trainer {method.trainer!r} ({path}) does not apply "
                            "reward shaping"
                        )
            if entry.validate is None:
                continue
            model = entry.validate if isinstance(entry.validate, type) else None
            try:
                if model is not None:
                    model.model_validate(method.options)
                else:
                    entry.validate(method.options)
            except ValidationError as exc:
                problems.extend(validation_messages(exc, prefix=path, model=model))
            except (ValueError, TypeError) as exc:
                problems.append("{}: {}".format(*attach_field(path, _one_line(exc))))
    return problems


def _controller_problem(path: str, policy: str, options: Mapping[str, Any], exc: BaseException) -> str:
    """A controller's complaint about its options, with the option's path where it can be told."""
    text = _one_line(exc)
    unexpected = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
    if isinstance(exc, TypeError) and unexpected:
        return f"{path}.{unexpected.group(1)}: unknown option of controller {policy!r}"
    field, message = attach_field(path, text)
    if field != path and field.rsplit(".", 1)[1] in options:  # LQR's "r: expected a positive number"
        return f"{field}: {message}"
    return f"{path}: controller {policy!r} rejects its options: {text}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, ValueError) else text


def preflight(spec: StudySpec, source: str | None = None) -> None:
    """Check that every method and environment of ``spec`` exists and accepts its options.

    Controllers must be known to ``load_policy`` and build with their options; trainers must be
    registered (their ``validate`` checks the hyper-parameters); every environment must build
    with its options. All problems are reported together.

    Raises
    ------
    StudySpecError
        One line per problem, each naming the path of the key, e.g. ``methods[1].policy``.
    """
    problems = check_study(spec)
    if problems:
        raise StudySpecError(source or spec.name, problems)
