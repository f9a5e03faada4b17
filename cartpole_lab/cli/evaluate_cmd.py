"""``cartpole-lab eval POLICY``: statistics of a policy over seeded episodes of any environment."""

from __future__ import annotations

import argparse
import json
from typing import Any

import gymnasium as gym

from cartpole_lab import policies
from cartpole_lab.cli import (
    MAX_HISTORY,
    add_params_arguments,
    episode_count,
    history_length,
    non_negative_int,
    params_from_args,
)
from cartpole_lab.cli.safety_args import add_safety_arguments, safety_from_args, safety_line
from cartpole_lab.controllers.delay import env_designed_options
from cartpole_lab.envs.registration import resolve_env_id
from cartpole_lab.errors import ConfigError
from cartpole_lab.evaluation import evaluate
from cartpole_lab.safety.evaluate import evaluate_safety
from cartpole_lab.validation import finite_number

ENV_HELP = (
    "environment: balance, balance-continuous, swingup, swingup-continuous, or a Gymnasium id "
    "(default CartPole-v1)"
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``eval`` sub-command."""

    p = sub.add_parser(
        "eval",
        help="evaluate a policy over N seeded episodes",
        description="Evaluate a policy over N seeded episodes (episode i is reset with seed SEED+i), "
        "all run side by side in the environment's batched implementation.",
    )
    p.add_argument("policy", help="a policy name (see 'cartpole-lab policies') or a saved model path")
    p.add_argument("--episodes", type=episode_count, default=100, help="number of episodes (100)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="episode i uses seed SEED+i (0)")
    p.add_argument("--env", default="CartPole-v1", help=ENV_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--checkpoint",
        choices=("last", "best"),
        help="a saved agent's checkpoint: last (default) or best (its best greedy evaluation in training)",
    )
    add_params_arguments(p)
    add_effect_arguments(p)
    add_safety_arguments(p)
    p.set_defaults(func=run)


def add_effect_arguments(p: argparse.ArgumentParser) -> None:
    """The real-world effect flags (``--sensor-noise``, ``--actuator-latency``, ...; read by
    :func:`env_options_from_args`)."""
    g = p.add_argument_group("real-world effects (cartpole_lab environments)")
    g.add_argument(
        "--randomize",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH",
        help="draw physical parameter NAME uniformly in [LOW, HIGH] at each reset (repeatable)",
    )
    g.add_argument(
        "--sensor-noise",
        metavar="STD[,STD,STD,STD]",
        help="std of Gaussian noise on the observed x, x_dot, theta, theta_dot (one value or four)",
    )
    g.add_argument(
        "--observation-delay",
        type=history_length,
        metavar="STEPS",
        help=f"observation delay (at most {MAX_HISTORY:,})",
    )
    g.add_argument(
        "--actuator-latency",
        type=history_length,
        metavar="STEPS",
        help=f"actuator latency (at most {MAX_HISTORY:,})",
    )
    g.add_argument(
        "--randomize-latency",
        metavar="LOW:HIGH",
        help="draw the actuator latency uniformly from the integers LOW..HIGH at each reset "
        f"(<= {MAX_HISTORY:,})",
    )
    g.add_argument("--force-noise", type=float, metavar="STD", help="std of Gaussian noise on the force, N")
    g.add_argument("--force-limit", type=float, metavar="N", help="actuator saturation, N")
    g.add_argument(
        "--push",
        action="append",
        default=[],
        metavar="STEP:MAGNITUDE[:cart|pole]",
        help="a push at STEP of every episode: cart impulse in N s or pole kick in rad/s (repeatable)",
    )
    g.add_argument(
        "--random-pushes",
        metavar="RATE:MAGNITUDE[:cart|pole]",
        help="pushes at random times, RATE per second, of size MAGNITUDE and random sign",
    )
    g.add_argument(
        "--history-actions",
        type=history_length,
        metavar="K",
        help="append the last K commanded actions (force / force_mag) to the observation "
        f"(K <= {MAX_HISTORY:,})",
    )
    g.add_argument(
        "--history-observations",
        type=history_length,
        metavar="M",
        help=f"then append the previous M observations (a frame stack; M <= {MAX_HISTORY:,})",
    )
    g.add_argument(
        "--env-arg",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="any other keyword of the environment, VALUE as JSON or text, e.g. x_limit=3 (repeatable)",
    )


def _split(option: str, text: str, parts: int, optional: int = 0) -> list[str]:
    items = text.split(":")
    if not (parts - optional <= len(items) <= parts):
        raise ConfigError(
            f"{option} {text!r}: expected {parts - optional} to {parts} fields separated by ':'"
        )
    return items


def _float(option: str, text: str) -> float:
    return finite_number(text, option)


MAX_PUSH = 1e6
"""Largest push, N s or rad/s (beyond it the state overflows within a step)."""

MAX_PUSH_RATE = 1e3
"""Largest rate of random pushes, per second."""


def _bounded(option: str, text: str, limit: float) -> float:
    value = _float(option, text)
    if abs(value) > limit:
        raise ConfigError(f"{option}: expected at most {limit:g} in size, got {text!r}")
    return value


def check_pushes_in_episode(env_id: str, options: dict[str, Any]) -> None:
    """``ValueError`` for a ``--push`` at a step the episodes never reach (their time limit)."""
    limit = gym.spec(env_id).max_episode_steps
    pushes = options.get("pushes", [])
    if limit is None or not (
        isinstance(pushes, list) and all(isinstance(p, dict) and type(p.get("step")) is int for p in pushes)
    ):
        return  # (malformed pushes, e.g. --env-arg pushes=3: the environment names the problem)
    late = [p for p in pushes if not 0 <= p["step"] < limit]
    if late:
        raise ConfigError(
            f"--push at step {late[0]['step']}: outside the episodes of {env_id} (steps 0 to {limit - 1})"
        )


def env_options_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The environment keyword arguments that the effect flags declare (``ValueError`` on bad ones)."""

    options: dict[str, Any] = {}
    if args.param:
        options["params"] = params_from_args(args)
    if args.randomize:
        ranges = {}
        for item in args.randomize:
            name, sep, bounds = item.partition("=")
            if not sep:
                raise ConfigError(f"--randomize {item!r}: expected NAME=LOW:HIGH")
            low, high = _split("--randomize", bounds, 2)
            ranges[name] = (_float(f"--randomize {name}", low), _float(f"--randomize {name}", high))
        options["randomize"] = ranges
    if args.sensor_noise is not None:
        values = [_float("--sensor-noise", v) for v in args.sensor_noise.split(",")]
        options["sensor_noise"] = values[0] if len(values) == 1 else values
    effect_names = ("observation_delay", "actuator_latency", "force_noise", "force_limit")
    for name in (*effect_names, "history_actions", "history_observations"):
        value = getattr(args, name)
        if value is not None:
            options[name] = value
    if args.randomize_latency is not None:
        low, high = _split("--randomize-latency", args.randomize_latency, 2)
        try:
            options["randomize_latency"] = (int(low), int(high))
        except ValueError:
            raise ConfigError(f"--randomize-latency {args.randomize_latency!r}: expected LOW:HIGH") from None
        if max(abs(v) for v in options["randomize_latency"]) > MAX_HISTORY:
            raise ConfigError(
                f"--randomize-latency {args.randomize_latency!r}: "
                f"expected latencies of at most {MAX_HISTORY:,}"
            )
    if args.push:
        pushes = []
        for item in args.push:
            fields = _split("--push", item, 3, optional=1)
            try:
                step = int(fields[0])
            except ValueError:
                raise ConfigError(f"--push {item!r}: STEP must be an integer") from None
            push: dict[str, Any] = {"step": step, "magnitude": _bounded("--push", fields[1], MAX_PUSH)}
            if len(fields) == 3:
                push["target"] = fields[2]
            pushes.append(push)
        options["pushes"] = pushes
    if args.random_pushes is not None:
        fields = _split("--random-pushes", args.random_pushes, 3, optional=1)
        rp: dict[str, Any] = {
            "rate": _bounded("--random-pushes RATE", fields[0], MAX_PUSH_RATE),
            "magnitude": _bounded("--random-pushes MAGNITUDE", fields[1], MAX_PUSH),
        }
        if len(fields) == 3:
            rp["target"] = fields[2]
        options["random_pushes"] = rp
    for item in args.env_arg:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise ConfigError(f"--env-arg {item!r}: expected NAME=VALUE")
        try:
            options[name] = json.loads(raw)
        except (json.JSONDecodeError, RecursionError):
            options[name] = raw
    for name in STEP_OPTIONS:  # also when given by --env-arg: bounded before any env allocates them
        value = options.get(name)
        if isinstance(value, int) and not isinstance(value, bool) and not 0 <= value <= MAX_HISTORY:
            raise ConfigError(f"{name}: expected 0 to {MAX_HISTORY:,} steps, got {value:,}")
    return options


STEP_OPTIONS = ("history_actions", "history_observations", "observation_delay", "actuator_latency")
"""Environment options that are numbers of steps (each at most :data:`~cartpole_lab.cli.MAX_HISTORY`)."""


def policy_for_env(name: str, env_id: str, env_options: dict[str, Any], checkpoint: str | None = None) -> Any:
    """Load policy ``name`` adapted to the environment (:func:`cartpole_lab.policies.policy_for_env`):
    controllers get the adapter its action space needs, a trained model that does not fit it is
    refused with :class:`~cartpole_lab.policies.PolicyMismatchError`. ``checkpoint`` (``"last"`` or
    ``"best"``) picks a saved agent's checkpoint."""
    extra: dict[str, Any] = {}
    if checkpoint is not None:
        if name in policies.known_policies():
            raise ConfigError(f"--checkpoint: only for a saved agent, {name!r} is a controller")
        extra["checkpoint"] = checkpoint

    try:
        env = gym.make(env_id, **env_options)
    except TypeError as exc:
        raise ConfigError(f"--env {env_id}: unsupported option(s) for this environment ({exc})") from None
    try:
        extra = env_designed_options(name, getattr(env.unwrapped, "effects", None), extra)  # lqr-delay
        return policies.policy_for_env(name, env, params=env_options.get("params"), **extra)
    finally:
        env.close()


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the summary."""

    env_id = resolve_env_id(args.env)
    options = env_options_from_args(args)
    check_pushes_in_episode(env_id, options)
    policy = policy_for_env(args.policy, env_id, options, args.checkpoint)
    safety = safety_from_args(args)
    if safety is not None:
        return run_safety(args, policy, env_id, options, safety)
    try:
        result = evaluate(policy, env_id, episodes=args.episodes, seed=args.seed, **options)
    except TypeError as exc:
        raise ConfigError(f"--env {env_id}: unsupported option(s) for this environment ({exc})") from None
    summary = {"policy": args.policy, **result.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    line = (
        f"{args.policy} on {result.env_id}, {result.episodes} episodes from seed {args.seed}: "
        f"return mean {summary['mean_return']:.2f}, std {summary['std_return']:.2f}, "
        f"min {summary['min_return']:.2f}, max {summary['max_return']:.2f}; "
        f"{summary['terminated']} terminated, {summary['truncated']} reached the time limit"
    )
    if summary.get("mean_control_effort") is not None:
        line += f"; effort {summary['mean_control_effort']:.2f} N s"
    line += f"; max |x| {summary['max_abs_x']:.3f} m, max |theta| {summary['max_abs_theta']:.3f} rad"
    if "swingup" in result.env_id.lower().replace("-", ""):
        mean_t = summary["mean_time_to_upright"]
        line += f"; held upright in {summary['held_upright']}/{result.episodes}"
        if mean_t is not None:
            line += f" (mean {mean_t:.2f} s)"
    line += f"; {summary['steps_per_second']:,.0f} steps/s"
    print(line)
    return 0


def run_safety(
    args: argparse.Namespace, policy: Any, env_id: str, options: dict[str, Any], safety: Any
) -> int:
    """``eval --safety``: the policy behind the filter (or none), with the safety measures."""
    result = evaluate_safety(policy, env_id, args.episodes, args.seed, safety, **options)
    summary = {"policy": args.policy, **result.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"{args.policy} on {result.env_id}, {len(result.returns)} episodes from seed {args.seed}: "
        f"return mean {summary['mean_return']:.2f}, std {summary['std_return']:.2f}, "
        f"mean length {summary['mean_length']:.1f}"
    )
    print(safety_line(summary))
    return 0
