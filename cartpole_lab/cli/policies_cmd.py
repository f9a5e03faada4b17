"""``cartpole-lab policies``: the names ``load_policy`` knows, with a line on each."""

from __future__ import annotations

import argparse
import json

from cartpole_lab.policies import known_policies


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``policies`` sub-command."""
    p = sub.add_parser("policies", help="list the named policies (controllers) load_policy knows")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the registered policy names."""

    known = known_policies()
    if args.json:
        print(json.dumps(known, indent=2))
        return 0
    width = max(len(n) for n in known)
    for name, description in known.items():
        print(f"{name:<{width}}  {description}")
    print("\nTrained agents load by path: cartpole-lab eval models/NAME")
    return 0
