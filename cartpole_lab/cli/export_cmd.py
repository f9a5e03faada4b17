"""``cartpole-lab export POLICY --format c|onnx|json --out DIR``: a policy for a lab's controller."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cartpole_lab.cli import add_params_arguments, params_from_args, parse_forces
from cartpole_lab.errors import ConfigError
from cartpole_lab.export import BOARDS, export_policy
from cartpole_lab.onboard import calibration_for
from cartpole_lab.outputs import check_target, path_argument, relocate, staged_dir
from cartpole_lab.policies import known_policies
from cartpole_lab.rig.estimation import make_estimator, write_estimator_c


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``export`` sub-command."""

    p = sub.add_parser(
        "export",
        help="export a policy as C99, ONNX or JSON",
        description="Export a policy's explicit law from its own parameters: dependency-free C99 "
        "(cartpole_policy.h/.c), ONNX (networks only, needs the 'export' extra) or its JSON description. "
        "Exportable: lqr, lqr-continuous, pid, energy-lqr (continuous, nearest or sigma-delta discrete), "
        "hill-climbing and DDQN models, and the deterministic actor of SB3 SAC, TD3 and PPO models "
        "trained on a continuous task.",
    )
    p.add_argument("policy", help="a policy name (see 'cartpole-lab policies') or a saved model path")
    p.add_argument("--format", required=True, choices=("c", "onnx", "json"), help="output format")
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        type=path_argument,
        help="output directory (created; a non-empty one or a saved model's needs --force)",
    )
    p.add_argument("--force", action="store_true", help="write into a non-empty --out (its files replaced)")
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
    p.add_argument(
        "--estimator",
        choices=("kalman", "diff"),
        help="c: also write cartpole_estimator.h/.c, velocities from encoder counts (docs/loop.md)",
    )
    p.add_argument(
        "--encoder",
        default="1000,572.9578",
        metavar="COUNTS_PER_M,COUNTS_PER_RAD",
        help="--estimator kalman: the encoders' resolution (1000,572.9578: 1 mm, 0.1 deg)",
    )
    p.add_argument(
        "--target",
        choices=("host", "avr"),
        default="host",
        help="c: avr puts the weights in flash (PROGMEM) and refuses a policy too large for --board "
        "(docs/onboard.md)",
    )
    p.add_argument(
        "--board",
        choices=tuple(BOARDS),
        default=None,
        help="--target avr: the board whose flash and RAM budget the policy must fit (default uno)",
    )
    p.add_argument(
        "--quantize",
        choices=("int8", "q15"),
        help="c, DDQN models: integer weights and arithmetic, int8 (per-layer scales) or q15 fixed point",
    )
    add_params_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Export and print the files written."""

    out = check_target(args.out, force=args.force, flag="--out", kind="dir")
    kwargs: dict[str, Any] = {}
    if args.policy in known_policies():
        kwargs["action"] = args.action
        kwargs["params"] = params_from_args(args)
        if args.forces:
            kwargs["forces"] = parse_forces(args.forces)
    elif args.action == "continuous" or args.forces or args.param:
        raise ConfigError(
            f"{args.policy}: a saved model acts as it was trained (discrete or continuous); --action, "
            "--forces and --param apply to named controllers only"
        )
    if args.format != "c" and (args.target != "host" or args.quantize):
        raise ConfigError(f"--target avr, --quantize: C only (--format c), not --format {args.format}")
    if args.board and args.target != "avr":
        raise ConfigError("--board: applies to --target avr")
    if args.quantize:
        kwargs["calibration"] = calibration_for(args.policy)
    if args.target == "avr":
        kwargs.update(target="avr", board=args.board or "uno")
    if args.quantize:
        kwargs["quantize"] = args.quantize
    if args.estimator and args.format != "c":
        raise ConfigError("--estimator: the estimator is exported as C (--format c)")
    estimator = None
    if args.estimator:  # the velocity estimator beside the law (cartpole_lab.rig.estimation)
        try:
            counts = [float(v) for v in args.encoder.split(",")]
        except ValueError:
            counts = []
        if len(counts) != 2 or not all(c > 0 for c in counts):
            raise ConfigError(f"--encoder {args.encoder!r}: expected two positive counts per m and per rad")
        estimator = make_estimator(args.estimator, params_from_args(args), 1 / counts[0], 1 / counts[1])
    with staged_dir(out) as staged:  # a failure leaves no partial export
        written = list(export_policy(args.policy, args.format, staged, **kwargs))
        if estimator is not None:
            written += list(write_estimator_c(staged, estimator))
    for path in written:
        print(relocate(Path(path), staged, out))
    return 0
