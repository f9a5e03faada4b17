"""The ``cartpole-lab`` command line: the only part of the package that prints.

Each sub-command lives in its own module with ``register(subparsers)`` that adds its parser and
sets ``func(args) -> int``. :func:`main` is the one place that turns exceptions into exit codes
(see its docstring and docs/cli.md): the project's user errors
(:class:`cartpole_lab.errors.UserError`) exit 2 with a one-line message, anything unexpected exits
1 as an internal error, and ``--debug`` (before or after the sub-command) shows the traceback.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import errno
import importlib
import json
import math
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import gymnasium as gym
from pydantic import ValidationError

from cartpole_lab._version import __version__
from cartpole_lab.errors import ConfigError, TrainingDiverged, UserError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.validation import InvalidValueError, finite_number, validation_messages

SUBCOMMANDS = (
    "linearize_cmd",
    "policies_cmd",
    "evaluate_cmd",
    "roa_cmd",
    "robustness_cmd",
    "compare_cmd",
    "study_cmd",
    "report_cmd",
    "train_cmd",
    "export_cmd",
    "onboard_cmd",
    "loop_cmd",
    "fake_rig_cmd",
    "sysid_cmd",
    "plot_cmd",
    "tune_cmd",
)
"""Modules of this package that contribute a sub-command, in the order of ``--help`` (imported by
:func:`build_parser`; each imports the helpers below from this package)."""

DEBUG_HINT = "(rerun with --debug for the traceback)"
"""The end of an internal error's one-line message."""


USER_OS_ERRORS = (PermissionError, FileExistsError, FileNotFoundError, NotADirectoryError, IsADirectoryError)
"""File-system errors about a path the user named (exit code 2; any other ``OSError`` exits 1)."""


class UsageError(UserError):
    """A mistake in the command line or its inputs: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """The parser of the command and of each sub-command: every one of them accepts ``--debug``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="on an error, show the full traceback (before or after the command)",
        )

    def error(self, message: str) -> None:  # type: ignore[override]
        # argparse names a type by its function: an anonymous one would read "invalid <lambda> value"
        raise UsageError(f"{self.prog}: {message.replace('invalid <lambda> value', 'invalid value')}")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    parser = _Parser(
        prog="cartpole-lab",
        description="Classical control and reinforcement learning on one cart-pole model.",
    )
    parser.add_argument("--version", action="version", version=f"cartpole-lab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


SIGNAL_EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""The exit code after each stop signal (128 + its number, as a shell reports a process it killed)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interruption like Ctrl-C (so every ``finally`` runs)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def raise_for_signal(signum: int) -> None:
    """Raise the interruption of stop signal ``signum`` (SIGTERM: :class:`Terminated`, else
    ``KeyboardInterrupt``): for a command whose own handlers only recorded the signal (to stop
    cleanly first), so that :func:`main` exits with its code of :data:`SIGNAL_EXIT_CODES`."""
    if signum == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt()


DEPRECATED_NAME = r".* is deprecated: use "
"""The message of :class:`cartpole_lab.agents.flat_names.DeprecatedNameWarning`, shown by the CLI."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    The one place that turns errors into exit codes, each reported in one line:

    - 2: a mistake the user can fix: the project's :class:`~cartpole_lab.errors.UserError`
      classes (a bad flag, value, name, study file or model file), a pydantic validation error
      (a bad value of a configuration), an environment id Gymnasium refuses, and a file-system
      error about a path the user named (missing, existing, not a directory, no permission);
    - 2 also for a request larger than the machine's memory (``MemoryError``, a library's failed
      allocation): the user asked for too much;
    - 1: a failed computation (a diverged training, a full disk, a worker process that died) or an internal
      error (any other exception: ``internal error: TYPE: message``, with a hint to rerun with
      ``--debug``);
    - 130 after Ctrl-C (SIGINT) and 143 after SIGTERM (:data:`SIGNAL_EXIT_CODES`): each
      raises an interruption that unwinds the command (its ``finally`` clauses run); a command
      that stops on its own first re-raises it with :func:`raise_for_signal`.

    ``--debug`` (anywhere on the command line) prints the traceback of any error before its line.

    Run as the program (``argv`` not given), a stop signal ends the process as soon as the
    command has unwound and the ``atexit`` handlers have run: the interpreter's own teardown
    (collecting a training's objects) would take seconds more (:func:`_exit_now`).
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with warnings.catch_warnings():
            if not sys.warnoptions:  # a flat config name's deprecation is for the user to see
                warnings.filterwarnings("default", message=DEPRECATED_NAME, category=DeprecationWarning)
            code = _run(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if argv is None and code in SIGNAL_EXIT_CODES.values():
        _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """Flush the output, run the ``atexit`` handlers (worker pools, temporary files), and exit
    with ``code`` without the interpreter's teardown."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    atexit._run_exitfuncs()
    os._exit(code)


def _run(argv: Sequence[str] | None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in words  # until the command line is parsed (an error while building the parser)
    try:
        parser = build_parser()
        args = parser.parse_args(words)
        debug = bool(getattr(args, "debug", False))
        _check_finite(args)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except Terminated:
        return _fail("cartpole-lab: terminated", SIGNAL_EXIT_CODES[signal.SIGTERM])
    except KeyboardInterrupt:
        return _fail("cartpole-lab: interrupted", SIGNAL_EXIT_CODES[signal.SIGINT])
    except Exception as exc:  # reported by _report: one line, the traceback with --debug
        if debug:
            traceback.print_exc()
        return _report(exc)


def _report(exc: Exception) -> int:
    """The one-line message and the exit code of an error (see :func:`main`)."""
    if isinstance(exc, TrainingDiverged):
        return _fail(f"cartpole-lab: training failed: {exc}", 1)
    if isinstance(exc, ValidationError):
        return _fail(f"cartpole-lab: error: {_validation_message(exc)}", 2)
    if isinstance(exc, UserError | gym.error.Error):
        return _fail(f"cartpole-lab: error: {exc}", 2)
    if isinstance(exc, MemoryError) or _is_allocation_failure(exc):
        return _fail(
            "cartpole-lab: error: out of memory: the command asked for more memory than this machine "
            "has (ask for fewer episodes, a smaller grid, network, panel or recording)",
            2,
        )
    if isinstance(exc, EOFError | BrokenProcessPool):
        return _fail(
            "cartpole-lab: error: a worker process died before it answered (killed, or out of memory?): "
            f"{type(exc).__name__}; rerun the same command to resume",
            1,
        )
    if isinstance(exc, OSError):
        return _fail(f"cartpole-lab: error: {_os_message(exc)}", 2 if isinstance(exc, USER_OS_ERRORS) else 1)
    text = " ".join(str(exc).split())
    return _fail(f"cartpole-lab: internal error: {type(exc).__name__}: {text} {DEBUG_HINT}", 1)


def _is_allocation_failure(exc: Exception) -> bool:
    """Whether ``exc`` is a failed allocation that its library reports in its own words (torch's
    ``RuntimeError: ... can't allocate memory``, an ``OSError`` ENOMEM)."""
    if isinstance(exc, OSError) and exc.errno == errno.ENOMEM:
        return True
    text = str(exc).lower()
    return isinstance(exc, RuntimeError) and ("can't allocate memory" in text or "out of memory" in text)


def _validation_message(exc: ValidationError) -> str:
    """``TITLE: path: expected ..., got ...; ...`` for a pydantic error (one line)."""
    problems = "; ".join(validation_messages(exc))
    return f"{exc.title}: {problems}" if exc.title else problems


def _fail(message: str, code: int) -> int:
    print(message, file=sys.stderr)
    return code


def _os_message(exc: OSError) -> str:
    if exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror.lower()}"
    return " ".join(str(exc).split())


def _check_finite(args: argparse.Namespace) -> None:
    """Every number of the command line must be finite (``--lr inf``, ``--fps nan`` are refused),
    as :func:`cartpole_lab.validation.finite_number` says."""
    for name, value in vars(args).items():
        for number in value if isinstance(value, list | tuple) else [value]:
            if isinstance(number, float):
                try:
                    finite_number(number, f"--{name.replace('_', '-')}")
                except InvalidValueError as exc:
                    raise UsageError(f"cartpole-lab: {exc}") from None


def key_values(pairs: list[str], flag: str) -> dict[str, Any]:
    """``KEY=VALUE`` pairs of a repeatable ``flag``; values are JSON (numbers, true/false) or else
    plain strings (``--teacher-option``, ``--shaping-option``, ``--safety-option``)."""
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


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


MAX_EPISODES = 1_000_000
"""Most episodes one command runs side by side (each is a row of a vector env)."""


def episode_count(text: str) -> int:
    """argparse type: a number of parallel episodes, 1 to :data:`MAX_EPISODES`."""
    value = positive_int(text)
    if value > MAX_EPISODES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_EPISODES:,} episodes, got {text!r}")
    return value


