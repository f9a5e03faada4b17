"""The ``--safety`` flags of ``eval`` (and ``loop``): a filter between the policy and the plant."""

from __future__ import annotations

import argparse
import json
from typing import Any

from cartpole_lab.errors import ConfigError
from cartpole_lab.safety.limits import FILTER_KINDS


def add_safety_arguments(p: argparse.ArgumentParser) -> None:
    """``--safety mpsf|cbf|none`` and ``--safety-option KEY=VALUE`` (read by :func:`safety_from_args`)."""
    g = p.add_argument_group("safety filter (docs/safety.md)")
    g.add_argument(
        "--safety",
        choices=(*FILTER_KINDS, "none"),
        help="filter the policy's actions: mpsf (predictive safety filter) or cbf (control barrier "
        "function); none: no filter, but measure the violations alike",
    )
    g.add_argument(
        "--safety-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a filter setting, e.g. x_max=1.0, theta_max=0.2, slew=2, horizon=60 (repeatable; "
        "VALUE as JSON or text)",
    )


def safety_from_args(args: argparse.Namespace) -> dict[str, Any] | None:
    """The filter's declaration ``{"filter": ..., KEY: VALUE}``, or ``None`` without ``--safety``."""
    if args.safety is None:
        if args.safety_option:
            raise ConfigError("--safety-option: give --safety mpsf|cbf|none too")
        return None
    declared: dict[str, Any] = {"filter": args.safety}
    for item in args.safety_option:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--safety-option {item!r}: expected KEY=VALUE")
        try:
            declared[key] = json.loads(raw)
        except json.JSONDecodeError:
            declared[key] = raw
    return declared


def safety_line(summary: dict[str, Any]) -> str:
    """One line of the safety measures of :meth:`SafetyEvaluation.summary`."""
    v = summary["violations_per_1000"]
    line = (
        f"safety {summary['filter']}: violations per 1,000 steps track {v['track']:.2f}, "
        f"angle {v['angle']:.2f}, force {v['force']:.2f} ({summary['steps']:,} steps)"
    )
    if summary["filter"] != "none":
        trend = ", ".join(f"{r:.3f}" for r in summary["intervention_trend"])
        line += (
            f"; interventions {summary['intervention_rate']:.3f} of steps (trend by tenths: {trend}), "
            f"{summary['fallbacks']} fallbacks; filter {summary['filter_ms_median']:.3f} ms median, "
            f"{summary['filter_ms_p95']:.3f} ms p95 per call of {summary['filter_loops_per_call']:.0f} "
            f"loops, beside the loop period {summary['loop_period_ms']:.0f} ms"
        )
    return line
