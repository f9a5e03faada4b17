"""``cartpole-lab sysid LOG.csv``: fit the model's parameters to a logged trajectory."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from cartpole_lab.cli import add_params_arguments, params_from_args, positive_int
from cartpole_lab.controllers.lqr import LQRController
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.outputs import atomic_write_text, check_target, path_argument_path
from cartpole_lab.sysid import DEFAULT_FIT, FITTABLE, identify, read_log
from cartpole_lab.sysid.identify import CHI2_LIMIT, FORCE_SOURCES, IdentificationResult
from cartpole_lab.sysid.log import MAX_LOG_BYTES, MAX_LOG_ROWS


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sysid`` sub-command."""
    p = sub.add_parser(
        "sysid",
        help="identify the model's parameters from a loop log (multiple-shooting least squares)",
        description=(
            "Fit CartPoleParams (and the actuator's gain, lag and dead time) to a log of 'cartpole-lab "
            "loop' by multiple-shooting least squares over the model's own equations; report the "
            "estimates with standard errors and the residuals. --param sets the starting values and "
            "the parameters that are not fitted. A log must be a regular file of at most "
            f"{MAX_LOG_BYTES // 2**20} MiB and {MAX_LOG_ROWS} rows, with finite, physical samples. "
            "With --strict the exit code is 1 when the fit cannot be trusted (not converged, a "
            f"parameter not identifiable or at a bound, trimmed chi²/dof above {CHI2_LIMIT:g})."
        ),
    )
    p.add_argument("log", type=Path, help="the loop's CSV log")
    p.add_argument(
        "--fit",
        default=",".join(DEFAULT_FIT),
        help=f"comma-separated parameters to fit, of {', '.join(FITTABLE)} (default {','.join(DEFAULT_FIT)})",
    )
    p.add_argument("--segment", type=positive_int, default=50, help="steps per shooting segment (50)")
    p.add_argument(
        "--noise",
        default=None,
        metavar="STD,STD,STD,STD",
        help="sensor noise of x, x_dot, theta, theta_dot (default: estimated from the residuals)",
    )
    p.add_argument("--actuator-gain", type=float, default=1.0, help="actuator gain: start or fixed value (1)")
    p.add_argument(
        "--actuator-lag", type=float, default=0.0, help="actuator time constant, s: start or fixed (0)"
    )
    p.add_argument(
        "--actuator-delay",
        type=float,
        default=0.0,
        help="actuator dead time, s: fixed value (0; fit it with --fit ...,actuator_delay)",
    )
    p.add_argument(
        "--max-delay", type=float, default=0.2, help="longest dead time the delay scan tries, s (0.2)"
    )
    p.add_argument(
        "--force-source",
        choices=FORCE_SOURCES,
        default="auto",
        help="what drives the model: the logged applied force where it carries information (auto), "
        "the applied force, or the command as a serial rig logs it (through the actuator model)",
    )
    p.add_argument(
        "--no-continuation",
        action="store_true",
        help="fit on segments of --segment steps only (no short-segment stages first)",
    )
    p.add_argument("--strict", action="store_true", help="exit 1 when the fit cannot meet its own error bars")
    p.add_argument(
        "--out",
        type=path_argument_path,
        default=None,
        help="write the identified CartPoleParams as JSON here (an existing file needs --force)",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.add_argument("--redesign", choices=("lqr",), default=None, help="print the gains designed on the fit")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    add_params_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Read the log, fit, print the report."""
    if args.out is not None:
        check_target(args.out, force=args.force, flag="--out")
    initial = params_from_args(args)
    fit = [name.strip() for name in args.fit.split(",") if name.strip()]
    noise = None
    if args.noise is not None:
        try:
            noise = [float(v) for v in args.noise.split(",")]
        except ValueError:
            raise ConfigError(f"--noise: expected 4 comma-separated numbers, got {args.noise!r}") from None
    if args.out is not None and (str(args.out) == "" or args.out.is_dir()):
        raise ConfigError(f"--out {str(args.out)!r}: expected a file name")
    for option, value in (("--actuator-gain", args.actuator_gain), ("--max-delay", args.max_delay)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{option}: expected a positive number, got {value!r}")
    log = read_log(args.log)
    result = identify(
        log,
        fit,
        initial=initial,
        actuator_gain=args.actuator_gain,
        actuator_lag=args.actuator_lag,
        actuator_delay=args.actuator_delay,
        segment=args.segment,
        noise_std=noise,
        max_delay=args.max_delay,
        continuation=not args.no_continuation,
        force_source=args.force_source,
    )
    out = result.to_dict()
    out["log"] = str(args.log)
    if args.redesign == "lqr":
        out["lqr"] = _lqr_gains(initial.replace(dt=result.base.dt), result.to_params())
    if args.out is not None:
        text = json.dumps(result.to_params().to_dict(), indent=2, allow_nan=False) + "\n"
        atomic_write_text(args.out, text)
    code = 1 if args.strict and not result.trustworthy else 0
    if args.json:
        print(json.dumps(out, indent=2, allow_nan=False))
        return code
    _print(result, out, args)
    return code


def _lqr_gains(nominal: CartPoleParams, identified: CartPoleParams) -> dict[str, list[float]]:
    k_nom = LQRController(nominal).K[0]
    k_fit = LQRController(identified).K[0]
    return {"K_nominal": k_nom.tolist(), "K_identified": k_fit.tolist()}


def _print(result: IdentificationResult, out: dict[str, Any], args: argparse.Namespace) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(
        title=f"system identification: {args.log} ({result.n_samples} steps, dt {result.base.dt:g} s)"
    )
    for col in ("parameter", "initial", "estimate", "std", "rel. std", "identifiable"):
        table.add_column(col, justify="left" if col == "parameter" else "right")
    for e in result.estimates.values():
        std = f"{e.std:.3g}" if e.std != float("inf") else "inf"
        rel = f"{100 * e.rel_std:.2f}%" if e.rel_std != float("inf") else "-"
        verdict = "NO (at a bound)" if e.at_bound else "yes" if e.identifiable else "NO"
        table.add_row(e.name, f"{e.initial:.6g}", f"{e.value:.6g}", std, rel, verdict)
    console.print(table)
    for combo in result.null_directions:
        terms = " ".join(f"{w:+.2f}·{n}" for n, w in combo.items())
        console.print(f"[bold red]not identifiable[/]: the data do not determine the combination {terms}")
    rms = ", ".join(f"{k} {v:.3g}" for k, v in out["residuals"]["rms"].items())
    noise = ", ".join(f"{k} {v:.3g}" for k, v in out["residuals"]["noise_std"].items())
    console.print(
        f"residual RMS: {rms}   chi²/dof {result.chi2_dof:.3f} (trimmed {result.chi2_trimmed:.3f})   "
        f"model driven by the {result.force_source} force"
    )
    origin = "estimated from the residuals' differences" if result.noise_estimated else "given"
    console.print(f"sensor noise ({origin}): {noise}")
    if result.delay_profile:
        ranked = sorted(result.delay_profile.items(), key=lambda kv: kv[1])[:3]
        text = ", ".join(f"{d} steps {v:.3g}" for d, v in ranked)
        console.print(f"delay scan (residual relative to the best): {text}")
    kept = [s for s in result.stages if s.get("kept", True)]
    console.print(
        "continuation: "
        + " -> ".join(f"{s['segment']}{'' if s.get('kept', True) else ' (rejected)'}" for s in result.stages)
        + f" steps per segment; result of {kept[-1]['segment'] if kept else result.segment}"
    )
    for problem in result.problems:
        console.print(f"[bold red]not trustworthy[/]: {problem}")
    if result.actuator_rms is not None:
        console.print(f"actuator fit to the logged applied force: residual RMS {result.actuator_rms:.3g} N")
    if args.out is not None:
        console.print(f"identified parameters written to {args.out}")
    if "lqr" in out:
        console.print(f"LQR K on the nominal model:    {_gain_text(out['lqr']['K_nominal'])}")
        console.print(
            f"LQR K on the identified model: {_gain_text(out['lqr']['K_identified'])}   (force = -K s)"
        )


def _gain_text(gain: list[float]) -> str:
    """``[k1, k2, k3, k4]`` with four decimals."""
    return "[" + ", ".join(f"{k:.4f}" for k in gain) + "]"
