"""The ``cartpole-lab`` command line: the only part of the package that prints.

Each sub-command lives in its own module with ``register(subparsers)`` that adds its parser and
sets ``func(args) -> int``. Errors the user can fix (unknown policy, bad number, bad file) exit
with code 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from cartpole_lab.cli import (
    compare_cmd,
    evaluate_cmd,
    export_cmd,
    fake_rig_cmd,
    linearize_cmd,
    loop_cmd,
    policies_cmd,
    report_cmd,
    roa_cmd,
    robustness_cmd,
    study_cmd,
    sysid_cmd,
    train_cmd,
)

SUBCOMMANDS = (
    linearize_cmd,
    policies_cmd,
    evaluate_cmd,
    roa_cmd,
    robustness_cmd,
    compare_cmd,
    study_cmd,
    report_cmd,
    train_cmd,
    export_cmd,
    loop_cmd,
    fake_rig_cmd,
    sysid_cmd,
)
"""Modules that contribute a sub-command, in the order of ``--help``."""


class UsageError(Exception):
    """A mistake in the command line or its inputs: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    from cartpole_lab import __version__

    parser = _Parser(
        prog="cartpole-lab",
        description="Classical control and reinforcement learning on one cart-pole model.",
    )
    parser.add_argument("--version", action="version", version=f"cartpole-lab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    from cartpole_lab.policies import PolicyLoadError, UnknownPolicyError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    except (UnknownPolicyError, PolicyLoadError, ValueError, FileNotFoundError) as exc:
        print(f"cartpole-lab: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cartpole-lab: interrupted", file=sys.stderr)
        return 130


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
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
    from cartpole_lab.model.params import CartPoleParams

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
