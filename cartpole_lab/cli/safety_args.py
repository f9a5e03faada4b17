"""The ``--safety`` flags of ``eval`` (and ``loop``): a filter between the policy and the plant."""

from __future__ import annotations

import argparse
from typing import Any

from cartpole_lab.cli import key_values
from cartpole_lab.errors import ConfigError
from cartpole_lab.safety.base import start_corners
from cartpole_lab.safety.envelope import Envelope, RigLimits, load_limits
from cartpole_lab.safety.factory import make_filter
from cartpole_lab.safety.limits import FILTER_KINDS, SafetyConfig


def add_safety_arguments(p: argparse.ArgumentParser) -> None:
    """``--safety mpsf|cbf|none`` and ``--safety-option KEY=VALUE`` (read by :func:`safety_from_args`)."""
    g = p.add_argument_group("safety filter (docs/safety.md)")
    g.add_argument(
        "--safety",
        choices=FILTER_KINDS,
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
    return {"filter": args.safety, **key_values(args.safety_option, "--safety-option")}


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


FILTER_TRACK_SHARE = 0.85
"""The loop's filter keeps the cart within this share of the guard line (unless ``x_max`` is given),
so that the braking guard behind it does not trip in normal operation."""


def loop_envelope(
    limits_path: str | None,
    safety: dict[str, Any] | None,
    params: Any,
    policy: Any,
    rate: float,
    track_limit: float = 2.4,
) -> Any:
    """The loop's :class:`~cartpole_lab.safety.envelope.Envelope`, or ``None`` without ``--limits``
    and ``--safety`` (without ``--limits``: the default limits on the ``--track-limit`` track).

    The filter (``--safety mpsf|cbf``) is designed on ``params``, on the track inside the guard
    line, the rig's force and slew, its latency; for a discrete policy (a saved model) it picks
    among ``+-force_mag``."""
    if limits_path is None and safety is None:
        return None
    limits = load_limits(limits_path) if limits_path is not None else RigLimits(x_max=track_limit)
    flt = None
    if safety is not None and safety.get("filter") != "none":
        cfg = SafetyConfig.coerce(safety)
        filter_limits = cfg.limits(
            limits.guard_line * FILTER_TRACK_SHARE, 12 * 2 * 3.141592653589793 / 360, limits.force_max
        )
        if filter_limits.slew is None and limits.slew is not None:
            filter_limits = type(filter_limits)(
                filter_limits.x_max, filter_limits.theta_max, filter_limits.force_max, limits.slew
            )
        interface = getattr(policy, "interface", None)
        discrete = interface is not None and interface.action == "discrete"
        forces = (-params.force_mag, params.force_mag) if discrete else None
        latency = cfg.latency if cfg.latency is not None else limits.latency_steps
        flt = make_filter(cfg, params, filter_limits, latency, forces, start_corners())
    return Envelope(limits, 1.0 / rate, flt)


def envelope_line(summary: dict[str, Any], rate: float) -> str:
    """One line of :meth:`Envelope.summary`."""
    line = f"envelope: {summary['interventions']} commands changed, {summary['brakes']} track-guard brakes"
    if summary["filter_ms_median"] is not None:
        line += (
            f"; filter {summary['filter_ms_median']:.3f} ms median, {summary['filter_ms_p95']:.3f} ms p95 "
            f"per step, beside the loop period {1e3 / rate:g} ms"
        )
    return line
