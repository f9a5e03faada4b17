"""``cartpole-lab robustness POLICY``: success rates under model mismatch, sensor noise and pushes."""

from __future__ import annotations

import argparse
import json

from cartpole_lab.analysis import robustness
from cartpole_lab.cli import episode_count, non_negative_int, parse_forces
from cartpole_lab.policies import load_policy

NOISE_LEVELS = (0.0, 5.0, 10.0, 20.0, 30.0, 50.0)
PUSHES = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``robustness`` sub-command."""

    p = sub.add_parser(
        "robustness", help="success rates when the plant differs from the model, with noise, pushes"
    )
    p.add_argument("policy", help="a controller name (lqr, pid, energy-lqr, ...) or a saved model path")
    p.add_argument(
        "--task",
        choices=("balance", "swingup"),
        default="balance",
        help="balance (CartPole-v1 criteria) or swingup",
    )
    p.add_argument("--action", choices=("discrete", "continuous"), default="discrete", help="action kind")
    p.add_argument("--forces", default=None, help="discrete task's forces, comma-separated")
    p.add_argument("--episodes", type=episode_count, default=100, help="starts per condition (100)")
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the starts, plants and noise (0)"
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweeps and print them."""
    import numpy as np

    forces = parse_forces(args.forces) if args.forces is not None else None
    policy = load_policy(args.policy, action=args.action, forces=forces)
    rng = np.random.default_rng(args.seed)
    if args.task == "balance":
        criteria: robustness.Criteria = robustness.BALANCE_CRITERIA
        starts = robustness.balance_starts(args.episodes, rng)
        push_step = 100
    else:
        criteria = robustness.SwingUpCriteria()
        starts = robustness.hanging_starts(args.episodes, rng)
        push_step = 600
    decode = {"action": args.action, "forces": forces}
    mismatch = robustness.mismatch_sweep(policy, starts, criteria, **decode)
    joint = robustness.random_mismatch(policy, starts, criteria, rng, **decode)
    noise = robustness.noise_sweep(policy, starts, criteria, NOISE_LEVELS, rng, **decode)
    pushes = robustness.push_sweep(policy, starts, criteria, PUSHES, at_step=push_step, **decode)
    out = {
        "policy": args.policy,
        "action": args.action,
        "task": args.task,
        "episodes": args.episodes,
        "seed": args.seed,
        "criteria": criteria.__dict__,
        "mismatch_factors": list(robustness.DEFAULT_FACTORS),
        "mismatch": {k: v.tolist() for k, v in mismatch.items()},
        "random_mismatch_50pct": joint,
        "noise_unit_std": list(robustness.NOISE_UNIT),
        "noise_levels": list(NOISE_LEVELS),
        "noise": noise.tolist(),
        "push_impulses_Ns": list(PUSHES),
        "push_step": push_step,
        "push": pushes.tolist(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{args.policy} ({args.action}), {args.task}, {args.episodes} starts, seed {args.seed}")
    factors = "  ".join(f"{factor:g}" for factor in robustness.DEFAULT_FACTORS)
    print(f"model mismatch, one parameter scaled by: {factors}")
    for name, rates in mismatch.items():
        print(f"  {name:<17} " + "  ".join(_percent(r) for r in rates))
    print(f"  all three at random in [0.5, 1.5]: {_percent(joint)}")
    print(
        "sensor noise (x unit std 0.01 per component): "
        + "  ".join(f"{lv:g}: {_percent(r)}" for lv, r in zip(NOISE_LEVELS, noise, strict=True))
    )
    print(
        f"push on the cart at step {push_step} (N s): "
        + "  ".join(f"{i:g}: {_percent(r)}" for i, r in zip(PUSHES, pushes, strict=True))
    )
    return 0


def _percent(rate: float) -> str:
    """``0.93`` -> ``"93%"``."""
    return f"{100 * rate:.0f}%"
