"""``cartpole-lab train METHOD``: train an agent with a progress bar and save it under ``models/``.

Methods: ``hill-climbing``, ``ddqn``, and the report's hybrids as presets ``ddqn-hc`` (prefill 50
episodes of a hill-climbing teacher trained first with the same seed) and ``ddqn-lqr`` (prefill
50 LQR episodes). ``ddqn --prefill TEACHER`` takes any policy name or saved model as teacher.
Every hyper-parameter of :class:`DDQNConfig` / :class:`HillClimbingConfig` is a flag
(``--lr 5e-4``, ``--hidden 128,128``, ``--truncation-as-terminal``, ...).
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
import sys
from pathlib import Path
from typing import Any

METHODS = ("hill-climbing", "ddqn", "ddqn-hc", "ddqn-lqr")
_PRESET_TEACHER = {"ddqn-hc": "hill-climbing", "ddqn-lqr": "lqr"}
# Options with their own flag (not generated from the config fields).
_OWN = {"episodes", "prefill_episodes"}


def _config_classes():
    from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig

    return {"hill-climbing": HillClimbingConfig, "ddqn": DDQNConfig}


def _parser_for(name: str, default: Any, annotation: str):
    """argparse keyword arguments for a config field."""
    if isinstance(default, bool):
        return {"action": argparse.BooleanOptionalAction}
    if isinstance(default, tuple):
        return {"type": lambda text: tuple(int(x) for x in text.split(",")), "metavar": "N,N"}
    if "float" in annotation:
        return {"type": float}
    if "int" in annotation:
        return {"type": lambda text: None if text.lower() == "none" else int(text)}
    return {"type": str}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train`` sub-command."""
    from cartpole_lab.cli import add_params_arguments, non_negative_int, positive_int
    from cartpole_lab.cli.evaluate_cmd import add_effect_arguments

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
    p.add_argument("--prefill-episodes", type=non_negative_int, help="teacher episodes (50 with a teacher)")
    p.add_argument(
        "--env",
        default="cartpole_lab/Balance-v0",
        help="environment: balance, swingup, or a Gymnasium id (cartpole_lab/Balance-v0)",
    )
    add_params_arguments(p)
    add_effect_arguments(p)
    from cartpole_lab.shaping import known_shapings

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
        for f in dataclasses.fields(cls):
            if f.name in seen:
                continue
            seen.add(f.name)
            default = f.default
            kwargs = _parser_for(f.name, default, str(f.type))
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            groups[method].add_argument(
                "--" + f.name.replace("_", "-"),
                dest=f.name,
                default=argparse.SUPPRESS,
                help=f"default {shown}",
                **kwargs,
            )
    p.set_defaults(func=run)


def _config(cls, args: argparse.Namespace, method: str):
    names = {f.name for f in dataclasses.fields(cls)}
    given = {k: v for k, v in vars(args).items() if k in _config_fields_all() and k not in _OWN}
    wrong = sorted(k for k in given if k not in names)
    if wrong:
        flags = ", ".join("--" + k.replace("_", "-") for k in wrong)
        raise ValueError(f"{flags}: not an option of {method}")
    return cls(**given)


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


