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
import json
import sys
import typing
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

from cartpole_lab.agents import save_model
from cartpole_lab.agents.build import (
    CLI_FLAGS,
    DEFAULT_PREFILL_EPISODES,
    HYBRIDS,
    TRAINERS,
    AgentRun,
    build_run,
    teacher_metadata,
)
from cartpole_lab.agents.config import HillClimbingConfig, flat_fields
from cartpole_lab.agents.teachers import HC_TEACHER
from cartpole_lab.cli import add_params_arguments, non_negative_int, positive_int
from cartpole_lab.cli.evaluate_cmd import add_effect_arguments, env_options_from_args
from cartpole_lab.envs.registration import DEFAULT_ENV_ID
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.outputs import check_target, staged_dir
from cartpole_lab.shaping import known_shapings
from cartpole_lab.validation import InvalidValueError, finite_number

if TYPE_CHECKING:
    from rich.progress import Progress

METHODS = (*TRAINERS, *HYBRIDS)
# Options with their own flag (not generated from the config fields).
_OWN = {"episodes", "prefill_episodes"}


def _config_classes() -> dict[str, type]:
    return {name: rules.config_class for name, rules in TRAINERS.items()}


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
    """argparse type: a finite number (``nan`` and ``inf`` are refused), checked by
    :func:`cartpole_lab.validation.finite_number`."""
    try:
        return finite_number(text)
    except InvalidValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
        default=DEFAULT_ENV_ID,
        help=f"environment: balance, swingup, or a Gymnasium id ({DEFAULT_ENV_ID})",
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
    p.add_argument("--out", help="model directory (models/METHOD-seedS); an existing one needs --force")
    p.add_argument("--force", action="store_true", help="replace an existing model directory (--out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the training summary as JSON")
    groups = {m: p.add_argument_group(f"{m} hyper-parameters") for m in ("ddqn", "hill-climbing")}
    seen: set[str] = set(_OWN)
    for method, cls in _config_classes().items():
        for name, default, hint in flat_fields(cls):  # a family's keys by their flat names: --eval-every
            if name in seen:
                continue
            seen.add(name)
            kwargs = _parser_for(default, hint)
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            groups[method].add_argument(
                "--" + name.replace("_", "-"),
                dest=name,
                default=argparse.SUPPRESS,
                help=f"default {shown}",
                **kwargs,
            )
    p.set_defaults(func=run)


def _config_fields_all() -> set[str]:
    out: set[str] = set()
    for cls in _config_classes().values():
        out |= {name for name, _, _ in flat_fields(cls)}
    return out


def _progress(total: int, description: str) -> Progress:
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

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if self.enabled:
            self.progress.__exit__(kind, error, trace)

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


def _effects(args: argparse.Namespace) -> dict[str, Any]:
    """The training env's effect and ``params`` keywords from the flags (``params`` as a dict)."""
    options = env_options_from_args(args)
    if "params" in options:
        options["params"] = options["params"].to_dict()  # JSON-able (the model's metadata)
    return options


def _out_dir(args: argparse.Namespace) -> Path:
    """The model directory (``--out``, else ``models/METHOD-seedS``); refused when it cannot be one."""
    out = args.out if args.out is not None else f"models/{args.method}-seed{args.seed}"
    return check_target(out, force=args.force, flag="--out", kind="dir")


def build(args: argparse.Namespace) -> AgentRun:
    """The run the flags describe (:func:`cartpole_lab.agents.build.build_run`, with the CLI's spelling)."""
    options = {k: v for k, v in vars(args).items() if k in _config_fields_all() and k not in _OWN}
    if args.episodes:
        options["episodes"] = args.episodes
    if args.prefill_episodes is not None:
        options["prefill_episodes"] = args.prefill_episodes
    return build_run(
        "hill-climbing" if args.method == "hill-climbing" else "ddqn",
        preset=args.preset,
        options=options,
        teacher=HYBRIDS.get(args.method, args.prefill),
        teacher_options=_key_values(args.teacher_option, "--teacher-option") or None,
        env_id=args.env,
        effects=_effects(args),
        shaping=args.shaping,
        shaping_options=_key_values(args.shaping_option),
        prefill_default=DEFAULT_PREFILL_EPISODES,
        spelling=CLI_FLAGS,
    )


def run(args: argparse.Namespace) -> int:
    """Parse, build, train, save; print the summary."""
    method, seed = args.method, args.seed
    agent_run = build(args)
    out = _out_dir(args)
    show = not args.no_progress and sys.stderr.isatty()
    extra: dict[str, Any] = {"command": "cartpole-lab " + " ".join(sys.argv[1:]) if sys.argv else None}
    if agent_run.preset is not None:
        extra["preset"] = agent_run.preset
    teacher = None
    if agent_run.teacher is not None:
        budget = agent_run.teacher_options.get("episodes", HillClimbingConfig().episodes)
        trained = show and agent_run.teacher == HC_TEACHER
        with _Bar(budget, f"teacher: {agent_run.teacher} seed {seed}", trained) as bar:
            teacher = agent_run.make_teacher(seed, callback=bar, spelling=CLI_FLAGS)
        extra.update(teacher_metadata(teacher))
    with _Bar(agent_run.config.episodes, f"{method} seed {seed}", show) as bar:
        (result,) = agent_run.train([seed], teachers=[teacher], callback=bar)
    if result.failed:
        raise TrainingDiverged(f"{method} seed {seed}: {result.failed} (nothing saved)")
    with staged_dir(out, replace=True) as staged:  # a failure leaves no partial model, the old one intact
        save_model(result, staged, extra=extra)
    summary = {"method": method, "seed": seed, "out": str(out), **result.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    ev = summary["final_eval_mean_return"]
    print(
        f"{method} seed {seed}: {summary['episodes']} episodes, {summary['env_steps']:,} env steps "
        f"({summary['teacher_steps']:,} by the teacher), "
        f"solved at episode {summary['solved_at_episode']}, "
        f"greedy eval mean return {'-' if ev is None else f'{ev:.1f}'}; saved to {out}"
    )
    return 0
