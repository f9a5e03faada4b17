"""Cascaded PID: an outer cart-position loop sets the pole's angle reference, an inner loop tracks it.

::

    theta_ref = -clip(kp_x (x - x_ref) + kd_x x_dot + ki_x int (x - x_ref) dt, +- max_lean)
    e         = theta - theta_ref
    F         = clip(kp e + ki int e dt + kd theta_dot, +- force_mag)

The signs follow the physics of the cart-pole: to bring the cart back towards ``x_ref`` the pole
must first lean that way (the plant is non-minimum-phase in ``x``), so a cart to the right of
its reference asks for a pole leaning left. Derivative terms use the measured rates
(``theta_dot``, ``x_dot``) rather than differences of the error ("derivative on measurement",
no derivative kick); the integrals are clamped (anti-windup).

The default gains were chosen on the discrete-time linearization at CartPole-v1's parameters: the
closed loop of the five states ``[x, x_dot, theta, theta_dot, int e]`` has all eigenvalues
inside the unit circle (largest modulus 0.995 at ``dt = 0.02``, a slow cart loop, a settling time
of a few seconds), and it balances CartPole-v1 with bang-bang ``+-10 N`` actions.
"""

from __future__ import annotations

import numpy as np

from cartpole_lab.controllers.base import ForceController, wrap_angle
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

DEFAULT_GAINS = {
    "kp": 20.0,
    "ki": 5.0,
    "kd": 6.0,
    "kp_x": 0.04,
    "ki_x": 0.0,
    "kd_x": 0.05,
}
"""Default gains: angle loop ``kp`` (N/rad), ``ki`` (N/(rad s)), ``kd`` (N s/rad); position loop
``kp_x`` (rad/m), ``ki_x`` (rad/(m s)), ``kd_x`` (rad s/m)."""


class CascadedPIDController(ForceController):
    """Angle PID inside a cart-position PID, with per-episode integrators.

    Parameters
    ----------
    params : CartPoleParams, optional
        The model (its ``dt`` is the integration step of the integrals, its ``force_mag`` the
        saturation).
    kp, ki, kd : float
        Angle-loop gains (see :data:`DEFAULT_GAINS`).
    kp_x, ki_x, kd_x : float
        Position-loop gains.
    x_ref : float
        Cart position reference, m.
    max_lean : float
        Bound on the angle reference, rad.
    integral_limit : float
        Bound on each integral (anti-windup), in rad s and m s.
    """

    name = "pid"

    def __init__(
        self,
        params: CartPoleParams | None = None,
        *,
        kp: float = DEFAULT_GAINS["kp"],
        ki: float = DEFAULT_GAINS["ki"],
        kd: float = DEFAULT_GAINS["kd"],
        kp_x: float = DEFAULT_GAINS["kp_x"],
        ki_x: float = DEFAULT_GAINS["ki_x"],
        kd_x: float = DEFAULT_GAINS["kd_x"],
        x_ref: float = 0.0,
        max_lean: float = 0.1,
        integral_limit: float = 1.0,
    ) -> None:
        super().__init__(params)
        gains = {"kp": kp, "ki": ki, "kd": kd, "kp_x": kp_x, "ki_x": ki_x, "kd_x": kd_x}
        for name, value in gains.items():
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name}: expected a non-negative gain, got {value!r}")
        for name, value in (("max_lean", max_lean), ("integral_limit", integral_limit)):
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: expected a positive number, got {value!r}")
        if not np.isfinite(x_ref):
            raise ConfigError(f"x_ref: expected a finite number, got {x_ref!r}")
        self.gains = {k: float(v) for k, v in gains.items()}
        self.x_ref = float(x_ref)
        self.max_lean = float(max_lean)
        self.integral_limit = float(integral_limit)
        self.angle_integral = np.zeros(1)
        self.position_integral = np.zeros(1)

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes with empty integrators."""
        self.angle_integral = np.zeros(int(n))
        self.position_integral = np.zeros(int(n))

    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces, N, of shape ``(N,)``; advances the integrators by one step."""
        s = np.asarray(obs, dtype=np.float64)
        if self.angle_integral.shape != (len(s),):
            self.reset(len(s))
        g = self.gains
        dt = self.params.dt
        lim = self.integral_limit
        x_err = s[:, 0] - self.x_ref
        self.position_integral = np.clip(self.position_integral + x_err * dt, -lim, lim)
        lean = g["kp_x"] * x_err + g["kd_x"] * s[:, 1] + g["ki_x"] * self.position_integral
        theta_ref = -np.clip(lean, -self.max_lean, self.max_lean)
        err = wrap_angle(s[:, 2]) - theta_ref
        self.angle_integral = np.clip(self.angle_integral + err * dt, -lim, lim)
        u = g["kp"] * err + g["ki"] * self.angle_integral + g["kd"] * s[:, 3]
        return self.saturate(u)
