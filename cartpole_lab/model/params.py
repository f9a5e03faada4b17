"""Physical parameters of the cart-pole, with Gymnasium CartPole-v1's constants as defaults."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, Literal, get_args

from pydantic import ConfigDict
from pydantic.dataclasses import dataclass

from cartpole_lab.validation import NonNegativeNumber, PositiveNumber, build, worded_errors

Integrator = Literal["euler", "semi-implicit", "rk4"]
INTEGRATORS: tuple[str, ...] = get_args(Integrator)
"""Integrators understood by :func:`cartpole_lab.model.step`."""


@worded_errors("CartPoleParams")
@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class CartPoleParams:
    """Physical constants of the cart-pole (SI units).

    The defaults are exactly those of Gymnasium's ``CartPole-v1``, so a model built with
    ``CartPoleParams()`` reproduces that environment.

    A pydantic dataclass: the field types are the validation, here, in a study file
    (``[[variants]] params``) and on the command line (``--param``) alike. A bad value raises
    :class:`~cartpole_lab.validation.InvalidValueError` (a ``ValueError``) naming the field:
    ``CartPoleParams.pole_half_length: expected a positive number, got -1``.

    Parameters
    ----------
    gravity : float
        Gravitational acceleration, m/s^2 (> 0).
    cart_mass : float
        Mass of the cart, kg (> 0).
    pole_mass : float
        Mass of the pole, kg (> 0). The pole is a uniform rod: its inertia about its centre of
        mass is ``m l^2 / 3`` with ``l`` the half-length (the 4/3 factor of Barto et al. and
        Gymnasium).
    pole_half_length : float
        Half of the pole's length, m (> 0): distance from the pivot to the centre of mass.
    force_mag : float
        Magnitude of the force of the discrete balance task's actions, N (> 0); also the
        saturation of continuous controllers.
    dt : float
        Time step of one environment step, s (> 0).
    integrator : str
        ``"euler"`` (Gymnasium's default), ``"semi-implicit"`` (Gymnasium's other option) or
        ``"rk4"`` (classical fourth-order Runge-Kutta with the force held over the step).
    cart_friction : float
        Coulomb friction coefficient between cart and track, dimensionless (>= 0). Enters the
        dynamics through the normal force, as in Florian (2007).
    pole_friction : float
        Viscous friction coefficient at the pivot, N m s / rad (>= 0).
    """

    gravity: PositiveNumber = 9.8
    cart_mass: PositiveNumber = 1.0
    pole_mass: PositiveNumber = 0.1
    pole_half_length: PositiveNumber = 0.5
    force_mag: PositiveNumber = 10.0
    dt: PositiveNumber = 0.02
    integrator: Integrator = "euler"
    cart_friction: NonNegativeNumber = 0.0
    pole_friction: NonNegativeNumber = 0.0

    # Derived quantities (computed, never stored).
    @property
    def total_mass(self) -> float:
        """Cart plus pole mass, kg."""
        return self.cart_mass + self.pole_mass

    @property
    def pole_mass_length(self) -> float:
        """Pole mass times half-length, kg m."""
        return self.pole_mass * self.pole_half_length

    def replace(self, **changes: Any) -> CartPoleParams:
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain ``dict`` of the fields, for JSON and TOML."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CartPoleParams:
        """Build from a mapping; an unknown key raises ``ValueError`` naming it
        (``CartPoleParams.pole_lenght: unknown key``)."""
        return build(cls, data, "CartPoleParams")
