"""``cartpole-lab fake-rig --pty``: a simulated rig behind a pseudo-terminal."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from cartpole_lab.cli import non_negative_int, raise_for_signal
from cartpole_lab.cli.loop_cmd import sim_plant_options
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.rig import FakeRig, LinkFaults, SimulatedPlant, open_pty
from cartpole_lab.rig.avr import DEFAULT_BAUD, cached_simavr_build
from cartpole_lab.rig.firmware import HOST_PARAMS, cached_host_rig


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
    p.add_argument(
        "--no-realtime",
        action="store_true",
        help="lock-step: one period of simulated time per command (default: the rig's physics runs on "
        "the wall clock, the last force acting between commands)",
    )
    p.add_argument(
        "--watchdog",
        type=float,
        metavar="S",
        help="zero force and fault after S s without a command (default: 5 periods, at least 50 ms; "
        "0: none; lock-step: none)",
    )
    p.add_argument(
        "--end-stop",
        type=float,
        metavar="M",
        help="end stops at +-M m: a cart that reaches one crashes (a logged error, counted in the exit "
        "summary), stops dead there, the pole keeps its motion (default: none, the track is unbounded)",
    )
    p.add_argument(
        "--firmware",
        action="store_true",
        help="run the reference firmware's host build (firmware/, compiled once with the system C "
        "compiler and cached) instead of the Python rig: the same protocol, limit switches at +-2.4 m, "
        "SIGUSR1/SIGUSR2 press and release the e-stop; takes --rate, --watchdog and the physical "
        "--param names only",
    )
    p.add_argument(
        "--simavr",
        action="store_true",
        help="run the reference firmware's ATmega328P build in simavr (an Arduino Uno at 16 MHz with "
        "the cart-pole model in its firmware, its UART on the pty at --baud; built once with avr-gcc "
        "and cached; docs/hardware.md): SIGUSR1/SIGUSR2 press and release the e-stop; takes --baud only",
    )
    p.add_argument(
        "--baud",
        type=int,
        default=None,
        metavar="B",
        help="--simavr: the firmware's line speed (250000; refused when 16 MHz cannot make it within 2%%)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Open the pty, print its path, serve until SIGINT/SIGTERM."""
    import math
    import os

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ConfigError(f"--rate: expected a positive number, got {args.rate!r}")
    if args.watchdog is not None and not (math.isfinite(args.watchdog) and args.watchdog >= 0):
        raise ConfigError(f"--watchdog: expected a non-negative number of seconds, got {args.watchdog!r}")
    if args.end_stop is not None and not (math.isfinite(args.end_stop) and args.end_stop > 0):
        raise ConfigError(f"--end-stop: expected a positive number of metres, got {args.end_stop!r}")
    if args.simavr:
        if args.end_stop is not None:
            raise ConfigError(
                "--end-stop: not available with --simavr (the simulated Uno's plant runs inside its firmware)"
            )
        return _run_simavr(args)
    if args.baud is not None:
        raise ConfigError("--baud sets the simulated Uno's line speed: it needs --simavr")
    if args.firmware:
        return _run_firmware(args)
    params, effects, rig_options = sim_plant_options(args.param, CartPoleParams(dt=1.0 / args.rate))
    plant = SimulatedPlant(params, effects, rig_options, seed=args.seed, realtime=not args.no_realtime)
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
    rig = FakeRig(plant, master, faults, seed=args.seed, end_stop=args.end_stop, watchdog=args.watchdog)
    try:
        rig.serve(stop)
    finally:
        os.close(master)
        os.close(slave)
    print(
        f"fake-rig: {rig.commands} commands received, {rig.steps} steps, {rig.stops} stop frames"
        + (f", {rig.crashes} end-stop crashes" if args.end_stop is not None else ""),
        file=sys.stderr,
    )
    if received:  # stopped by a signal: its exit code (130, 143)
        raise_for_signal(received[0])
    return 0


def _run_firmware(args: argparse.Namespace) -> int:
    """Build the reference firmware's host build (once, cached) and run it in place."""
    import os

    if args.end_stop is not None:
        raise ConfigError(
            "--firmware: the reference firmware's rig has limit switches at +-2.4 m (drop --end-stop)"
        )
    if args.drop_bytes or args.corrupt or args.garbage or args.silent_after is not None or args.no_realtime:
        raise ConfigError(
            "--firmware: the reference firmware has no fault injection and runs in real time "
            "(drop --drop-bytes, --corrupt, --garbage, --silent-after, --no-realtime)"
        )
    argv = ["rig_host", "--rate", repr(args.rate)]
    if args.watchdog is not None:
        argv += ["--watchdog", repr(args.watchdog)]
    for item in args.param:
        name, sep, raw = item.partition("=")
        if not sep or name not in HOST_PARAMS:
            raise ConfigError(f"--param {item!r}: the firmware's plant takes {', '.join(HOST_PARAMS)}")
        try:
            float(raw)
        except ValueError:
            raise ConfigError(f"--param {name}: expected a number, got {raw!r}") from None
        argv += ["--param", f"{name}={raw}"]
    binary = cached_host_rig()
    sys.stdout.flush()
    os.execv(binary, argv)
    return 0  # pragma: no cover - execv does not return


def _run_simavr(args: argparse.Namespace) -> int:
    """Build the ATmega328P firmware with its in-firmware plant and the simavr runner; run them in place."""
    if args.firmware or args.param or args.watchdog is not None or args.rate != 50.0:
        raise ConfigError(
            "--simavr: the simulated Uno runs the firmware's own settings (50 Hz, a 100 ms watchdog, "
            "CartPole-v1's parameters); drop --firmware, --param, --watchdog, --rate"
        )
    if args.drop_bytes or args.corrupt or args.garbage or args.silent_after is not None or args.no_realtime:
        raise ConfigError(
            "--simavr: the simulated Uno has no fault injection and runs in real time "
            "(drop --drop-bytes, --corrupt, --garbage, --silent-after, --no-realtime)"
        )
    runner, elf = cached_simavr_build(DEFAULT_BAUD if args.baud is None else args.baud)
    sys.stdout.flush()
    os.execv(runner, [str(runner), str(elf)])
    return 0  # pragma: no cover - execv does not return