MAX_HISTORY = 1_000
"""Longest action or observation history (``--history-actions``, ``--history-observations``)."""

MAX_FORCE = 1e6
"""Largest force of a discrete task's ``--forces``, N."""


def history_length(text: str) -> int:
    """argparse type: a history length, 0 to :data:`MAX_HISTORY` (checked before any env is made)."""
    value = non_negative_int(text)
    if value > MAX_HISTORY:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_HISTORY:,} steps of history, got {text!r}")
    return value


def parse_forces(text: str, option: str = "--forces") -> tuple[float, ...]:
    """A discrete task's forces ``"F0,F1,..."``: at least two, finite, distinct, at most
    :data:`MAX_FORCE` in size (a :class:`~cartpole_lab.errors.ConfigError` naming ``option`` otherwise)."""
    try:
        forces = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    if len(forces) < 2:
        raise ConfigError(f"{option}: expected at least two forces (one per action), got {text!r}")
    if not all(math.isfinite(f) and abs(f) <= MAX_FORCE for f in forces):
        raise ConfigError(f"{option}: expected finite forces of at most {MAX_FORCE:g} N, got {text!r}")
    if len(set(forces)) != len(forces):
        raise ConfigError(f"{option}: expected distinct forces (each action its own), got {text!r}")
    return forces


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def add_params_arguments(parser: argparse.ArgumentParser) -> None:
    """``--param NAME=VALUE`` (repeatable) for the physical parameters."""
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="physical parameter of the model, e.g. --param pole_mass=0.2 (repeatable)",
    )


def params_from_args(args: argparse.Namespace) -> CartPoleParams:
    """Build :class:`CartPoleParams` from ``--param`` flags (a ``ConfigError`` names a bad one)."""

    values: dict[str, object] = {}
    for item in args.param:
        name, sep, raw = item.partition("=")
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        if name == "integrator":
            values[name] = raw
            continue
        try:
            values[name] = float(raw)
        except ValueError:
            raise ConfigError(f"--param {name}: expected a number, got {raw!r}") from None
    return CartPoleParams.from_dict(values)
