"""The ``cartpole-lab`` command line: the only part of the package that prints.

Each sub-command lives in its own module with ``register(subparsers)`` that adds its parser and
sets ``func(args) -> int``. Errors the user can fix (unknown policy, bad number, bad file) exit
with code 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence

import gymnasium as gym

from cartpole_lab._version import __version__
from cartpole_lab.errors import TrainingDiverged
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.validation import InvalidValueError, finite_number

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
    "loop_cmd",
    "fake_rig_cmd",
    "sysid_cmd",
    "tune_cmd",
)
"""Modules of this package that contribute a sub-command, in the order of ``--help`` (imported by
:func:`build_parser`; each imports the helpers below from this package)."""


class UsageError(Exception):
    """A mistake in the command line or its inputs: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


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


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interruption like Ctrl-C (so every ``finally`` runs)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    The one place that turns errors into exit codes, each reported in one line: 2 for what the
    user can fix (a bad flag, file, model or environment), 1 for a failed computation (a
    diverged training, a full disk) or an internal error, 130 after Ctrl-C and 143 after SIGTERM.
    ``CARTPOLE_LAB_TRACEBACK=1`` prints the traceback of an internal error too.
    """
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return _run(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(argv: Sequence[str] | None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _check_finite(args)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except UsageError as exc:
        return _fail(str(exc), 2)
    except Terminated:
        return _fail("cartpole-lab: terminated", 143)
    except KeyboardInterrupt:
        return _fail("cartpole-lab: interrupted", 130)
    except TrainingDiverged as exc:
        return _fail(f"cartpole-lab: training failed: {exc}", 1)
    except (ValueError, gym.error.Error, OverflowError) as exc:
        return _fail(f"cartpole-lab: error: {exc}", 2)
    except MemoryError:
        return _fail("cartpole-lab: error: out of memory (ask for a smaller grid, panel or recording)", 2)
    except OSError as exc:
        user = isinstance(exc, PermissionError | FileExistsError | FileNotFoundError | NotADirectoryError
                          | IsADirectoryError)  # fmt: skip
        return _fail(f"cartpole-lab: error: {_os_message(exc)}", 2 if user else 1)
    except Exception as exc:  # a bug: still one line, the traceback on request
        if os.environ.get("CARTPOLE_LAB_TRACEBACK"):
            traceback.print_exc()
        text = " ".join(str(exc).split())
        hint = "(CARTPOLE_LAB_TRACEBACK=1 shows where)"
        return _fail(f"cartpole-lab: internal error: {type(exc).__name__}: {text} {hint}", 1)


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


def params_from_args(args: argparse.Namespace):
    """Build :class:`CartPoleParams` from ``--param`` flags (``ValueError`` names a bad one)."""

    values: dict[str, object] = {}
    for item in args.param:
        name, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--param {item!r}: expected NAME=VALUE")
        if name == "integrator":
            values[name] = raw
            continue
        try:
            values[name] = float(raw)
        except ValueError:
            raise ValueError(f"--param {name}: expected a number, got {raw!r}") from None
    return CartPoleParams.from_dict(values)
