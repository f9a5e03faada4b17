"""``cartpole-lab train METHOD``: train an agent with a progress bar and save it under ``models/``.

DDQN without ``--episodes`` (``train ddqn --seed N``): a budget of 50,000 environment steps (the
teacher's counted; ``--max-env-steps`` changes it), a greedy evaluation every 1,000 steps on 20
*selection* episodes (episode seeds 1,000,000-1,000,019; never the episodes a model is tested on:
``cartpole-lab eval``'s default seeds are 0-99), and training stops at the first evaluation that
scores the maximum (500 on CartPole-v1) on all 20 of them. It saves the last checkpoint as the
default (``cartpole-lab eval MODEL``) and the best one beside it (``--checkpoint best``), and
prints both with the selection returns each was judged on, the last first. Why the last, stopped
so, is the default: trained to the end of the 50,000 steps without stopping, the seed report's
DDQN's last checkpoint scored >= 475 on unseen episodes on 7 of 10 seeds (0-9); the checkpoint
that first scored 500 on all 20 selection episodes scored at least 499.2 on 100 unseen episodes
on 10 of 10 seeds, and stopping there it is the last checkpoint (docs/agents.md, "What `train
ddqn` saves"). With ``--episodes N`` the budget is N episodes and the config's defaults apply
(evaluation every 10 episodes, stop once "solved": 195 over 100 training episodes), as before.

Methods: ``hill-climbing``, ``ddqn``, and the report's hybrids as presets ``ddqn-hc`` (prefill 50
episodes of a hill-climbing teacher trained first with the same seed) and ``ddqn-lqr`` (prefill
50 LQR episodes). ``ddqn --prefill TEACHER`` takes any policy name or saved model as teacher,
or ``hill-climbing``; ``--teacher-option KEY=VALUE`` (repeatable) are the teacher's options (its
``HillClimbingConfig`` keys, or the policy's keyword arguments), as ``teacher_options`` in a study.
Every hyper-parameter of :class:`DDQNConfig` / :class:`HillClimbingConfig` is a flag
(``--lr 5e-4``, ``--hidden 128,128``, ``--truncation-as-terminal``, ...). ``--preset NAME``
(``fast-reach``, ``dqfd``, ``jsrl``, ``seed-report``; ``cartpole_lab/agents/presets.toml``) starts DDQN
from a preset; the flags given explicitly override it.
``--shaping NAME`` (``--shaping-option KEY=VALUE``, repeatable) trains DDQN on a shaped reward
(``docs/shaping.md``; the shaping's discount is the agent's ``--gamma``); every reported return,
evaluation and "solved" test stays on the environment's original reward.
The real-world effect flags of ``eval`` (``--actuator-latency 4``, ``--sensor-noise 0.02``,
``--history-actions 4``, ``--param NAME=VALUE``, ...) set the training environment; they are
saved in the model's metadata.

``sac`` and ``td3`` train Stable-Baselines3's continuous-action learners, plain or taught
(:mod:`cartpole_lab.cli.train_continuous`; docs/continuous.md).
"""

from __future__ import annotations

import argparse
import json
import math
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
    cli_protocol,
    teacher_metadata,
)
from cartpole_lab.agents.config import HillClimbingConfig, flat_fields
from cartpole_lab.agents.continuous import train_continuous as train_sb3_continuous
from cartpole_lab.agents.peers import save_sb3_model
from cartpole_lab.agents.results import TrainingResult
from cartpole_lab.agents.teachers import HC_TEACHER
from cartpole_lab.cli import (
    add_params_arguments,
    key_values,
    non_negative_int,
    positive_int,
    train_continuous,
)
from cartpole_lab.cli.evaluate_cmd import add_effect_arguments, env_options_from_args
from cartpole_lab.envs.registration import DEFAULT_ENV_ID, resolve_env_id
from cartpole_lab.errors import ConfigError, TrainingDiverged
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.outputs import check_target, staged_dir
from cartpole_lab.report.measures import task_of
from cartpole_lab.shaping import known_shapings
from cartpole_lab.validation import InvalidValueError, finite_number

if TYPE_CHECKING:
    from rich.progress import Progress

