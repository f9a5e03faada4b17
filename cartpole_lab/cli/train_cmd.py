"""``cartpole-lab train METHOD``: train an agent with a progress bar and save it under ``models/``.

Methods: ``hill-climbing``, ``ddqn``, and the report's hybrids as presets ``ddqn-hc`` (prefill 50
episodes of a hill-climbing teacher trained first with the same seed) and ``ddqn-lqr`` (prefill
50 LQR episodes). ``ddqn --prefill TEACHER`` takes any policy name or saved model as teacher,
or ``hill-climbing``; ``--teacher-option KEY=VALUE`` (repeatable) are the teacher's options (its
``HillClimbingConfig`` keys, or the policy's keyword arguments), as ``teacher_options`` in a study.
Every hyper-parameter of :class:`DDQNConfig` / :class:`HillClimbingConfig` is a flag
(``--lr 5e-4``, ``--hidden 128,128``, ``--truncation-as-terminal``, ...). ``--preset NAME``
(``stable``, ``dqfd``, ``jsrl``, ``seed-report``; ``cartpole_lab/agents/presets.toml``) starts DDQN
from a preset; the flags given explicitly override it.
``--shaping NAME`` (``--shaping-option KEY=VALUE``, repeatable) trains DDQN on a shaped reward
(``docs/shaping.md``; the shaping's discount is the agent's ``--gamma``); every reported return,
evaluation and "solved" test stays on the environment's original reward.
The real-world effect flags of ``eval`` (``--actuator-latency 4``, ``--sensor-noise 0.02``,
``--history-actions 4``, ``--param NAME=VALUE``, ...) set the training environment; they are
saved in the model's metadata.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import typing
from pathlib import Path
from typing import Any, Literal

from pydantic import ValidationError

from cartpole_lab.agents import save_model, train_hill_climbing
from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
from cartpole_lab.agents.presets import preset_config
from cartpole_lab.agents.teachers import make_teacher
from cartpole_lab.cli import add_params_arguments, non_negative_int, positive_int
from cartpole_lab.cli.evaluate_cmd import add_effect_arguments, env_options_from_args
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.shaping import known_shapings, shaping_env_kwargs
from cartpole_lab.validation import validation_messages

METHODS = ("hill-climbing", "ddqn", "ddqn-hc", "ddqn-lqr")
_PRESET_TEACHER = {"ddqn-hc": "hill-climbing", "ddqn-lqr": "lqr"}
# Options with their own flag (not generated from the config fields).
_OWN = {"episodes", "prefill_episodes"}


def _config_classes():
    return {"hill-climbing": HillClimbingConfig, "ddqn": DDQNConfig}


def _parser_for(default: Any, annotation: Any) -> dict[str, Any]:
    """argparse keyword arguments for a config field (``annotation``: its type, extras stripped)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    base = args[0] if typing.get_origin(annotation) is not Literal and len(args) == 1 else annotation
    if isinstance(default, bool):
        return {"action": argparse.BooleanOptionalAction}
    if isinstance(default, tuple):
        return {"type": lambda text: tuple(int(x) for x in text.split(",")), "metavar": "N,N"}
    if typing.get_origin(base) is Literal:
        return {"choices": list(typing.get_args(base))}
    if base is float:
        return {"type": lambda text: None if text.lower() == "none" else _finite_float(text)}
    if base is int:
        return {"type": lambda text: None if text.lower() == "none" else int(text)}
    return {"type": str}


