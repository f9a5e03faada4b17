"""``cartpole-lab linearize``: the linear model, the LQR gain and the closed-loop poles."""

from __future__ import annotations

import argparse
import json

import numpy as np

from cartpole_lab.cli import add_params_arguments, params_from_args
from cartpole_lab.controllers.lqr import LQRController
from cartpole_lab.model.linearize import HANGING, UPRIGHT, linearize


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``linearize`` sub-command."""

    p = sub.add_parser("linearize", help="print A, B, the LQR gain K and the closed-loop poles")
    p.add_argument("--at", choices=("upright", "hanging"), default="upright", help="equilibrium")
    p.add_argument("--discrete", action="store_true", help="discrete-time model of one integrator step at dt")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    add_params_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Compute and print the linearization."""

    params = params_from_args(args)
    point = UPRIGHT if args.at == "upright" else HANGING
    sys_ = linearize(params, point, dt=params.dt if args.discrete else None)
    lqr = LQRController(params, discrete=args.discrete)
    open_loop = np.linalg.eigvals(sys_.A)
    out = {
        "params": params.to_dict(),
        "at": args.at,
        "time": "discrete" if args.discrete else "continuous",
        "A": sys_.A.tolist(),
        "B": sys_.B[:, 0].tolist(),
        "open_loop_poles": [[float(z.real), float(z.imag)] for z in open_loop],
        "lqr": {
            "Q": np.diag(lqr.Q).tolist(),
            "R": float(lqr.R[0, 0]),
            "K": lqr.K[0].tolist(),
            "closed_loop_poles": [[float(z.real), float(z.imag)] for z in lqr.poles],
            "P": lqr.P.tolist(),
        },
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    names = ["x", "x_dot", "theta", "theta_dot"]
    console = Console()
    title = f"{out['time']}-time linearization at {args.at}"
    table = Table(title=title)
    table.add_column("row")
    for n in names:
        table.add_column(f"A[:, {n}]", justify="right")
    table.add_column("B", justify="right")
    for i, n in enumerate(names):
        table.add_row(n, *(f"{v + 0.0:.5f}" for v in sys_.A[i]), f"{sys_.B[i, 0] + 0.0:.5f}")
    console.print(table)
    console.print("open-loop poles:  " + ", ".join(_fmt(z) for z in open_loop))
    weights = ", ".join(f"{v:g}" for v in np.diag(lqr.Q))
    design = "dlqr" if args.discrete else "lqr"
    console.print(f"LQR ({design}) Q = diag({weights}), R = {lqr.R[0, 0]:g}")
    console.print("K = [" + ", ".join(f"{k:.4f}" for k in lqr.K[0]) + "]   (force = -K s)")
    console.print("closed-loop poles: " + ", ".join(_fmt(z) for z in lqr.poles))
    return 0


def _fmt(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4f}" if abs(z.imag) < 1e-12 else f"{z.real:.4f}{z.imag:+.4f}j"
