"""What a filtered (or unfiltered) loop is measured by: violations, interventions, filter time.

:class:`SafetyStats` accumulates, step by step and for any number of parallel loops: the
constraint violations of the true state and the applied force (track, angle, force) against
the declared limits, the filter's interventions and fallbacks, and its compute time per step.
Its :meth:`~SafetyStats.summary` gives them per 1,000 steps, the intervention rate and its
trend (the rate in successive windows of steps and the least-squares slope through them), and
the filter's time per step (median, p95) beside the loop's period.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.safety.limits import SafetyLimits

VIOLATION_KINDS = ("track", "angle", "force")
"""The constraints a violation is counted against, in the order every table gives them."""

TREND_WINDOWS = 10
"""Windows of equal step counts the intervention trend is reported over."""

FORCE_TOLERANCE = 1e-6
"""A force counts as a violation beyond ``force_max`` plus this, N (float rounding of actions)."""


class SafetyStats:
    """Running counts of a loop's constraint violations and a filter's interventions.

    Parameters
    ----------
    limits : SafetyLimits
        The constraints violations are counted against (the filter's, untightened).
    period : float
        The loop's period (the environment's ``dt``), s.
    """

    def __init__(self, limits: SafetyLimits, period: float) -> None:
        self.limits = limits
        self.period = float(period)
        self.steps = 0
        self.track = 0
        self.angle = 0
        self.force = 0
        self.interventions = 0
        self.fallbacks = 0
        self.filter_seconds: list[float] = []  # one entry per filter call (all loops of a step)
        self.loops_per_call: list[int] = []
        self._intervened_steps: list[int] = []  # interventions per recorded step (for the trend)
        self._loops_per_step: list[int] = []

    def record(
        self,
        states: np.ndarray,
        forces: np.ndarray | None,
        intervened: np.ndarray | None = None,
        fallback: np.ndarray | None = None,
        seconds: float | None = None,
        mask: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Count one step of ``N`` loops (``mask``: only these); returns the violations ``(N,)``."""
        s = np.atleast_2d(np.asarray(states, dtype=np.float64))
        n = len(s)
        live = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        lim = self.limits
        track = (np.abs(s[:, 0]) > lim.x_max) & live
        theta = (s[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        angle = (
            (np.abs(theta) > lim.theta_max) & live if lim.theta_max is not None else np.zeros(n, dtype=bool)
        )
        force = (
            (np.abs(np.asarray(forces, dtype=np.float64)) > lim.force_max + FORCE_TOLERANCE) & live
            if forces is not None
            else np.zeros(n, dtype=bool)
        )
        self.steps += int(live.sum())
        self.track += int(track.sum())
        self.angle += int(angle.sum())
        self.force += int(force.sum())
        changed = 0
        if intervened is not None:
            changed = int((np.asarray(intervened) & live).sum())
            self.interventions += changed
        if fallback is not None:
            self.fallbacks += int((np.asarray(fallback) & live).sum())
        if seconds is not None:
            self.filter_seconds.append(float(seconds))
            self.loops_per_call.append(n)
        self._intervened_steps.append(changed)
        self._loops_per_step.append(int(live.sum()))
        return {"track": track, "angle": angle, "force": force}

    @property
    def violations(self) -> int:
        """Steps with any violation (a step violating two constraints counts twice)."""
        return self.track + self.angle + self.force

    def intervention_trend(self, windows: int = TREND_WINDOWS) -> list[float]:
        """The intervention rate (interventions per loop step) in ``windows`` successive windows."""
        changed = np.asarray(self._intervened_steps, dtype=np.float64)
        loops = np.asarray(self._loops_per_step, dtype=np.float64)
        if not len(changed):
            return []
        parts = min(windows, len(changed))
        out = []
        for c, n in zip(np.array_split(changed, parts), np.array_split(loops, parts), strict=True):
            out.append(float(c.sum() / n.sum()) if n.sum() else 0.0)
        return out

    def summary(self) -> dict[str, Any]:
        """Per-1,000-step violations, intervention rate and trend, filter time (ms) and loop period.

        The filter's times are per call: one call filters every loop of a step (``N`` sub-envs
        of a vector env, ``filter_loops_per_call`` on average)."""
        per = 1000.0 / self.steps if self.steps else 0.0
        trend = self.intervention_trend()
        slope = float(np.polyfit(np.arange(len(trend)), trend, 1)[0]) if len(trend) >= 2 else 0.0
        times = np.asarray(self.filter_seconds) * 1e3
        return {
            "steps": self.steps,
            "violations": {"track": self.track, "angle": self.angle, "force": self.force},
            "violations_per_1000": {
                "track": self.track * per,
                "angle": self.angle * per,
                "force": self.force * per,
            },
            "interventions": self.interventions,
            "intervention_rate": self.interventions / self.steps if self.steps else 0.0,
            "intervention_trend": trend,
            "intervention_slope_per_window": slope,
            "fallbacks": self.fallbacks,
            "filter_ms_median": float(np.median(times)) if len(times) else None,
            "filter_ms_p95": float(np.percentile(times, 95)) if len(times) else None,
            "filter_loops_per_call": float(np.mean(self.loops_per_call)) if self.loops_per_call else None,
            "loop_period_ms": self.period * 1e3,
        }