def _finite_float(text: str) -> float:
    """argparse type: a finite number (``nan`` and ``inf`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` sub-command."""

    p = sub.add_parser(
        "train",
        help="train an agent (hill-climbing, ddqn, ddqn-hc, ddqn-lqr) and save it",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("method", choices=METHODS, help="what to train")
    p.add_argument("--seed", type=non_negative_int, default=0, help="the run's seed (0)")
    p.add_argument("--episodes", type=positive_int, help="training-episode budget (300)")
    p.add_argument(
        "--prefill",
        metavar="TEACHER",
        help="ddqn: prefill the replay memory with this "
        "policy's episodes (a name such as lqr or random, a saved model, or hill-climbing "
        "to train one first with the same seed; its training steps are charged)",
    )
    p.add_argument("--prefill-episodes", type=non_negative_int, help="teacher episodes (50, or the preset's)")
    p.add_argument(
        "--preset",
        metavar="NAME",
        help="ddqn: start from this preset of DDQNConfig (see docs/agents.md; explicit flags override it)",
    )
    p.add_argument(
        "--teacher-option",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="an option of the teacher, e.g. episodes=200 for hill-climbing, or q=... for a controller "
        "(repeatable)",
    )
    p.add_argument(
        "--env",
        default="cartpole_lab/Balance-v0",
        help="environment: balance, swingup, or a Gymnasium id (cartpole_lab/Balance-v0)",
    )
    add_params_arguments(p)
    add_effect_arguments(p)

    p.add_argument(
        "--shaping",
        metavar="NAME",
        choices=list(known_shapings()),
        help="ddqn: reward shaping of the training env, one of "
        f"{', '.join(known_shapings())} (none; metrics stay on the original reward)",
    )
    p.add_argument(
        "--shaping-option",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="an option of the shaping, e.g. scale=0.5 or form=log (repeatable; gamma defaults to --gamma)",
    )
    p.add_argument("--out", help="model directory (models/METHOD-seedS)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON")
    groups = {m: p.add_argument_group(f"{m} hyper-parameters") for m in ("ddqn", "hill-climbing")}
    seen: set[str] = set(_OWN)
    for method, cls in _config_classes().items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name in seen:
                continue
            seen.add(f.name)
            default = f.default
            kwargs = _parser_for(default, hints[f.name])
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            groups[method].add_argument(
                "--" + f.name.replace("_", "-"),
                dest=f.name,
                default=argparse.SUPPRESS,
                help=f"default {shown}",
                **kwargs,
            )
    p.set_defaults(func=run)


def _config(cls, args: argparse.Namespace, method: str, preset: dict[str, Any] | None = None):
    """The config of the flags given, over ``preset``'s values when one is named."""
    names = {f.name for f in dataclasses.fields(cls)}
    given = {k: v for k, v in vars(args).items() if k in _config_fields_all() and k not in _OWN}
    wrong = sorted(k for k in given if k not in names)
    if wrong:
        flags = ", ".join("--" + k.replace("_", "-") for k in wrong)
        raise ConfigError(f"{flags}: not an option of {method}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in (preset or {}).items()}
    return _validated(cls, {**values, **given})


def _validated(cls, values: dict[str, Any], flag_prefix: str = "--"):
    """``cls(**values)``; a bad value is a one-line ``ValueError`` naming its flag."""
    try:
        return cls(**values)
    except ValidationError as exc:
        lines = []
        for line in validation_messages(exc):
            name, _, message = line.partition(": ")
            flag = flag_prefix + name.split("[")[0].split(".")[0].replace("_", "-")
            lines.append(f"{flag}: {message}")
        raise ConfigError("; ".join(lines)) from None


def _config_fields_all() -> set[str]:
    out: set[str] = set()
    for cls in _config_classes().values():
        out |= {f.name for f in dataclasses.fields(cls)}
    return out


def _progress(total: int, description: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn(f"[bold]{description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("return {task.fields[ret]:>5}"),
        TextColumn("eps {task.fields[eps]}"),
        TextColumn("eval {task.fields[ev]}"),
        TimeRemainingColumn(),
        transient=False,
    )


class _Bar:
    """``callback(seed, record)`` driving a rich progress bar (no-op when disabled)."""

    def __init__(self, total: int, description: str, enabled: bool) -> None:
        self.enabled = enabled
        if enabled:
            self.progress = _progress(total, description)
            self.task = self.progress.add_task(description, total=total, ret="-", eps="-", ev="-")

    def __enter__(self) -> _Bar:
        if self.enabled:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.progress.__exit__(*exc)

    def __call__(self, seed: int, record: Any) -> None:
        if not self.enabled:
            return
        if record.kind == "episode":
            eps = "-" if record.epsilon is None else f"{record.epsilon:.3f}"
            self.progress.update(
                self.task, completed=record.episode, ret=f"{record.episode_return:.0f}", eps=eps
            )
        else:
            self.progress.update(self.task, ev=f"{record.mean_return:.0f}")


def _key_values(pairs: list[str], flag: str = "--shaping-option") -> dict[str, Any]:
    """``KEY=VALUE`` pairs; values are JSON (numbers, true/false) or else plain strings."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ConfigError(f"{flag}: expected KEY=VALUE, got {pair!r}")
        try:
            options[key] = json.loads(text)
        except json.JSONDecodeError:
            options[key] = text
    return options


def _shaped_env_kwargs(args: argparse.Namespace, base: str, gamma: float | None) -> dict[str, Any]:
    """The training env's ``shaping=`` / ``shaping_options=`` (``{}`` without ``--shaping``)."""
    import gymnasium as gym

    options = _key_values(args.shaping_option)
    if not args.shaping or args.shaping == "none":
        if options:
            raise ConfigError("--shaping-option: given without --shaping")
        return {}
    if base == "hill-climbing":
        raise ConfigError(
            "--shaping: hill climbing scores its candidates on the original return, a shaping would change "
            "nothing (use ddqn)"
        )
    kwargs = shaping_env_kwargs(args.shaping, options, gamma=gamma)
    try:
        gym.make(resolve_env_id(args.env), **kwargs).close()
    except TypeError:
        raise ConfigError(
            f"--shaping: env {args.env!r} takes no shaping; use a cartpole_lab environment "
            "(cartpole_lab/Balance-v0 is CartPole-v1 on the shared model)"
        ) from None
    return kwargs


def _effect_env_kwargs(args: argparse.Namespace, env_id: str) -> dict[str, Any]:
    """The training env's effect and ``params`` keywords from the flags (``params`` as a dict)."""
    options = env_options_from_args(args)
    if "params" in options:
        options["params"] = options["params"].to_dict()  # JSON-able (the model's metadata)
    if options and not env_id.startswith("cartpole_lab/"):
        raise ConfigError(f"--env {env_id}: effect and --param flags need a cartpole_lab environment")
    return options


def run(args: argparse.Namespace) -> int:
    """Train, save, print the summary."""

    method = args.method
    base = "hill-climbing" if method == "hill-climbing" else "ddqn"
    teacher_name = _PRESET_TEACHER.get(method, getattr(args, "prefill", None))
    if base == "hill-climbing" and (args.prefill or args.prefill_episodes):
        raise ConfigError("--prefill: hill-climbing has no replay memory to prefill")
    cls = HillClimbingConfig if base == "hill-climbing" else DDQNConfig
    preset = None
    if args.preset is not None:
        if base == "hill-climbing":
            raise ConfigError("--preset: the presets are DDQN's (hill-climbing has none)")
        try:
            preset = preset_config(args.preset)
        except ValueError as exc:
            raise ConfigError(f"--preset: {exc}") from None
    cfg = _config(cls, args, method, preset)
    if args.episodes:
        cfg = cfg.replace(episodes=args.episodes)
    args.env = resolve_env_id(args.env)  # an unknown id: one line, before anything trains
    env_kwargs = _shaped_env_kwargs(args, base, getattr(cfg, "gamma", None))
    if args.out is not None and not args.out.strip():
        raise ConfigError("--out: expected a directory name, got an empty string")
    out = Path(args.out if args.out is not None else f"models/{method}-seed{args.seed}")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    env_id = args.env
    effect_kwargs = _effect_env_kwargs(args, env_id)
    env_kwargs = {**effect_kwargs, **env_kwargs}
    show = not args.no_progress and sys.stderr.isatty()
    extra: dict[str, Any] = {"command": "cartpole-lab " + " ".join(sys.argv[1:]) if sys.argv else None}
    if base == "hill-climbing":
        with _Bar(cfg.episodes, f"hill climbing seed {args.seed}", show) as bar:
            result = train_hill_climbing(
                cfg, seed=args.seed, env_id=env_id, env_kwargs=env_kwargs, callback=bar
            )
    else:
        from cartpole_lab.agents import train_ddqn  # lazy: torch loads only when DDQN trains

        teacher = None
        charged = 0
        teacher_options = _key_values(args.teacher_option, "--teacher-option")
        if args.preset is not None:
            extra["preset"] = args.preset
        if teacher_name:
            n = args.prefill_episodes
            if n is None:  # the preset's number (jsrl: 0, the teacher only guides), else 50
                n = preset["prefill_episodes"] if preset and "prefill_episodes" in preset else 50
            cfg = cfg.replace(prefill_episodes=n)
            budget = teacher_options.get("episodes", HillClimbingConfig().episodes)
            with _Bar(
                budget, f"teacher: {teacher_name} seed {args.seed}", show and teacher_name == "hill-climbing"
            ) as bar:
                try:
                    # lqr-delay is designed on the training env's delay; prefill fits the
                    # adapter to the env's actions (swing-up: -F, 0, +F)
                    made = make_teacher(
                        teacher_name,
                        seed=args.seed,
                        env_id=env_id,
                        env_kwargs=effect_kwargs,
                        options=teacher_options,
                        callback=bar,
                    )
                except ValidationError as exc:
                    raise ConfigError(
                        "; ".join(f"--teacher-option {line}" for line in validation_messages(exc))
                    ) from None
            teacher, charged = made.policy, made.env_steps
            if made.training is not None:
                extra["teacher_training"] = made.training
        elif args.prefill_episodes:
            raise ConfigError("--prefill-episodes: needs a teacher (--prefill TEACHER)")
        elif cfg.uses_teacher:
            where = f"--preset {args.preset}" if args.preset else "--guided-steps"
            raise ConfigError(f"{where}: needs a teacher (--prefill TEACHER, e.g. --prefill lqr)")
        elif teacher_options:
            raise ConfigError("--teacher-option: given without a teacher (--prefill TEACHER)")
        with _Bar(cfg.episodes, f"{method} seed {args.seed}", show) as bar:
            result = train_ddqn(
                cfg,
                seed=args.seed,
                env_id=env_id,
                env_kwargs=env_kwargs,
                teacher=teacher,
                teacher_name=teacher_name,
                callback=bar,
                charge_steps=charged,
            )
    if result.failed:
        raise TrainingDiverged(f"{method} seed {args.seed}: {result.failed} (nothing saved)")
    save_model(result, out, extra=extra)
    summary = {"method": method, "seed": args.seed, "out": str(out), **result.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    ev = summary["final_eval_mean_return"]
    print(
        f"{method} seed {args.seed}: {summary['episodes']} episodes, {summary['env_steps']:,} env steps "
        f"({summary['teacher_steps']:,} by the teacher), "
        f"solved at episode {summary['solved_at_episode']}, "
        f"greedy eval mean return {'-' if ev is None else f'{ev:.1f}'}; saved to {out}"
    )
    return 0