METHODS = (*TRAINERS, *HYBRIDS, *train_continuous.CONTINUOUS_METHODS)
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
        help="train an agent (hill-climbing, ddqn, ddqn-hc, ddqn-lqr, sac, td3) and save it",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("method", choices=METHODS, help="what to train")
    p.add_argument("--seed", type=non_negative_int, default=0, help="the run's seed (0)")
    p.add_argument(
        "--episodes",
        type=positive_int,
        help="an episode budget instead of ddqn's 50,000-step protocol (the config's defaults apply: 300 "
        "episodes, stop on solved); hill-climbing: its episodes (300)",
    )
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
        help=f"environment: balance, swingup, or a Gymnasium id ({DEFAULT_ENV_ID}; sac, td3: "
        f"{train_continuous.DEFAULT_ENV})",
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
    p.add_argument(
        "--out",
        help="model directory (runs/models/METHOD-seedS, git-ignored: never a shipped model); "
        "an existing one needs --force",
    )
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
    train_continuous.add_arguments(p)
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

    def __init__(self, total: int, description: str, enabled: bool, by_steps: bool = False) -> None:
        self.enabled, self.by_steps = enabled, by_steps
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
            done = (
                min(record.env_steps, self.progress.tasks[0].total or 0) if self.by_steps else record.episode
            )
            self.progress.update(self.task, completed=done, ret=f"{record.episode_return:.0f}", eps=eps)
        else:
            self.progress.update(self.task, ev=f"{record.mean_return:.0f}")


def _effects(args: argparse.Namespace) -> dict[str, Any]:
    """The training env's effect and ``params`` keywords from the flags (``params`` as a dict)."""
    options = env_options_from_args(args)
    if "params" in options:
        options["params"] = options["params"].to_dict()  # JSON-able (the model's metadata)
    return options


def _out_dir(args: argparse.Namespace) -> Path:
    """The model directory (``--out``, else ``runs/models/METHOD-seedS``: never a shipped model);
    refused when it cannot be one."""
    out = args.out if args.out is not None else f"runs/models/{args.method}-seed{args.seed}"
    return check_target(out, force=args.force, flag="--out", kind="dir")


def _protocol(args: argparse.Namespace) -> dict[str, Any] | None:
    """DDQN without ``--episodes``: :func:`~cartpole_lab.agents.build.cli_protocol` for the env's
    maximum return (``None``: ``--episodes`` given, or hill climbing: the config's defaults)."""
    if args.method == "hill-climbing" or args.episodes:
        return None
    try:
        max_return = task_of(resolve_env_id(args.env or DEFAULT_ENV_ID)).max_return
    except ValueError:  # an unknown env: build_run says so
        max_return = math.nan
    return cli_protocol(max_return if math.isfinite(max_return) else None)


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
        teacher_options=key_values(args.teacher_option, "--teacher-option") or None,
        env_id=args.env or DEFAULT_ENV_ID,
        effects=_effects(args),
        shaping=args.shaping,
        shaping_options=key_values(args.shaping_option, "--shaping-option"),
        prefill_default=DEFAULT_PREFILL_EPISODES,
        base=_protocol(args),
        spelling=CLI_FLAGS,
    )


def run(args: argparse.Namespace) -> int:
    """Parse, build, train, save; print the summary."""
    if args.method in train_continuous.CONTINUOUS_METHODS:
        return run_continuous(args)
    train_continuous.refuse_for_ddqn(args)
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
    steps = getattr(agent_run.config, "max_env_steps", None)
    total, unit = (steps, "env steps") if steps else (agent_run.config.episodes, "episodes")
    with _Bar(total, f"{method} seed {seed} ({unit})", show, by_steps=bool(steps)) as bar:
        (result,) = agent_run.train([seed], teachers=[teacher], callback=bar)
    if result.failed:
        raise TrainingDiverged(f"{method} seed {seed}: {result.failed} (nothing saved)")
    with staged_dir(out, replace=True) as staged:  # a failure leaves no partial model, the old one intact
        save_model(result, staged, extra=extra)
    summary = {"method": method, "seed": seed, "out": str(out), **result.summary()}
    summary["checkpoints"] = checkpoints(result)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"{method} seed {seed}: {summary['env_steps']:,} env steps ({summary['teacher_steps']:,} by the "
        f"teacher) in {summary['episodes']} episodes, {result.wall_seconds:.0f} s; saved to {out}"
    )
    for line in checkpoint_lines(summary["checkpoints"], out):
        print("  " + line)
    return 0


def _judged(record: Any) -> dict[str, Any]:
    return {
        "selection_return": record.mean_return,
        "env_steps": record.env_steps,
        "episode": record.episode,
        "selection_episodes": record.episodes,
        "selection_seed": record.seed,
    }


