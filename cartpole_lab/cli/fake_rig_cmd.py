"""``cartpole-lab fake-rig --pty``: a simulated rig behind a pseudo-terminal."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from cartpole_lab.cli import non_negative_int, raise_for_signal
from cartpole_lab.cli.loop_cmd import sim_plant_options
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.rig import FakeRig, LinkFaults, SimulatedPlant, open_pty


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``fake-rig`` sub-command."""

    p = sub.add_parser(
        "fake-rig",
        help="serve a simulated rig on a pseudo-terminal (prints its device path)",
        description="Serve a simulated rig behind a pseudo-terminal, speaking the serial frame of "
        "docs/hardware.md; prints the device path, then answers until interrupted. Drive it with "
        "'cartpole-lab loop POLICY --plant serial:PATH'.",
    )
    p.add_argument("--pty", action="store_true", required=True, help="serve on a new pseudo-terminal")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="the rig's step is 1 / rate s (50)")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="the simulated rig's parameters, as 'loop --param' (repeatable)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the plant and the faults (0)")
    p.add_argument(
        "--drop-bytes", type=_probability, default=0.0, metavar="P", help="lose each sent byte with P"
    )
    p.add_argument(
        "--corrupt", type=_probability, default=0.0, metavar="P", help="flip a bit of a frame with P"
    )
    p.add_argument(
        "--garbage", type=_probability, default=0.0, metavar="P", help="random bytes before a frame with P"
    )
    p.add_argument(
        "--silent-after", type=non_negative_int, metavar="N", help="stop answering after N commands"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Open the pty, print its path, serve until SIGINT/SIGTERM."""
    import math
    import os

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ConfigError(f"--rate: expected a positive number, got {args.rate!r}")
    params, effects, rig_options = sim_plant_options(args.param, CartPoleParams(dt=1.0 / args.rate))
    plant = SimulatedPlant(params, effects, rig_options, seed=args.seed)
    faults = LinkFaults(args.drop_bytes, args.corrupt, args.garbage, args.silent_after)
    master, slave, path = open_pty()
    stop = threading.Event()
    received: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        received.append(signum)
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    print(path, flush=True)
    rig = FakeRig(plant, master, faults, seed=args.seed)
    try:
        rig.serve(stop)
    finally:
        os.close(master)
        os.close(slave)
    print(
        f"fake-rig: {rig.commands} commands received, {rig.steps} steps, {rig.stops} stop frames",
        file=sys.stderr,
    )
    if received:  # stopped by a signal: its exit code (130, 143)
        raise_for_signal(received[0])
    return 0
