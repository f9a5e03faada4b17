"""``cartpole-lab roa POLICY``: region-of-attraction map of a balance policy (PNG + data)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from cartpole_lab.analysis.roa import SuccessCriteria, region_of_attraction
from cartpole_lab.cli import add_params_arguments, params_from_args, parse_forces, positive_int
from cartpole_lab.errors import ConfigError
from cartpole_lab.outputs import check_target, path_argument_path, relocate, staged_dir
from cartpole_lab.policies import load_policy

MAX_GRID = 1_000_000
"""Most grid points of a map (each one is a simulated episode)."""

MAX_STEPS = 100_000
"""Longest horizon of a map, steps."""

MAX_RATE = 100.0
"""Largest initial angular rate of a map, rad/s."""


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``roa`` sub-command."""

    p = sub.add_parser("roa", help="map the initial angles and rates from which a policy balances")
    p.add_argument("policy", help="a policy name (lqr, pid, mpc, ...) or a saved model path")
    p.add_argument("--action", choices=("discrete", "continuous"), default="discrete", help="action kind")
    p.add_argument("--forces", default=None, help="discrete task's forces, comma-separated (default -F,+F)")
    p.add_argument(
        "--out",
        type=path_argument_path,
        default=None,
        help="output directory (runs/roa/POLICY-ACTION); a non-empty one needs --force",
    )
    p.add_argument("--force", action="store_true", help="overwrite the files of a non-empty --out")
    p.add_argument(
        "--theta-max", type=_positive_float, default=1.0, help="grid angles in [-T, T] rad (1.0; T <= pi)"
    )
    p.add_argument(
        "--theta-dot-max",
        type=_positive_float,
        default=3.0,
        help=f"rates in [-W, W] rad/s (3.0; W <= {MAX_RATE:g})",
    )
    p.add_argument(
        "--n-theta", type=positive_int, default=81, help=f"grid angles (81; grid at most {MAX_GRID:,} points)"
    )
    p.add_argument("--n-theta-dot", type=positive_int, default=61, help="grid rates (61)")
    p.add_argument(
        "--steps", type=positive_int, default=500, help=f"horizon, steps (500; at most {MAX_STEPS:,})"
    )
    p.add_argument("--track-limit", type=_positive_float, default=2.4, help="|x| bound, m (2.4)")
    p.add_argument(
        "--fall-angle", type=_positive_float, default=90.0, help="fail if |theta| reaches this, degrees (90)"
    )
    p.add_argument(
        "--settle-angle", type=_positive_float, default=0.05, help="final |theta| bound, rad (0.05)"
    )
    add_params_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute, save and summarize the map."""
    import numpy as np

    points = args.n_theta * args.n_theta_dot
    if points > MAX_GRID:
        raise ConfigError(f"--n-theta x --n-theta-dot: at most {MAX_GRID:,} grid points, got {points:,}")
    if args.steps > MAX_STEPS:
        raise ConfigError(f"--steps: at most {MAX_STEPS:,}, got {args.steps:,}")
    if args.theta_max > math.pi:
        raise ConfigError(f"--theta-max: at most pi (every angle, once), got {args.theta_max:g}")
    if args.theta_dot_max > MAX_RATE:
        raise ConfigError(f"--theta-dot-max: at most {MAX_RATE:g} rad/s, got {args.theta_dot_max:g}")
    out = args.out or Path("runs") / "roa" / f"{Path(str(args.policy)).name}-{args.action}"
    check_target(out, force=args.force, flag="--out", kind="dir")
    params = params_from_args(args)
    forces = parse_forces(args.forces) if args.forces is not None else None
    policy = load_policy(args.policy, params=params, action=args.action, forces=forces)
    criteria = SuccessCriteria(
        steps=args.steps,
        track_limit=args.track_limit,
        fall_angle=math.radians(args.fall_angle),
        settle_angle=args.settle_angle,
    )
    roa = region_of_attraction(
        policy,
        plant=params,
        thetas=np.linspace(-args.theta_max, args.theta_max, args.n_theta),
        theta_dots=np.linspace(-args.theta_dot_max, args.theta_dot_max, args.n_theta_dot),
        criteria=criteria,
        action=args.action,
        forces=forces,
        label=f"{args.policy} ({args.action})",
    )
    with staged_dir(out) as staged:  # a failure leaves no partial map
        paths = {k: relocate(p, staged, out) for k, p in roa.save(staged).items()}
    a = roa.max_angle_at_rest()
    print(
        f"{args.policy} ({args.action}): {100 * roa.fraction:.1f}% of the grid recovered; "
        f"at rest, every angle up to {a:.3f} rad ({math.degrees(a):.1f} deg) on the grid"
    )
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
