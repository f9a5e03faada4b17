"""``cartpole-lab onboard POLICY``: the policy and the cart-pole model on a simulated Arduino Uno."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from cartpole_lab.cli import positive_int
from cartpole_lab.errors import ConfigError
from cartpole_lab.onboard import PERIOD_S, evaluate_onboard


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``onboard`` sub-command."""

    p = sub.add_parser(
        "onboard",
        help="run a policy on a simulated Arduino Uno (simavr) and time it",
        description="Export POLICY for the AVR (weights in flash), compile it with the float cart-pole "
        "model into the on-board firmware (avr-gcc -Os, ATmega328P), run it cycle-accurately in simavr "
        "at 16 MHz from CartPole-v1 start states, and print the return on board and on the Python "
        "model from the same starts, the cycles per policy call against the 20 ms period of 50 Hz, "
        "and flash and RAM. Needs avr-gcc, avr-libc, simavr and libsimavr-dev (docs/onboard.md).",
    )
    p.add_argument("policy", help="a policy name (lqr, pid, ...) or a saved DDQN / hill-climbing model")
    p.add_argument("--quantize", choices=("int8", "q15"), help="networks: integer weights and arithmetic")
    p.add_argument("--episodes", type=positive_int, default=3, help="episodes on board (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start states (default 0)")
    p.add_argument("--checkpoint", choices=("last", "best"), help="a saved model's checkpoint (default last)")
    p.add_argument("--keep", type=Path, metavar="DIR", help="keep the build (sources, ELF, stream) in DIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build, run, print the comparison."""
    if args.episodes > 255:
        raise ConfigError(f"--episodes {args.episodes}: at most 255 on board")
    kwargs = {"checkpoint": args.checkpoint} if args.checkpoint else {}
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        r = evaluate_onboard(
            args.policy,
            work_dir=work,
            quantize=args.quantize,
            episodes=args.episodes,
            seed=args.seed,
            **kwargs,
        )
    period_cycles = PERIOD_S * r.f_cpu
    print(f"{r.name} ({r.variant}) on a simulated Uno, ATmega328P at {r.f_cpu / 1e6:g} MHz")
    print(
        f"return on board: {np.mean(r.board_lengths):.1f} {r.board_lengths.tolist()}; "
        f"Python model, same starts: {np.mean(r.python_lengths):.1f} {r.python_lengths.tolist()}"
    )
    print(
        f"cycles per call: median {r.median_cycles:,.0f} ({r.median_ms:.2f} ms), worst {r.max_cycles:,} "
        f"({r.max_ms:.2f} ms) of {period_cycles:,.0f} in the 20 ms period: "
        + ("fits" if r.meets_period else "misses it")
    )
    print(
        f"flash {r.flash:,} B (the policy {r.policy_flash:,} B), RAM {r.ram:,} B static + {r.stack:,} B stack"
    )
    return 0
