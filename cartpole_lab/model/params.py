"""Physical parameters of the cart-pole, with Gymnasium CartPole-v1's constants as defaults."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from cartpole_lab.errors import ConfigError

INTEGRATORS: tuple[str, ...] = ("euler", "semi-implicit", "rk4")
"""Integrators understood by :func:`cartpole_lab.model.step`."""


@dataclass(frozen=True)
class CartPoleParams:
    """Physical constants of the cart-pole (SI units).

    The defaults are exactly those of Gymnasium's ``CartPole-v1``, so a model built with
    ``CartPoleParams()`` reproduces that environment.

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

    gravity: float = 9.8
    cart_mass: float = 1.0
    pole_mass: float = 0.1
    pole_half_length: float = 0.5
    force_mag: float = 10.0
    dt: float = 0.02
    integrator: str = "euler"
    cart_friction: float = 0.0
    pole_friction: float = 0.0

    def __post_init__(self) -> None:
        positive = ("gravity", "cart_mass", "pole_mass", "pole_half_length", "force_mag", "dt")
        non_negative = ("cart_friction", "pole_friction")
        for name in positive + non_negative:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"CartPoleParams.{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"CartPoleParams.{name}: expected a finite number, got {value!r}")
            if name in positive and value <= 0:
                raise ConfigError(f"CartPoleParams.{name}: expected a positive number, got {value!r}")
            if name in non_negative and value < 0:
                raise ConfigError(f"CartPoleParams.{name}: expected a non-negative number, got {value!r}")
            # store plain floats so that hashing / serialization is stable
            object.__setattr__(self, name, float(value))
        if self.integrator not in INTEGRATORS:
            raise ConfigError(
                f"CartPoleParams.integrator: expected one of {', '.join(INTEGRATORS)}, "
                f"got {self.integrator!r}"
            )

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
    def from_dict(cls, data: dict[str, Any]) -> CartPoleParams:
        """Build from a mapping; unknown keys raise ``ValueError`` naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(
                f"CartPoleParams: unknown field(s) {', '.join(unknown)}; "
                f"known fields are {', '.join(sorted(known))}"
            )
        return cls(**data)
