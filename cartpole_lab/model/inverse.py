"""Inverse dynamics: the force on the cart that produces a commanded cart acceleration.

Under the model's assumption that the cart never lifts off its rail (so the sign of the normal
force, and with it the Coulomb friction term, does not depend on the force), both accelerations
returned by :func:`cartpole_lab.model.accelerations` are *affine* in the force:
``x_ddot = a(s) + b(s) F``. The inverse is therefore exact and is computed from the forward
equations themselves (evaluated at ``F = 0`` and ``F = 1``), so it can never drift from them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.model.dynamics import accelerations
from cartpole_lab.model.params import CartPoleParams


def cart_acceleration_affine(
    state: Any, params: CartPoleParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``(a, b)`` of ``x_ddot = a + b F`` for states of shape ``(4,)`` or ``(N, 4)``.

    ``b`` is the cart's instantaneous acceleration per newton, always positive
    (at most ``1 / m_c`` and at least ``1 / (m_c + m_p)`` without friction).
    """
    p = params or CartPoleParams()
    s = np.asarray(state, dtype=np.float64)
    if s.shape[-1:] != (4,):
        raise ValueError(f"state: expected shape (4,) or (N, 4), got {s.shape}")
    x_dot, theta, theta_dot = s[..., 1], s[..., 2], s[..., 3]
    a, _ = accelerations(x_dot, theta, theta_dot, np.zeros_like(x_dot), p, np)
    a1, _ = accelerations(x_dot, theta, theta_dot, np.ones_like(x_dot), p, np)
    return a, a1 - a


def force_for_cart_acceleration(
    state: Any, cart_acceleration: Any, params: CartPoleParams | None = None
) -> np.ndarray:
    """Force, N, that gives the cart the acceleration ``cart_acceleration`` (m/s^2) in ``state``.

    Parameters
    ----------
    state : array_like of shape (4,) or (N, 4)
        The state(s) ``[x, x_dot, theta, theta_dot]``.
    cart_acceleration : float or array_like of shape (N,)
        The commanded cart acceleration(s).
    params : CartPoleParams, optional
        Physical constants of the model (CartPole-v1's by default).

    Returns
    -------
    ndarray of shape () or (N,)
        The unsaturated force: :func:`cartpole_lab.model.derivatives` with this force returns
        ``cart_acceleration`` as the cart's acceleration (to rounding).
    """
    a, b = cart_acceleration_affine(state, params)
    force: np.ndarray = (np.asarray(cart_acceleration, dtype=np.float64) - a) / b
    return force
