"""Potentials for potential-based shaping: LQR Lyapunov function, pole energy, barriers.

Every potential is a fixed function of the observation, built once from a
:class:`~cartpole_lab.shaping.base.ShapingContext` (nominal model and termination limits), and
scaled so that it stays of order 1 over the task's region of interest: the per-step reward of the
tasks is 1, so a shaping term of the same order guides without drowning it. Formulas and
constants are documented in ``docs/shaping.md``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_lab.controllers.base import wrap_angle
from cartpole_lab.controllers.lqr import DEFAULT_Q, DEFAULT_R, LQRController
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import pole_energy
from cartpole_lab.shaping.base import (
    CARTPOLE_X_LIMIT,
    Potential,
    ShapingContext,
    as_batch,
    as_state,
    non_negative_number,
    positive_number,
)

BARRIER_FORMS: tuple[str, ...] = ("exp", "log")
"""Barrier shapes of :class:`BarrierPotential`."""


class LyapunovPotential(Potential):
    """``Phi(s) = -c s'Ps``: minus the LQR cost-to-go, a Lyapunov function of the closed loop.

    ``P`` is the Riccati solution of :class:`~cartpole_lab.controllers.LQRController` on the
    context's model (discrete-time, ``Q = diag(1, 1, 10, 1)``, ``R = 0.1`` by default), the angle
    wrapped into ``[-pi, pi)``. ``c = scale / V_box`` with ``V_box`` the largest ``s'Ps`` over the
    corners ``(+-x_limit, 0, +-theta_limit, 0)`` of the termination box at rest (``theta_limit``
    defaults to pi when the task has no angle limit): ``Phi`` lies in ``[-scale, 0]`` over the box
    at rest and is 0 upright at rest. For CartPole-v1 ``V_box = 847.3`` (corner ``(2.4, 0, 12 deg,
    0)``).

    Parameters
    ----------
    context : ShapingContext, optional
        Model and limits (CartPole-v1's by default).
    scale : float
        Depth of the potential over the termination box at rest.
    q, r
        LQR weights passed to :class:`~cartpole_lab.controllers.LQRController`.
    """

    name = "lyapunov"

    def __init__(
        self,
        context: ShapingContext | None = None,
        scale: float = 1.0,
        q: Any = DEFAULT_Q,
        r: float = DEFAULT_R,
    ) -> None:
        ctx = context or ShapingContext()
        self.scale = positive_number("scale", scale)
        self.controller = LQRController(ctx.params, q=q, r=r)
        self.P = self.controller.P
        x_ref = ctx.x_limit if ctx.x_limit is not None else CARTPOLE_X_LIMIT
        theta_ref = ctx.theta_limit if ctx.theta_limit is not None else math.pi
        corners = np.array([[sx * x_ref, 0.0, st * theta_ref, 0.0] for sx in (1, -1) for st in (1, -1)])
        self.v_box = float(np.max(self.controller.lyapunov(corners)))
        self.c = self.scale / self.v_box
        self._rows = tuple(tuple(float(v) for v in row) for row in self.P)

    def value(self, obs: np.ndarray) -> np.ndarray:
        """The Lyapunov function ``V(s) = s'Ps`` (angle wrapped), shape ``(N,)``."""
        s = np.array(as_batch(obs), dtype=np.float64, copy=True)  # as_batch may return obs itself
        s[:, 2] = wrap_angle(s[:, 2])
        value: np.ndarray = np.einsum("ni,ni->n", s @ self.P, s)
        return value

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``-c V(s)``."""
        return -self.c * self.value(obs)

    def one(self, obs: np.ndarray) -> float:
        """``-c V(s)`` of one observation, in float arithmetic."""
        x, x_dot, theta, theta_dot = as_state(obs)
        s = (x, x_dot, (theta + math.pi) % (2.0 * math.pi) - math.pi, theta_dot)
        v = 0.0
        for si, row in zip(s, self._rows, strict=True):
            v += si * (row[0] * s[0] + row[1] * s[1] + row[2] * s[2] + row[3] * s[3])
        return -self.c * v


class EnergyPotential(Potential):
    """``Phi(s) = -scale |E(s) - E_up| / E_up``: distance of the pole's energy from upright.

    ``E`` is :func:`cartpole_lab.model.pole_energy` (0 hanging at rest) and ``E_up = 2 m g l`` its
    value upright at rest (0.98 J for CartPole-v1's pole). ``Phi`` is 0 on the energy level of the
    upright equilibrium (which contains the homoclinic orbit an energy-pumping swing-up follows)
    and ``-scale`` hanging at rest. With ``cart_weight > 0`` a track term
    ``-cart_weight (x / x_limit)^2`` is added, so the potential also prefers a centred cart.

    Parameters
    ----------
    context : ShapingContext, optional
        Model and limits.
    scale : float
        Depth of the energy term (its value hanging at rest).
    cart_weight : float
        Weight of the track term (0 by default: the pure energy distance).
    """

    name = "energy"

    def __init__(
        self, context: ShapingContext | None = None, scale: float = 1.0, cart_weight: float = 0.0
    ) -> None:
        ctx = context or ShapingContext()
        self.scale = positive_number("scale", scale)
        self.cart_weight = non_negative_number("cart_weight", cart_weight)
        self.params = ctx.params
        self.e_up = 2.0 * ctx.params.pole_mass * ctx.params.gravity * ctx.params.pole_half_length
        self.x_ref = ctx.x_limit if ctx.x_limit is not None else CARTPOLE_X_LIMIT

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``-scale |E - E_up| / E_up - cart_weight (x / x_limit)^2``."""
        s = as_batch(obs)
        phi = -self.scale * np.abs(pole_energy(s, self.params) - self.e_up) / self.e_up
        if self.cart_weight:
            phi = phi - self.cart_weight * (s[:, 0] / self.x_ref) ** 2
        potential: np.ndarray = phi
        return potential

    def one(self, obs: np.ndarray) -> float:
        """``Phi`` of one observation."""
        state = as_state(obs)
        phi = -self.scale * abs(float(pole_energy(state, self.params)) - self.e_up) / self.e_up
        if self.cart_weight:
            phi -= self.cart_weight * (state[0] / self.x_ref) ** 2
        return phi


class BarrierPotential(Potential):
    """Barrier potential on the termination limits (our reading of Nilaksh et al. 2024).

    Each limit ``|z| < z_max`` (the track ``|x| < x_limit`` and, where the task has one, the angle
    ``|theta| < theta_limit``) has a normalized barrier ``h = max(0, 1 - (z / z_max)^2)`` (1 at the
    centre, 0 on and beyond the limit, where only terminal states lie) and a penalty ``B(h)`` that
    is 0 at the centre and 1 on the limit:

    - ``form="exp"`` (default): ``B = (exp(k (1 - h)) - 1) / (exp(k) - 1)``, sharpness ``k``;
    - ``form="log"``: ``B = log(max(h, eps)) / log(eps)`` (the log barrier, clipped at ``eps``
      so that it stays finite on and beyond the limit).

    ``Phi(s) = -scale * sum_i w_i B(h_i(s))`` with weights ``w = (track_weight, angle_weight)``
    normalized to sum 1 over the limits present: ``Phi`` is in ``[-scale, 0]`` everywhere.
    Swing-up tasks have no angle limit: only the track barrier acts.

    Parameters
    ----------
    context : ShapingContext, optional
        Model and limits.
    scale : float
        Depth of the potential on the limits.
    form : {"exp", "log"}
        Shape of the barrier.
    sharpness : float
        ``k`` of the exponential barrier (5 by default).
    eps : float
        Clip of the log barrier, in ``(0, 1)`` (0.01 by default).
    track_weight, angle_weight : float
        Relative weights of the track and the angle barrier.
    """

    name = "barrier"

    def __init__(
        self,
        context: ShapingContext | None = None,
        scale: float = 1.0,
        form: str = "exp",
        sharpness: float = 5.0,
        eps: float = 0.01,
        track_weight: float = 1.0,
        angle_weight: float = 1.0,
    ) -> None:
        ctx = context or ShapingContext()
        self.scale = positive_number("scale", scale)
        if form not in BARRIER_FORMS:
            raise ConfigError(f"form: expected one of {', '.join(BARRIER_FORMS)}, got {form!r}")
        self.form = form
        self.sharpness = positive_number("sharpness", sharpness)
        self.eps = positive_number("eps", eps)
        if self.eps >= 1:
            raise ConfigError(f"eps: expected a number in (0, 1), got {eps!r}")
        limits: list[tuple[int, float, float]] = []
        if ctx.x_limit is not None:
            limits.append((0, ctx.x_limit, non_negative_number("track_weight", track_weight)))
        if ctx.theta_limit is not None:
            limits.append((2, ctx.theta_limit, non_negative_number("angle_weight", angle_weight)))
        total = sum(w for _, _, w in limits)
        if not limits or total <= 0:
            raise ConfigError("barrier: the task has no limit with a positive weight to put a barrier on")
        self.columns = np.array([c for c, _, _ in limits])
        self.limits = np.array([z for _, z, _ in limits])
        self.weights = np.array([w for _, _, w in limits]) / total
        self._terms = tuple((c, z, w / total) for c, z, w in limits)
        self._exp_norm = math.expm1(self.sharpness)
        self._log_eps = math.log(self.eps)

    def penalty(self, obs: np.ndarray) -> np.ndarray:
        """``B(h_i(s))`` of each limit, shape ``(N, number of limits)``."""
        z = as_batch(obs)[:, self.columns] / self.limits
        h = np.maximum(1.0 - z * z, 0.0)  # capped on the limit: beyond it only terminal states
        barrier: np.ndarray
        if self.form == "exp":
            k = self.sharpness
            barrier = np.expm1(k * (1.0 - h)) / math.expm1(k)
        else:
            barrier = np.log(np.maximum(h, self.eps)) / math.log(self.eps)
        return barrier

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``-scale * sum_i w_i B(h_i(s))``."""
        return -self.scale * (self.penalty(obs) @ self.weights)

    def one(self, obs: np.ndarray) -> float:
        """``Phi`` of one observation, in float arithmetic."""
        s = as_state(obs)
        total = 0.0
        for column, limit, weight in self._terms:
            z = s[column] / limit
            h = max(1.0 - z * z, 0.0)
            if self.form == "exp":
                b = math.expm1(self.sharpness * (1.0 - h)) / self._exp_norm
            else:
                b = math.log(h if h > self.eps else self.eps) / self._log_eps
            total += weight * b
        return -self.scale * total
