"""``cartpole-lab compare POLICY [POLICY ...]``: policies side by side, live or recorded to a file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from cartpole_lab.cli import add_params_arguments, key_values, non_negative_int, params_from_args
from cartpole_lab.cli.safety_args import add_safety_arguments, safety_from_args
from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive import CompareSession, record, save_frames
from cartpole_lab.interactive.panels import check_panel_size
from cartpole_lab.interactive.pushes import coerce_pushes
from cartpole_lab.interactive.recording import DEFAULT_DURATION, frame_stride
from cartpole_lab.interactive.window import HINT, CompareWindow
from cartpole_lab.outputs import check_target, path_argument, staged_file

ENV_HELP = "environment: balance (default), swingup, balance-continuous, swingup-continuous"


MIN_FPS, MAX_FPS = 0.1, 240.0
"""Frame rates a recording may have, frames per second."""


def _fps(text: str) -> float:
    """``--fps``: a finite frame rate within :data:`MIN_FPS` and :data:`MAX_FPS`."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of frames per second, got {text!r}") from None
    if not MIN_FPS <= value <= MAX_FPS:  # also refuses nan and inf
        raise argparse.ArgumentTypeError(f"expected {MIN_FPS:g} to {MAX_FPS:g} frames per second, got {text}")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``compare`` sub-command."""

    p = sub.add_parser(
        "compare",
        help="watch policies side by side and push them (or record a GIF / MP4)",
        description="Run policies side by side from the same initial state, with the same pushes. "
        "Live keys: left/right push every cart, space pauses, r resets all to a new shared start, "
        "1-9 or a click reset one panel, n toggles sensor noise, +/- change the speed, q quits. "
        "With --save, run headless and record the panels instead.",
    )
    p.add_argument(
        "policies", nargs="+", metavar="POLICY", help="policy names (lqr, ...) or saved model paths"
    )
    p.add_argument("--env", default="balance", help=ENV_HELP)
    p.add_argument(
        "--env-arg",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="another keyword of every panel's environment, VALUE as JSON or text, e.g. x_limit=1.0 "
        "(the short track; the filter of --safety keeps it) or actuator_latency=2 (repeatable)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the shared initial state (0)")
    p.add_argument(
        "--noise",
        metavar="STD[,STD,STD,STD]",
        help="start with sensor noise of this std on x, x_dot, theta, theta_dot (one value or four); "
        "without it noise starts off ('n' switches it on at 0.02)",
    )
    p.add_argument(
        "--push",
        default="",
        metavar="T:F[,T:F...]",
        help="push schedule: at T seconds push every cart with F newtons during one step, "
        "e.g. 2.0:+20,4.0:-20",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="SECONDS",
        help="seconds of simulation (recording: 10; live: until q)",
    )
    p.add_argument(
        "--save",
        metavar="FILE",
        type=path_argument,
        help="record headless to FILE (.gif, or .mp4 with imageio-ffmpeg); an existing file needs --force",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --save file")
    p.add_argument(
        "--fps",
        type=_fps,
        default=25.0,
        help=f"frames per second of a recording (25; {MIN_FPS:g} to {MAX_FPS:g})",
    )
    p.add_argument(
        "--push-force", type=float, default=20.0, metavar="N", help="force of an arrow-key push, N (20)"
    )
    p.add_argument(
        "--speed", type=float, default=1.0, help="initial speed of the live window (1 = real time)"
    )
    p.add_argument(
        "--panel-size", default="480x320", metavar="WxH", help="size of one panel, pixels (480x320)"
    )
    p.add_argument(
        "--scope",
        nargs="?",
        type=float,
        const=10.0,
        metavar="SECONDS",
        help="under each panel, a scope: scrolling traces of x, theta and F over the last SECONDS (10), "
        "and behind --safety the force the filter removed (live and in a recording)",
    )
    add_params_arguments(p)
    add_safety_arguments(p)
    p.set_defaults(func=run)


MAX_PANELS = 16
"""Most policies side by side (one panel each)."""


def _noise(text: str | None) -> float | list[float] | None:
    if text is None:
        return None
    values = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            raise ConfigError(f"--noise: expected a number, got {item!r}") from None
        if not math.isfinite(value) or value < 0:
            raise ConfigError(f"--noise: expected a non-negative number, got {item!r}")
        values.append(value)
    if len(values) not in (1, 4):
        raise ConfigError(f"--noise {text!r}: expected one value or four (x, x_dot, theta, theta_dot)")
    return values[0] if len(values) == 1 else values


def _panel_size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        if not sep:
            raise ValueError
        return int(width), int(height)
    except ValueError:
        raise ConfigError(f"--panel-size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 480x320") from None


SESSION_OPTIONS = {"sensor_noise": "--noise", "params": "--param", "safety": "--safety"}
"""Environment keywords ``compare`` sets through a flag of its own."""


def env_options(pairs: list[str]) -> dict[str, Any]:
    """The ``--env-arg NAME=VALUE`` keywords (those with a flag of their own refused, naming it)."""
    options = key_values(pairs, "--env-arg")
    for name, flag in SESSION_OPTIONS.items():
        if name in options:
            raise ConfigError(f"--env-arg {name}: give it as {flag}")
    return options


def run(args: argparse.Namespace) -> int:
    """Open the window, or record to ``--save``; print each panel's outcome."""

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration: expected a positive number of seconds, got {args.duration!r}")
    if len(args.policies) > MAX_PANELS:
        raise ConfigError(f"at most {MAX_PANELS} policies side by side, got {len(args.policies)}")
    panel_size = check_panel_size(_panel_size(args.panel_size))
    options: dict[str, Any] = env_options(args.env_arg)
    if args.param:
        options["params"] = params_from_args(args)
    if args.save:
        if Path(args.save).suffix.lower() not in (".gif", ".mp4"):
            raise ConfigError(f"--save {args.save!r}: expected a .gif or .mp4 file name")
        check_target(args.save, force=args.force, flag="--save")
    end = DEFAULT_DURATION if args.save and args.duration is None else args.duration
    late = [p for p in coerce_pushes(args.push) if end is not None and p.time >= end]
    if late:
        raise ConfigError(
            f"--push at {late[0].time:g} s: after the end of the {end:g} s simulation (set --duration)"
        )
    safety = safety_from_args(args)
    if safety is not None and safety["filter"] == "none":
        safety = None
    if safety is not None and 2 * len(args.policies) > MAX_PANELS:
        raise ConfigError(f"--safety shows each policy twice: at most {MAX_PANELS // 2} policies")
    session = CompareSession(
        args.policies,
        args.env,
        seed=args.seed,
        noise=_noise(args.noise),
        pushes=args.push,
        safety=safety,
        scope=args.scope,
        **options,
    )
    try:
        if args.save:
            duration = DEFAULT_DURATION if args.duration is None else args.duration
            frames = record(session, duration=duration, fps=args.fps, panel_size=panel_size)
            fps = session.rate / frame_stride(session.rate, args.fps)
            with staged_file(args.save) as staged:  # no 0-byte or partial file on a failure
                try:
                    save_frames(staged, frames, fps)
                except ConfigError as exc:
                    raise ConfigError(str(exc).replace(str(staged), args.save)) from None
            path = Path(args.save)
            height, width = frames[0].shape[:2]
            print(f"saved {len(frames)} frames ({width}x{height}, {fps:g} fps) of {duration:g} s to {path}")
        else:
            import pygame

            try:
                window = CompareWindow(
                    session, push_force=args.push_force, speed=args.speed, panel_size=panel_size
                )
            except pygame.error as exc:
                print(
                    f"cartpole-lab: error: cannot open a window ({exc}); record with --save", file=sys.stderr
                )
                return 2
            print(f"keys: {HINT}")
            try:
                max_steps = None if args.duration is None else round(args.duration * session.rate)
                window.run(max_steps=max_steps)
            finally:
                window.close()
        for item in session.summary():
            changed = f", {item['interventions']} actions changed" if "interventions" in item else ""
            print(
                f"{item['name']}: {item['status']} after {item['steps']} steps, "
                f"return {item['return']:.2f}{changed}"
            )
    finally:
        session.close()
    return 0
