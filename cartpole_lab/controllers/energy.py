"""Energy-based swing-up (Åström and Furuta, 2000) with an LQR catch near upright.

Far from upright the controller pumps the pole's mechanical energy towards its value upright at
rest by commanding a cart acceleration

    a = sat( k g e sgn(theta_dot cos(theta)), a_swing ) - k_x x - k_v x_dot,  saturated at a_max,

where ``e = (E - E_up) / (m g l) - margin`` is the normalized energy error of the pole
(:func:`cartpole_lab.model.pole_energy`) from a target slightly above upright at rest. For a rod
whose pivot accelerates at ``a``, ``dE/dt = -m l a theta_dot cos(theta)``, so the first term
always drives ``E`` towards its target;
the last two keep the cart near the centre of its track. The commanded acceleration is turned
into a force by the model's exact inverse dynamics
(:func:`cartpole_lab.model.inverse.force_for_cart_acceleration`), then clipped to ``force_mag``.

Near upright an :class:`~cartpole_lab.controllers.lqr.LQRController` takes over. The switch uses
the LQR's own Lyapunov function ``V(s) = s'Ps``: an episode enters catch mode when
``V < catch_level`` and returns to swinging only when ``V > release_level`` (> ``catch_level``),
so the mode does not chatter on the boundary. The mode is kept per episode (see :meth:`reset`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.controllers.base import DiscreteForcePolicy, ForceController
from cartpole_lab.controllers.lqr import DEFAULT_Q, DEFAULT_R, LQRController
from cartpole_lab.controllers.modulation import SigmaDeltaDiscretePolicy
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import pole_energy
from cartpole_lab.model.inverse import force_for_cart_acceleration
from cartpole_lab.model.params import CartPoleParams

MODULATIONS = ("sigma-delta", "nearest")
"""Ways of turning the controller's force into a discrete action (see :meth:`discrete`)."""


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ConfigError(f"{name}: expected a positive number, got {value!r}")
    return value


def _non_negative(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0):
        raise ConfigError(f"{name}: expected a non-negative number, got {value!r}")
    return value