def checkpoints(result: TrainingResult) -> dict[str, Any]:
    """The saved checkpoints and the selection evaluations each was judged on (``None``: not judged).

    ``last``: the policy at the end of training, judged by the evaluation made on it then (none
    when the run ended without one, e.g. ``--no-final-eval``); ``best``: the evaluation with the
    highest mean return, whose weights are ``best.safetensors`` (``--checkpoint best``). The
    default checkpoint, what ``cartpole-lab eval MODEL`` loads, is the last.
    """
    evaluations = result.evaluations
    last = evaluations[-1] if evaluations and evaluations[-1].env_steps == result.env_steps else None
    best = result.best_evaluation
    return {
        "default": "last",
        "last": {"env_steps": result.env_steps, "judged": _judged(last) if last else None},
        "best": None if best is None else {"env_steps": best.env_steps, "judged": _judged(best)},
    }


def checkpoint_lines(saved: dict[str, Any], out: Path) -> list[str]:
    """What ``train`` prints of its checkpoints: the last first (the default), then the best."""

    def judged(entry: dict[str, Any] | None) -> str:
        if entry is None:
            return "not judged on the selection episodes (no evaluation at the end of training)"
        j = entry["judged"]
        first, n = j["selection_seed"], j["selection_episodes"]
        return (
            f"selection return {j['selection_return']:.1f} over {n} episodes "
            f"(seeds {first:,}-{first + n - 1:,}) at {j['env_steps']:,} env steps"
        )

    last, best = saved["last"], saved["best"]
    lines = [
        f"last checkpoint (the default: cartpole-lab eval {out}): " + judged(last if last["judged"] else None)
    ]
    if best is None:
        lines.append("best checkpoint: none (no greedy evaluation during training)")
    else:
        same = last["judged"] is not None and best["env_steps"] == last["env_steps"]
        lines.append(
            f"best checkpoint (cartpole-lab eval {out} --checkpoint best): {judged(best)}"
            + (" (the last one)" if same else "")
        )
    return lines


def run_continuous(args: argparse.Namespace) -> int:
    """``train sac|td3``: train, save and print one run (:mod:`cartpole_lab.cli.train_continuous`)."""
    tc = train_continuous
    tc.refuse_ddqn_flags(args, _config_fields_all() - _OWN)
    if args.shaping:
        raise ConfigError(f"--shaping: train {args.method} takes no reward shaping (ddqn does)")
    if args.episodes:
        raise ConfigError(f"--episodes: train {args.method} has a step budget (--max-env-steps)")
    algo = tc.CONTINUOUS_METHODS[args.method]
    env_id = resolve_env_id(args.env or tc.DEFAULT_ENV)
    effects = _effects(args)
    params = effects.get("params")
    budget = getattr(args, "max_env_steps", None) or tc.DEFAULT_BUDGET
    every = getattr(args, "eval_every_steps", None) or tc.DEFAULT_EVAL_EVERY_STEPS
    hyperparams = key_values(getattr(args, "hyperparam", []), "--hyperparam")
    out = _out_dir(args)
    show = not args.no_progress and sys.stderr.isatty()
    with _Bar(budget, f"{args.method} seed {args.seed} (env steps)", show, by_steps=True) as bar:
        result = train_sb3_continuous(
            algo,
            seed=args.seed,
            env_id=env_id,
            env_kwargs=effects,
            hyperparams=hyperparams,
            teaching=tc.teaching_of(args),
            teacher_options=key_values(args.teacher_option, "--teacher-option") or None,
            params=CartPoleParams.from_dict(params) if params else None,
            budget_steps=budget,
            eval_every_steps=every,
            eval_episodes=tc.SELECTION_EPISODES,
            eval_seed=tc.SELECTION_SEED,
            callback=bar,
        )
    if result.failed:
        raise TrainingDiverged(f"{args.method} seed {args.seed}: {result.failed} (nothing saved)")
    extra = {"command": "cartpole-lab " + " ".join(sys.argv[1:]) if sys.argv else None}
    with staged_dir(out, replace=True) as staged:
        save_sb3_model(result, staged, extra=extra)
    summary = {"method": args.method, "seed": args.seed, "out": str(out), **result.summary()}
    prefill = result.config["teaching"]["prefill_steps"] if "teaching" in result.config else 0
    summary["env_steps"] = total = prefill + int(result.model.num_timesteps)  # the unfinished episode too
    summary["checkpoints"] = saved = checkpoints(result)
    end = result.evaluations[-1] if result.evaluations else None
    if end is not None and end.env_steps == total:  # train_sb3 judged the last checkpoint at the end
        saved["last"] = {"env_steps": total, "judged": _judged(end)}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"{args.method} seed {args.seed}: {summary['env_steps']:,} env steps "
        f"({summary['teacher_steps']:,} by the teacher) in {summary['episodes']} episodes, "
        f"{result.wall_seconds:.0f} s; saved to {out}"
    )
    for line in checkpoint_lines(summary["checkpoints"], out):
        print("  " + line)
    return 0