def _shaping_options(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs; values are JSON (numbers, true/false) or else plain strings."""
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--shaping-option: expected KEY=VALUE, got {pair!r}")
        try:
            options[key] = json.loads(text)
        except json.JSONDecodeError:
            options[key] = text
    return options


def _shaped_env_kwargs(args: argparse.Namespace, base: str, gamma: float | None) -> dict[str, Any]:
    """The training env's ``shaping=`` / ``shaping_options=`` (``{}`` without ``--shaping``)."""
    import gymnasium as gym

    from cartpole_lab.envs.registration import resolve_env_id
    from cartpole_lab.shaping import shaping_env_kwargs

    options = _shaping_options(args.shaping_option)
    if not args.shaping or args.shaping == "none":
        if options:
            raise ValueError("--shaping-option: given without --shaping")
        return {}
    if base == "hill-climbing":
        raise ValueError(
            "--shaping: hill climbing scores its candidates on the original return, a shaping would change "
            "nothing (use ddqn)"
        )
    kwargs = shaping_env_kwargs(args.shaping, options, gamma=gamma)
    try:
        gym.make(resolve_env_id(args.env), **kwargs).close()
    except TypeError:
        raise ValueError(
            f"--shaping: env {args.env!r} takes no shaping; use a cartpole_lab environment "
            "(cartpole_lab/Balance-v0 is CartPole-v1 on the shared model)"
        ) from None
    return kwargs


def _effect_env_kwargs(args: argparse.Namespace, env_id: str) -> dict[str, Any]:
    """The training env's effect and ``params`` keywords from the flags (``params`` as a dict)."""
    from cartpole_lab.cli.evaluate_cmd import env_options_from_args

    options = env_options_from_args(args)
    if "params" in options:
        options["params"] = options["params"].to_dict()  # JSON-able (the model's metadata)
    if options and not env_id.startswith("cartpole_lab/"):
        raise ValueError(f"--env {env_id}: effect and --param flags need a cartpole_lab environment")
    return options


def _teacher_actions(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The ``load_policy`` adapter keywords of the training env's action space."""
    import gymnasium as gym

    from cartpole_lab.policies import action_kwargs_for

    env = gym.make(env_id, **env_kwargs)
    try:
        return action_kwargs_for(env)
    finally:
        env.close()


def run(args: argparse.Namespace) -> int:
    """Train, save, print the summary."""
    from cartpole_lab.agents import save_model, train_hill_climbing
    from cartpole_lab.agents.config import DDQNConfig, HillClimbingConfig
    from cartpole_lab.controllers.delay import env_designed_options
    from cartpole_lab.envs.registration import resolve_env_id
    from cartpole_lab.policies import load_policy

    method = args.method
    base = "hill-climbing" if method == "hill-climbing" else "ddqn"
    teacher_name = _PRESET_TEACHER.get(method, getattr(args, "prefill", None))
    if base == "hill-climbing" and (args.prefill or args.prefill_episodes):
        raise ValueError("--prefill: hill-climbing has no replay memory to prefill")
    cls = HillClimbingConfig if base == "hill-climbing" else DDQNConfig
    cfg = _config(cls, args, method)
    if args.episodes:
        cfg = cfg.replace(episodes=args.episodes)
    env_id = resolve_env_id(args.env)
    effect_kwargs = _effect_env_kwargs(args, env_id)
    env_kwargs = {**effect_kwargs, **_shaped_env_kwargs(args, base, getattr(cfg, "gamma", None))}
    out = Path(args.out or f"models/{method}-seed{args.seed}")
    show = not args.no_progress and sys.stderr.isatty()
    extra: dict[str, Any] = {"command": "cartpole-lab " + " ".join(sys.argv[1:]) if sys.argv else None}
    if base == "hill-climbing":
        with _Bar(cfg.episodes, f"hill climbing seed {args.seed}", show) as bar:
            result = train_hill_climbing(
                cfg, seed=args.seed, env_id=env_id, env_kwargs=env_kwargs, callback=bar
            )
    else:
        from cartpole_lab.agents import train_ddqn

        teacher = None
        charged = 0
        if teacher_name:
            n = args.prefill_episodes if args.prefill_episodes is not None else 50
            cfg = cfg.replace(prefill_episodes=n)
            if teacher_name == "hill-climbing":
                hc_cfg = HillClimbingConfig()
                with _Bar(hc_cfg.episodes, f"teacher: hill climbing seed {args.seed}", show) as bar:
                    hc = train_hill_climbing(
                        hc_cfg, seed=args.seed, env_id=env_id, env_kwargs=effect_kwargs, callback=bar
                    )
                teacher, charged = hc.policy, hc.env_steps
                extra["teacher_training"] = {"method": "hill-climbing", "config": hc.config, **hc.summary()}
            else:
                # the nominal design; lqr-delay is designed on the training env's delay; the
                # adapter follows the env's actions (swing-up: -F, 0, +F)
                design = env_designed_options(teacher_name, effect_kwargs)
                teacher = load_policy(teacher_name, **_teacher_actions(env_id, effect_kwargs), **design)
        elif args.prefill_episodes:
            raise ValueError("--prefill-episodes: needs a teacher (--prefill TEACHER)")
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
