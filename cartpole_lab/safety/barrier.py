"""The control-barrier-function filter: one small QP per step, solved in closed form.

After Ames et al.'s control barrier functions in their discrete-time form (Agrawal and Sreenath
2017): a force is allowed when ``h(s[k+1]) >= (1 - gamma) h(s[k])``, and the filter commands
the allowed force nearest the proposal, ``min (F - F_proposed)^2`` subject to that condition,
``|F| <= force_max`` and the slew limit. With one input the QP is an interval projection,
solved exactly.

The barrier, from the track and angle limits:

- **angle constrained** (balance): ``h(s) = 1 - s' P s / level``, the LQR's cost-to-go level set
  inscribed in ``|x| <= x_max`` and ``|K s| <= force_max``
  (:func:`~cartpole_lab.safety.backup.design_backup` with no delay, scale 1), a valid barrier of
  the exact linearization (the LQR force keeps it); with the one-step prediction
  ``s[k+1] = f + g F`` its condition is a quadratic inequality in ``F``, i.e. an interval; and
  the two angle limits ``h = theta_max -+ theta`` (relative degree two) as second-order
  discrete-time barriers ``psi(s) = h(s[k+1]) - (1 - gamma) h(s)``, each one bound on ``F``;
- **angle free** (swing-up): the braking-distance barriers of the two end stops,
  ``h(s) = x_max -+ x - v^2 / (2 a) - v dt`` with ``v = max(+-x_dot, 0)`` (the stopping distance
  of the discrete-time cart at deceleration ``a``, half what the saturated force gives the total
  mass: room for the pole's reaction); each gives one bound on ``F``.

The one-step prediction is the model's own step at ``F = 0`` and ``F = 1``: exact for the Euler
and semi-implicit integrators (the dynamics are affine in the force), the secant of the step
for RK4. With ``latency`` steps of delay the filter first predicts the state through the
commands in flight (nonlinear model), then applies the condition there: the force chosen now
acts on that state. Where the interval is empty the filter commands the force that maximises
``h(s[k+1])`` and says so (``fallback``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from cartpole_lab.model.dynamics import step
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.safety.backup import design_backup
from cartpole_lab.safety.base import SafetyFilter
from cartpole_lab.safety.limits import SafetyLimits


class BarrierSafetyFilter(SafetyFilter):
    """Control-barrier-function filter (see the module docstring).

    Parameters
    ----------
    params, limits, latency, forces
        As :class:`~cartpole_lab.safety.base.SafetyFilter`.
    gamma : float or None
        Decay rate in ``(0, 1]``: the barrier may shrink by this fraction per step; ``None``: 0.2
        for a continuous force, 1 (stay inside) for a discrete task's bang-bang forces.
    tighten : float
        Fraction by which the track and angle limits are tightened.
    """

    name = "cbf"

    def __init__(
        self,
        params: CartPoleParams,
        limits: SafetyLimits,
        latency: int = 0,
        forces: Any = None,
        gamma: float | None = None,
        tighten: float = 0.0,
    ) -> None:
        super().__init__(params, limits, latency, forces)
        # a bang-bang loop chatters: it cannot make the barrier decay, only keep it >= 0 (gamma 1)
        self.gamma = float(gamma) if gamma is not None else (0.2 if self.forces is None else 1.0)
        scale = 1.0 - float(tighten)
        inner = SafetyLimits(
            x_max=limits.x_max * scale,
            theta_max=None if limits.theta_max is None else limits.theta_max * scale,
            force_max=limits.force_max,
            slew=limits.slew,
        )
        self.inner = inner
        if limits.theta_max is not None:
            self.barrier_kind = "ellipsoid"
            # the level set inscribed in the track and force limits (the angle has its own barriers)
            self.backup = design_backup(params, dataclasses.replace(inner, theta_max=10.0), 0, "lqr", 1.0)
        else:
            self.barrier_kind = "braking"
            self.backup = design_backup(params, inner, 0, "brake", 1.0)
            # the pole's largest horizontal reaction on the cart: m l theta_dot^2 at 3 rev/s, bounded
            # by m l (g + w^2) for a whipping pole; the guaranteed deceleration keeps a half margin
            self.deceleration = 0.5 * limits.force_max / params.total_mass

    # --- barrier values ----------------------------------------------------------------------
    def barrier_values(self, states: np.ndarray) -> dict[str, np.ndarray]:
        """Each barrier at states ``(N, 4)`` (>= 0 inside its safe set), by name.

        Balance: ``"ellipsoid"`` (``1 - s'Ps / level``), ``"angle+"`` / ``"angle-"`` (the
        second-order barriers ``psi(s) = h(s[k+1]) - (1 - gamma) h(s)`` of
        ``h = theta_max -+ theta``, with ``s[k+1]`` the force-free step: exact for Euler, whose
        angle step does not depend on the force). Swing-up: ``"track+"`` / ``"track-"``.
        The filter keeps ``value(s[k+1]) >= (1 - gamma) value(s[k])`` for each.
        """
        s = np.atleast_2d(np.asarray(states, dtype=np.float64))[:, :4]
        if self.barrier_kind == "ellipsoid":
            assert self.backup.P is not None
            ellipsoid = 1.0 - np.einsum("ni,ij,nj->n", s, self.backup.P, s) / self.backup.level
            tm = self.inner.theta_max
            assert tm is not None
            theta_next = step(s, np.zeros(len(s)), self.params)[:, 2]
            keep = 1.0 - self.gamma
            upper = (tm - theta_next) - keep * (tm - s[:, 2])
            lower = (tm + theta_next) - keep * (tm + s[:, 2])
            return {"ellipsoid": ellipsoid, "angle+": upper / tm, "angle-": lower / tm}
        x, v = s[:, 0], s[:, 1]
        a, xm, dt = self.deceleration, self.inner.x_max, self.params.dt
        vr, vl = np.maximum(v, 0.0), np.maximum(-v, 0.0)
        right = xm - x - vr * vr / (2.0 * a) - vr * dt
        left = xm + x - vl * vl / (2.0 * a) - vl * dt
        return {"track+": right / xm, "track-": left / xm}

    def barrier(self, states: np.ndarray) -> np.ndarray:
        """The smallest barrier value ``(N,)`` at ``states``: >= 0 inside the safe set."""
        values = list(self.barrier_values(states).values())
        smallest: np.ndarray = np.min(np.stack(values), axis=0)
        return smallest

    def predict(self, z: np.ndarray) -> np.ndarray:
        """The state ``(N, 4)`` when this step's command starts acting: through the commands in flight."""
        s = z[:, :4].copy()
        for i in range(self.latency):
            s = step(s, z[:, 4 + i], self.params)
        return s

    def certified(self, states: np.ndarray) -> np.ndarray:
        """Inside every barrier's safe set, with a force that keeps every condition."""
        s = np.atleast_2d(np.asarray(states, dtype=np.float64))[:, :4]
        lo, hi = np.full(len(s), -self.limits.force_max), np.full(len(s), self.limits.force_max)
        _, empty = self._interval(s, lo, hi)
        result: np.ndarray = (self.barrier(s) >= 0.0) & ~empty
        return result

    # --- the QP --------------------------------------------------------------------------------
    def _interval(
        self, s: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """The allowed interval ``(low, high, best)`` at predicted states ``s`` and whether it is
        empty; ``best`` is the fallback force in the window."""
        f0 = step(s, np.zeros(len(s)), self.params)
        g = step(s, np.ones(len(s)), self.params) - f0
        keep = 1.0 - self.gamma
        now = self.barrier_values(s)
        low, high = lo.copy(), hi.copy()
        if self.barrier_kind == "ellipsoid":
            p, level = self.backup.P, self.backup.level
            assert p is not None
            qa = np.einsum("ni,ij,nj->n", g, p, g) / level
            qb = 2.0 * np.einsum("ni,ij,nj->n", g, p, f0) / level
            qc = np.einsum("ni,ij,nj->n", f0, p, f0) / level - 1.0 + keep * now["ellipsoid"]
            # a F^2 + b F + c <= 0 (a > 0): F between the roots
            disc = qb * qb - 4.0 * qa * qc
            root = np.sqrt(np.maximum(disc, 0.0))
            low = np.maximum(low, np.where(disc >= 0.0, (-qb - root) / (2.0 * qa), np.inf))
            high = np.minimum(high, np.where(disc >= 0.0, (-qb + root) / (2.0 * qa), -np.inf))
            # angle: psi(s[k+1]) >= keep psi(s): with theta[k+2] = theta[k+1] + dt (f + g F)
            tm, dt = self.inner.theta_max, self.params.dt
            assert tm is not None
            theta1, f3, g3 = f0[:, 2], f0[:, 3], g[:, 3]
            for sign, name in ((1.0, "angle+"), (-1.0, "angle-")):
                # sign (theta[k+2]) <= tm - keep (tm - sign theta1) - keep tm psi(s)
                room = tm - keep * (tm - sign * theta1) - keep * tm * now[name] - sign * theta1
                coef = sign * dt * g3  # coef F <= room - sign dt f3
                bound = (room - sign * dt * f3) / coef
                high = np.where(coef > 0, np.minimum(high, bound), high)
                low = np.where(coef < 0, np.maximum(low, bound), low)
            best = np.clip(-qb / (2.0 * qa), lo, hi)  # the force that maximises the ellipsoid barrier
            return (low, high, best), low > high
        # braking barriers: x[k+1] does not depend on F (Euler; semi-implicit: taken at F = 0),
        # x_dot[k+1] = f + g F; v+^2 / (2a) + v+ dt <= room  <=>  v+ <= -a dt + sqrt((a dt)^2 + 2 a room)
        a, xm = self.deceleration, self.inner.x_max
        x_next, v0, gv = f0[:, 0], f0[:, 1], g[:, 1]
        adt = a * self.params.dt
        room_r = xm - x_next - keep * xm * now["track+"]
        room_l = xm + x_next - keep * xm * now["track-"]
        v_high = -adt + np.sqrt(np.maximum(adt * adt + 2.0 * a * room_r, 0.0))
        v_low = adt - np.sqrt(np.maximum(adt * adt + 2.0 * a * room_l, 0.0))
        high = np.minimum(high, np.where(room_r >= 0.0, (v_high - v0) / gv, -np.inf))
        low = np.maximum(low, np.where(room_l >= 0.0, (v_low - v0) / gv, np.inf))
        best = np.clip(-v0 / gv, lo, hi)  # stop the cart: what maximises the smaller barrier
        return (low, high, best), low > high

    def choose(
        self, z: np.ndarray, proposed: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The allowed force nearest each proposal; where none, the one maximising the barrier."""
        s = self.predict(z)
        (low, high, best), empty = self._interval(s, lo, hi)
        if self.forces is None:
            forces = np.where(empty, best, np.clip(np.clip(proposed, lo, hi), low, high))
            return forces, empty
        allowed = self.forces
        n, k = len(s), len(allowed)
        cand = np.broadcast_to(allowed, (n, k))
        ok = (cand >= low[:, None] - 1e-9) & (cand <= high[:, None] + 1e-9) & ~empty[:, None]
        prop = self.nearest_allowed(np.asarray(proposed, dtype=np.float64))
        distance = np.where(ok, np.abs(cand - prop[:, None]), np.inf)
        chosen = cand[np.arange(n), distance.argmin(axis=1)]
        none = ~ok.any(axis=1)
        # no allowed force keeps the conditions: the one whose smallest next barrier value is largest
        nxt = self.barrier(step(np.repeat(s, k, axis=0), cand.reshape(-1), self.params)).reshape(n, k)
        fallback_force = cand[np.arange(n), nxt.argmax(axis=1)]
        return np.where(none, fallback_force, chosen), none
