"""What a safety filter keeps: the constraints, and the filter's settings as validated data.

:class:`SafetyLimits` are the constraints themselves (track, angle, force, slew);
:class:`SafetyConfig` is what a user writes (an environment's ``safety=`` option, a study's
``options.safety`` table, ``--safety-option`` on the command line): the filter's kind, the
constraints (each one may be left to the environment: the task's track and angle, the plant's
force) and the filter's settings. Both are pydantic dataclasses: a bad value or an unknown key
raises :class:`~cartpole_lab.validation.InvalidValueError` (a :class:`~cartpole_lab.errors.ConfigError`)
naming it, ``safety.horizon: expected an integer of at least 1, got 0``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Annotated, Any, Literal, get_args

from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from cartpole_lab.validation import NonNegativeNumber, PositiveNumber, build, worded_errors

FilterKind = Literal["mpsf", "cbf", "none"]
FILTER_KINDS: tuple[str, ...] = get_args(FilterKind)
"""The filters: ``"mpsf"`` (predictive safety filter), ``"cbf"`` (control barrier function) and
``"none"`` (no filter: every action passes, the violations are measured alike)."""

BackupKind = Literal["auto", "lqr", "brake"]
BACKUP_KINDS: tuple[str, ...] = get_args(BackupKind)
"""Backup controllers: ``"lqr"`` (balance), ``"brake"`` (the cart alone, for swing-up), ``"auto"``
(LQR when the angle is constrained, brake otherwise)."""

Horizon = Annotated[int, Field(strict=True, ge=1, le=1000)]
Fraction = Annotated[float, Field(strict=True, ge=0.0, lt=1.0, allow_inf_nan=False)]
Decay = Annotated[float, Field(strict=True, gt=0.0, le=1.0, allow_inf_nan=False)]


@worded_errors("safety")
@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class SafetyLimits:
    """The constraints a filter keeps.

    Parameters
    ----------
    x_max : float
        Track: ``|x| <= x_max``, m.
    theta_max : float or None
        Pole: ``|theta| <= theta_max``, rad; ``None``: the angle is free (swing-up).
    force_max : float
        Actuator: ``|F| <= force_max``, N.
    slew : float or None
        Slew: ``|F[k] - F[k-1]| <= slew``, N per step; ``None``: no slew limit.
    """

    x_max: PositiveNumber = 2.4
    theta_max: PositiveNumber | None = 12 * 2 * 3.141592653589793 / 360
    force_max: PositiveNumber = 10.0
    slew: PositiveNumber | None = None


@worded_errors("safety")
@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class SafetyConfig:
    """A safety filter as a user declares it; the unset constraints come from the environment.

    Parameters
    ----------
    filter : {"mpsf", "cbf", "none"}
        Predictive safety filter, control-barrier-function filter, or none (a wrapper that
        only measures: :class:`~cartpole_lab.safety.monitor.PassThroughFilter`).
    x_max, theta_max, force_max, slew : float or None
        The constraints (:class:`SafetyLimits`); ``None``: the task's track limit, the task's
        angle limit (none for swing-up), the plant's force (``force_limit`` or ``force_mag``),
        no slew limit.
    free_angle : bool
        Leave the angle unconstrained even where the task has a limit.
    horizon : int
        Predictive filter: steps the backup is simulated after the proposed force (>= 1).
    backup : {"auto", "lqr", "brake"}
        The backup controller (see :data:`BACKUP_KINDS`).
    tighten : float
        Fraction by which the predicted track and angle limits are tightened (robustness to
        noise and pushes), in ``[0, 1)``.
    terminal_scale : float
        Predictive filter, LQR backup: the terminal set is the LQR level set inscribed in the
        constraints scaled by this factor (room for the nonlinearity), in ``(0, 1]``.
    gamma : float or None
        Barrier filter: the decay rate of ``h(s[k+1]) >= (1 - gamma) h(s[k])``, in ``(0, 1]``;
        ``None``: 0.2 for a continuous force, 1 for a discrete task.
    latency : int or None
        Loop delay, steps, the filter predicts through; ``None``: the environment's actuator
        latency plus observation delay.
    penalty : float
        Learning: subtracted from the reward of each step whose action the filter changed
        (``penalty_scale = "step"``), or that times the size of the change ``|dF| / force_max``
        (``"change"``: a discrete task's flip from ``-F`` to ``+F`` costs ``2 * penalty``, a
        continuous force nudged by 1% of ``force_max`` costs ``0.01 * penalty``).
    penalty_scale : {"step", "change"}
        How the penalty of an intervened step is sized (see ``penalty``).
    pushes : {"auto", "ignore"}
        Predictive filter on an environment with pushes (random or scheduled): ``"auto"``
        certifies every force against a push of the environment's largest size, either sign,
        during the step it acts (robust to the push; docs/safety.md); ``"ignore"``: the nominal
        model only. The barrier filter does not use it.
    """

    filter: FilterKind = "mpsf"
    x_max: PositiveNumber | None = None
    theta_max: PositiveNumber | None = None
    force_max: PositiveNumber | None = None
    slew: PositiveNumber | None = None
    free_angle: bool = False
    horizon: Horizon = 150
    backup: BackupKind = "auto"
    tighten: Fraction = 0.0
    terminal_scale: Decay = 0.5
    gamma: Decay | None = None
    latency: Annotated[int, Field(strict=True, ge=0, le=100)] | None = None
    penalty: NonNegativeNumber = 0.0
    penalty_scale: Literal["step", "change"] = "step"
    pushes: Literal["auto", "ignore"] = "auto"

    @classmethod
    def coerce(cls, value: SafetyConfig | Mapping[str, Any] | str) -> SafetyConfig:
        """A config from an instance, a mapping of its fields or a filter's name."""
        if isinstance(value, SafetyConfig):
            return value
        if isinstance(value, str):
            value = {"filter": value}
        return build(cls, dict(value), "safety")

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of the fields (JSON-friendly)."""
        return dataclasses.asdict(self)

    def limits(self, x_limit: float, theta_limit: float | None, force: float) -> SafetyLimits:
        """The constraints, the unset ones from the task's ``x_limit`` / ``theta_limit`` and the
        plant's ``force``."""
        theta = None if self.free_angle else (self.theta_max if self.theta_max is not None else theta_limit)
        return SafetyLimits(
            x_max=float(self.x_max if self.x_max is not None else x_limit),
            theta_max=None if theta is None else float(theta),
            force_max=float(self.force_max if self.force_max is not None else force),
            slew=self.slew,
        )
