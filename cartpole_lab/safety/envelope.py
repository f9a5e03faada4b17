"""The rig's safety envelope: what stands between any policy and the end stops in the fixed-rate loop.

:class:`Envelope` checks every command of :func:`cartpole_lab.rig.run_loop` (its ``guard``), in
this order:

1. **pole fallen**: ``|theta| > theta_fallen`` aborts the run (a fault: the loop sends zero force);
2. **the safety filter** (optional, ``--safety mpsf|cbf``): the force is replaced by the
   filter's certified one, on the track ``|x| <= x_max - stop_margin``;
3. **slew** ``|F[k] - F[k-1]| <= slew`` and **saturation** ``|F| <= force_max``;
4. **braking-distance track guard**: when the cart's stopping distance at the maximum
   deceleration (``v^2 / (2 a)`` plus the distance covered during ``latency_steps`` steps) reaches
   the distance left to the guard line ``x_max - stop_margin``, the envelope takes over and
   brakes at full force until the cart is at rest, then aborts (a fault); a cart found beyond the
   line aborts at once.

The rig's limits come from a TOML file (``--limits rig.toml``) validated by :class:`RigLimits`
(unknown keys and bad values: one-line :class:`~cartpole_lab.errors.ConfigError`)::

    x_max = 1.0           # m, the end stops at +-x_max
    stop_margin = 0.1     # m, the guard stops the cart this far before them
    deceleration = 5.0    # m/s^2, the braking the actuator guarantees
    theta_fallen = 0.8    # rad, |theta| beyond this aborts ("none" for swing-up: omit the key)
    force_max = 10.0      # N
    slew = 4.0            # N per step (omit: no slew limit)
    latency_steps = 0     # steps between a command and its effect
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from cartpole_lab.errors import ConfigError
from cartpole_lab.safety.base import SafetyFilter
from cartpole_lab.validation import NonNegativeNumber, PositiveNumber, build, worded_errors

REST_SPEED = 0.02
"""Below this speed, m/s, a braking cart is at rest."""


@worded_errors("limits")
@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class RigLimits:
    """The rig's limits (see the module docstring for the file format)."""

    x_max: PositiveNumber = 1.0
    stop_margin: NonNegativeNumber = 0.1
    deceleration: PositiveNumber = 5.0
    theta_fallen: PositiveNumber | None = 0.8
    force_max: PositiveNumber = 10.0
    slew: PositiveNumber | None = None
    latency_steps: Annotated[int, Field(strict=True, ge=0, le=100)] = 0

    def __post_init__(self) -> None:
        if self.stop_margin >= self.x_max:
            raise ConfigError(
                f"limits.stop_margin: {self.stop_margin:g} m leaves no track inside x_max = {self.x_max:g} m"
            )

    @property
    def guard_line(self) -> float:
        """``x_max - stop_margin``: where the guard must have stopped the cart, m."""
        return self.x_max - self.stop_margin


def load_limits(path: str | Path) -> RigLimits:
    """:class:`RigLimits` from a TOML file (:class:`ConfigError` naming the problem)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"--limits {p}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--limits {p}: not valid TOML ({exc})") from None
    return build(RigLimits, data, "limits")


class Envelope:
    """The guard of the fixed-rate loop (see the module docstring).

    Parameters
    ----------
    limits : RigLimits
        The rig's limits.
    period : float
        The loop's period, s.
    filter : SafetyFilter, optional
        The safety filter (its limits should lie inside the guard line).
    """

    def __init__(self, limits: RigLimits, period: float, filter: SafetyFilter | None = None) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ConfigError(f"period: expected a positive number of seconds, got {period!r}")
        self.limits = limits
        self.period = float(period)
        self.filter = filter
        self.reset()

    def reset(self) -> None:
        """Start a run: nothing commanded, not braking, no counts."""
        self.previous = 0.0
        self.braking = False
        self.interventions = 0
        self.brakes = 0
        self.filter_seconds: list[float] = []
        if self.filter is not None:
            self.filter.reset(1)

    def stopping_distance(self, speed: float) -> float:
        """Distance, m, to stop from ``speed`` at the maximum deceleration after the latency."""
        v = abs(speed)
        return v * v / (2.0 * self.limits.deceleration) + v * self.period * (self.limits.latency_steps + 1)

    def guard(self, obs: np.ndarray, force: float) -> tuple[float, str | None]:
        """The force to command for observation ``obs`` and proposed ``force``, and a fault (or ``None``)."""
        lim = self.limits
        x, v, theta = float(obs[0]), float(obs[1]), float(obs[2])
        wrapped = (theta + math.pi) % (2.0 * math.pi) - math.pi
        if lim.theta_fallen is not None and abs(wrapped) > lim.theta_fallen:
            return 0.0, f"pole fallen: |theta| = {abs(wrapped):.3f} rad > {lim.theta_fallen:g} rad"
        if abs(x) > lim.guard_line:
            return 0.0, f"cart at x = {x:.3f} m, past the guard line |x| <= {lim.guard_line:g} m"
        proposed = float(force)
        if self.braking:
            if abs(v) < REST_SPEED:
                return 0.0, f"track guard: braked to rest at x = {x:.3f} m"
            return self._command(-math.copysign(lim.force_max, v), proposed), None
        if self.filter is not None:
            force, info = self.filter.filter(np.asarray(obs, dtype=np.float64)[:4], force)
            self.filter_seconds.append(info["seconds"])
        force = self._limit(force)
        moving_out = v * x > 0 or abs(x) < 1e-12
        room = lim.guard_line - math.copysign(x, v) if v else lim.guard_line - abs(x)
        if moving_out and v and self.stopping_distance(v) >= room:
            self.braking = True
            self.brakes += 1
            return self._command(-math.copysign(lim.force_max, v), proposed), None
        return self._command(force, proposed), None

    def _limit(self, force: float) -> float:
        lim = self.limits
        if lim.slew is not None:
            force = min(max(force, self.previous - lim.slew), self.previous + lim.slew)
        return min(max(force, -lim.force_max), lim.force_max)

    def _command(self, force: float, proposed: float) -> float:
        force = self._limit(force)
        if abs(force - proposed) > 1e-9:
            self.interventions += 1
        self.previous = force
        return force

    def summary(self) -> dict[str, Any]:
        """Interventions, brakes and the filter's time per step (median, p95), ms."""
        times = np.asarray(self.filter_seconds) * 1e3
        return {
            "interventions": self.interventions,
            "brakes": self.brakes,
            "filter_ms_median": float(np.median(times)) if len(times) else None,
            "filter_ms_p95": float(np.percentile(times, 95)) if len(times) else None,
        }
