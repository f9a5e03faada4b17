"""The backup controller a safety filter certifies with, and its terminal (invariant) set.

Two backups, both linear state feedback ``c = -K z`` on the loop's state
``z = (s, c[k-d], ..., c[k-1])`` (the cart-pole's state and the ``d`` commands still in flight,
as :mod:`cartpole_lab.controllers.delay` writes it), saturated at ``force_max``:

- ``"lqr"``: the delay-aware LQR (:class:`~cartpole_lab.controllers.delay.DelayLQRController`,
  plain LQR for ``d = 0``) on the exact linearization. Its terminal set is the level set
  ``{z : z' P z <= level}`` of its cost-to-go, the largest one inscribed in the track, angle and
  force limits (on ``K z``), scaled by ``terminal_scale``. Inside
  it the linear closed loop never saturates and ``z' P z`` decreases at every step, so it is
  invariant for the linear model; the scale leaves room for the nonlinear one.
- ``"brake"``: a PD law on the cart alone (critically damped at 2 rad/s for the total mass),
  for tasks whose angle is free (swing-up); its terminal set is "the cart nearly at rest"
  (``|x_dot| <= 0.25`` m/s) inside the track.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cartpole_lab.controllers.delay import DelayLQRController
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.safety.limits import SafetyLimits

BRAKE_OMEGA = 2.0
"""Natural frequency of the brake backup's closed loop on the cart, rad/s."""

BRAKE_REST_SPEED = 0.25
"""The brake backup's terminal set: cart speed at most this, m/s."""


@dataclass(frozen=True)
class Backup:
    """A backup controller ``c = clip(-gain . z, +-force_max)`` and its terminal set.

    Attributes
    ----------
    kind : {"lqr", "brake"}
        Which backup.
    latency : int
        ``d``: the commands in flight in ``z``.
    gain : ndarray (4 + d,)
        Feedback gain on ``z``.
    P : ndarray (4 + d, 4 + d) or None
        LQR: the cost-to-go ``z' P z``; brake: ``None``.
    level : float
        LQR: the terminal set is ``z' P z <= level``; brake: the rest speed, m/s.
    """

    kind: str
    latency: int
    gain: np.ndarray
    P: np.ndarray | None
    level: float

    def force(self, z: np.ndarray, force_max: float) -> np.ndarray:
        """The backup's commands ``(N,)`` for loop states ``z`` of shape ``(N, 4 + d)``."""
        u: np.ndarray = np.clip(-(np.asarray(z, dtype=np.float64) @ self.gain), -force_max, force_max)
        return u

    def terminal_margin(self, z: np.ndarray) -> np.ndarray:
        """Normalised distance inside the terminal set ``(N,)``: >= 0 inside, 1 at its centre."""
        z = np.asarray(z, dtype=np.float64)
        if self.P is None:
            margin: np.ndarray = (self.level - np.abs(z[:, 1])) / self.level
            return margin
        inside: np.ndarray = 1.0 - np.einsum("ni,ij,nj->n", z, self.P, z) / self.level
        return inside


def design_backup(
    params: CartPoleParams,
    limits: SafetyLimits,
    latency: int = 0,
    kind: str = "auto",
    terminal_scale: float = 0.5,
) -> Backup:
    """The backup for ``limits`` on the plant ``params`` with ``latency`` steps of loop delay."""
    if kind == "auto":
        kind = "lqr" if limits.theta_max is not None else "brake"
    d = int(latency)
    if kind == "brake":
        total = params.total_mass
        gain = np.zeros(4 + d)
        gain[0] = total * BRAKE_OMEGA**2
        gain[1] = 2.0 * total * BRAKE_OMEGA
        return Backup("brake", d, gain, None, BRAKE_REST_SPEED)
    if kind != "lqr":
        raise ConfigError(f"safety.backup: expected one of auto, lqr, brake, got {kind!r}")
    if limits.theta_max is None:
        raise ConfigError(
            "safety.backup: the LQR backup balances the pole; it needs an angle limit (theta_max)"
        )
    lqr = DelayLQRController(params, latency=d, force_limit=limits.force_max)
    gain = lqr.K[0].copy()
    p = lqr.P
    p_inv = np.linalg.inv(p)
    rows: list[tuple[np.ndarray, float]] = [
        (np.eye(4 + d)[0], limits.x_max),
        (np.eye(4 + d)[2], limits.theta_max),
        (gain, limits.force_max),
    ]
    # (the pending commands need no row of their own: inside the set they are the backup's own
    # earlier commands, bounded by the force row)
    # the largest level set z'Pz <= c inside |a'z| <= b: c = b^2 / (a' P^-1 a)
    level = min(b * b / float(a @ p_inv @ a) for a, b in rows) * float(terminal_scale)
    return Backup("lqr", d, gain, p, level)
