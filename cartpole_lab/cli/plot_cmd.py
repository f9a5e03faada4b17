"""``cartpole-lab plot LOG.csv``: a PNG of a loop log (x, theta, F, deadline misses, link errors)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cartpole_lab.errors import ConfigError
from cartpole_lab.rig.logplot import plot_log, summary


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plot`` sub-command."""
    p = sub.add_parser(
        "plot",
        help="draw a loop log as a PNG: x, theta, F, deadline misses, link errors",
        description="Draw a log of 'cartpole-lab loop --log' (headless, matplotlib): the cart position, "
        "the pole angle, the commanded and applied force, each step's lateness with the deadline "
        "misses, and the link's error counters where the log has them.",
    )
    p.add_argument("log", type=Path, help="the loop's CSV log")
    p.add_argument("--out", type=Path, default=None, help="the PNG (default: the log's name with .png)")
    p.add_argument("--title", default=None, help="the figure's title (default: the log's path)")
    p.add_argument("--force", action="store_true", help="overwrite an existing PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Draw the figure; print where it went."""
    out = args.out if args.out is not None else args.log.with_suffix(".png")
    if str(out) == "" or out.is_dir():
        raise ConfigError(f"--out {str(out)!r}: expected a file name")
    if out.suffix.lower() != ".png":
        raise ConfigError(f"--out {out}: expected a .png file")
    if out.exists() and not args.force:
        raise ConfigError(f"--out {out}: exists (use --force to overwrite)")
    if out.resolve() == args.log.resolve():
        raise ConfigError(f"--out {out}: is the log itself")
    plot_log(args.log, out, args.title)
    s = summary(args.log)
    print(
        f"{out}: {int(s['steps'])} steps over {s['seconds']:.3g} s, {int(s['deadline_misses'])} deadline "
        f"misses, x RMS {s['x_rms_m']:.3g} m, theta RMS {s['theta_rms_deg']:.3g} deg"
    )
    return 0