class EnergySwingUpController(ForceController):
    """Åström–Furuta energy swing-up, switching to LQR inside a Lyapunov catch region.

    Parameters
    ----------
    params : CartPoleParams, optional
        The model the controller is designed on.
    energy_gain : float
        ``k``: commanded acceleration per unit of normalized energy error, in units of ``g``.
        Large values approach bang-bang energy pumping.
    swing_acceleration : float
        ``a_swing``: saturation of the energy term, m/s^2.
    max_acceleration : float
        ``a_max``: saturation of the total commanded cart acceleration, m/s^2.
    position_gain, velocity_gain : float
        ``k_x`` (1/s^2) and ``k_v`` (1/s): the cart-centring terms.
    catch_level, release_level : float
        Hysteresis thresholds on ``V(s) = s'Ps``: switch to LQR below ``catch_level``, back to
        swinging above ``release_level``. The wide default catch region halves the swing-up time
        and tolerates a pole longer than the model's (see ``docs/controllers.md``).
    energy_margin : float
        Target of the normalized energy error (0: exactly the energy of upright at rest). A
        positive margin swings the pole through upright with some speed, for the LQR to catch:
        it makes the swing-up tolerate a real pole shorter than the model's (for which the
        model's energy target falls short of the top).
    modulation : {"sigma-delta", "nearest"}
        How :meth:`discrete` maps forces to a discrete task's actions: error diffusion
        (:class:`~cartpole_lab.controllers.modulation.SigmaDeltaDiscretePolicy`, the default), or
        the nearest allowed force (with ``{-F, +F}``: plain bang-bang on the sign of the law).
    lqr : LQRController, optional
        The catching controller; by default a discrete-time LQR on ``params`` with weights
        ``q`` and ``r``.
    q, r
        LQR weights when ``lqr`` is not given.

    Attributes
    ----------
    catching : ndarray of bool, shape (n,)
        Per episode: is the LQR in charge?
    """

    name = "energy-lqr"

    def __init__(
        self,
        params: CartPoleParams | None = None,
        *,
        energy_gain: float = 2.0,
        swing_acceleration: float = 6.0,
        max_acceleration: float = 8.0,
        position_gain: float = 0.8,
        velocity_gain: float = 1.2,
        catch_level: float = 800.0,
        release_level: float = 4000.0,
        energy_margin: float = 0.6,
        lqr: LQRController | None = None,
        q: Any = DEFAULT_Q,
        r: float = DEFAULT_R,
        modulation: str = "sigma-delta",
    ) -> None:
        super().__init__(params)
        self.energy_gain = _positive("energy_gain", energy_gain)
        self.swing_acceleration = _positive("swing_acceleration", swing_acceleration)
        self.max_acceleration = _positive("max_acceleration", max_acceleration)
        self.position_gain = _non_negative("position_gain", position_gain)
        self.velocity_gain = _non_negative("velocity_gain", velocity_gain)
        self.catch_level = _positive("catch_level", catch_level)
        self.release_level = _positive("release_level", release_level)
        self.energy_margin = _non_negative("energy_margin", energy_margin)
        if self.release_level <= self.catch_level:
            raise ConfigError(
                f"release_level: expected a value above catch_level ({self.catch_level:g}), "
                f"got {self.release_level:g}"
            )
        if modulation not in MODULATIONS:
            raise ConfigError(f"modulation: expected one of {', '.join(MODULATIONS)}, got {modulation!r}")
        self.modulation = modulation
        self.lqr = lqr if lqr is not None else LQRController(self.params, q=q, r=r)
        p = self.params
        self._upright_energy = 2.0 * p.pole_mass * p.gravity * p.pole_half_length
        self._energy_scale = p.pole_mass * p.gravity * p.pole_half_length
        self.catching = np.zeros(1, dtype=bool)

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes, all in swing mode."""
        self.catching = np.zeros(int(n), dtype=bool)

    def energy_error(self, obs: np.ndarray) -> np.ndarray:
        """Normalized energy error ``(E - E_up) / (m g l)`` of shape ``(N,)``: -2 hanging at rest."""
        error: np.ndarray = (pole_energy(obs, self.params) - self._upright_energy) / self._energy_scale
        return error

    def swing_acceleration_command(self, obs: np.ndarray) -> np.ndarray:
        """The swing-up law's commanded cart acceleration, m/s^2, shape ``(N,)``."""
        s = np.asarray(obs, dtype=np.float64)
        direction = np.sign(s[:, 3] * np.cos(s[:, 2]))
        direction[direction == 0.0] = 1.0  # kick a pole at rest
        error = self.energy_error(s) - self.energy_margin
        pump = self.energy_gain * self.params.gravity * error * direction
        pump = np.clip(pump, -self.swing_acceleration, self.swing_acceleration)
        acc = pump - self.position_gain * s[:, 0] - self.velocity_gain * s[:, 1]
        return np.clip(acc, -self.max_acceleration, self.max_acceleration)

    def update_mode(self, obs: np.ndarray) -> np.ndarray:
        """Apply the hysteresis on ``V(s)`` and return the per-episode catch flags."""
        s = np.asarray(obs, dtype=np.float64)
        if self.catching.shape != (len(s),):
            self.reset(len(s))
        v = self.lqr.lyapunov(s)
        self.catching = np.where(self.catching, v <= self.release_level, v < self.catch_level)
        return self.catching

    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces, N, of shape ``(N,)``: LQR where caught, the energy law elsewhere."""
        s = np.asarray(obs, dtype=np.float64)
        catching = self.update_mode(s)
        swing = force_for_cart_acceleration(s, self.swing_acceleration_command(s), self.params)
        return self.saturate(np.where(catching, self.lqr.force_batch(s), swing))

    def discrete(self, forces: tuple[float, ...] | None = None) -> DiscreteForcePolicy:
        """This controller on a discrete task, through :attr:`modulation`."""
        if self.modulation == "sigma-delta":
            return SigmaDeltaDiscretePolicy(self, forces)
        return DiscreteForcePolicy(self, forces)
