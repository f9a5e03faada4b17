"""``cartpole-lab export POLICY --format c|onnx|json --out DIR``: a policy for a lab's controller."""

from __future__ import annotations

import argparse
from typing import Any

from cartpole_lab.cli import add_params_arguments, params_from_args, parse_forces
from cartpole_lab.errors import ConfigError
from cartpole_lab.export import export_policy
from cartpole_lab.policies import known_policies


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``export`` sub-command."""

    p = sub.add_parser(
        "export",
        help="export a policy as C99, ONNX or JSON",
        description="Export a policy's explicit law from its own parameters: dependency-free C99 "
        "(cartpole_policy.h/.c), ONNX (networks only, needs the 'export' extra) or its JSON description. "
        "Exportable: lqr, lqr-continuous, pid, energy-lqr (continuous, nearest or sigma-delta discrete), "
        "hill-climbing and DDQN models.",
    )
    p.add_argument("policy", help="a policy name (see 'cartpole-lab policies') or a saved model path")
    p.add_argument("--format", required=True, choices=("c", "onnx", "json"), help="output format")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument(
        "--action",
        choices=("discrete", "continuous"),
        default="discrete",
        help="controllers: a discrete action index (default) or the force itself",
    )
    p.add_argument(
        "--forces",
        metavar="F0,F1,...",
        help="discrete controllers: the force of each action, N (default -F,+F)",
    )
    add_params_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Export and print the files written."""

    kwargs: dict[str, Any] = {}
    if args.policy in known_policies():
        kwargs["action"] = args.action
        kwargs["params"] = params_from_args(args)
        if args.forces:
            kwargs["forces"] = parse_forces(args.forces)
    elif args.action == "continuous" or args.forces or args.param:
        raise ConfigError(
            f"{args.policy}: a saved model acts on the discrete task; --action, --forces and "
            "--param apply to named controllers only"
        )
    for path in export_policy(args.policy, args.format, args.out, **kwargs):
        print(path)
    return 0
