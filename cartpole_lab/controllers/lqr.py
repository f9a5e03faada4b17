"""Linear-quadratic regulator on the exact linearization, computed by python-control."""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_lab.controllers.base import ForceController, wrap_angle
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.linearize import linearize, linearize_discrete
from cartpole_lab.model.params import CartPoleParams

DEFAULT_Q = (1.0, 1.0, 10.0, 1.0)
"""Default state weights ``diag(Q)`` for ``[x, x_dot, theta, theta_dot]``: the angle costs most."""

DEFAULT_R = 0.1
"""Default force weight ``R`` (per N^2)."""


def lqr_weights(q: Any, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, R)`` from 4 state weights or a 4x4 matrix and a force weight (``ValueError`` on bad ones)."""
    q_arr = np.asarray(q, dtype=float)
    q_mat = np.diag(q_arr) if q_arr.ndim == 1 else q_arr
    if q_mat.shape != (4, 4):
        raise ConfigError(f"q: expected 4 weights or a 4x4 matrix, got shape {q_arr.shape}")
    if not (np.isfinite(r) and r > 0):
        raise ConfigError(f"r: expected a positive number, got {r!r}")
    return q_mat, np.array([[float(r)]])


class LQRController(ForceController):
    """State feedback ``F = -K s`` about the upright equilibrium, clipped to ``+- force_mag``.

    ``K`` minimizes ``sum s'Qs + R F^2`` for the linearized model: discrete-time
    (``control.dlqr`` on the exact Jacobian of the integrator's step at the model's ``dt``,
    the default, since the simulation holds the force over each step) or continuous-time
    (``control.lqr``).

    The angle is wrapped into ``[-pi, pi)`` before the feedback, so the controller also works on
    observations whose angle has turned (swing-up).

    Parameters
    ----------
    params : CartPoleParams, optional
        The model the controller is designed on.
    q : sequence of 4 floats or (4, 4) array, optional
        State weights; ``diag(1, 1, 10, 1)`` by default.
    r : float, optional
        Force weight; 0.1 by default.
    discrete : bool
        Design on the discrete-time model (default) or the continuous one.

    Attributes
    ----------
    K : ndarray (1, 4)
        Feedback gain.
    P : ndarray (4, 4)
        Riccati solution: ``V(s) = s'Ps`` is the LQR cost-to-go, a Lyapunov function of the
        linear closed loop.
    poles : ndarray (4,)
        Closed-loop eigenvalues (discrete: inside the unit circle; continuous: left half-plane).
    """

    name = "lqr"

    def __init__(
        self,
        params: CartPoleParams | None = None,
        q: Any = DEFAULT_Q,
        r: float = DEFAULT_R,
        discrete: bool = True,
    ) -> None:
        super().__init__(params)
        self.Q, self.R = lqr_weights(q, r)
        self.discrete_design = discrete
        self.plant = linearize_discrete(self.params) if discrete else linearize(self.params)
        import control  # lazy: python-control imports matplotlib, scipy.signal (1.5 CPU-s)

        design = control.dlqr if discrete else control.lqr
        try:
            k, p, e = design(self.plant.A, self.plant.B, self.Q, self.R)
        except (ValueError, np.linalg.LinAlgError) as exc:  # the solver fails on these numbers
            text = " ".join(str(exc).split())
            raise ConfigError(f"lqr: no gain for these physical parameters ({text})") from exc
        self.K = np.asarray(k, dtype=float).reshape(1, 4)
        self.P = np.asarray(p, dtype=float)
        self.poles = np.asarray(e)
        self._k = self.K[0].copy()

    def lyapunov(self, obs: np.ndarray) -> np.ndarray:
        """``V(s) = s'Ps`` for observations of shape ``(4,)`` or ``(N, 4)`` (angle wrapped)."""
        s = np.array(obs, dtype=np.float64)
        s[..., 2] = wrap_angle(s[..., 2])
        value: np.ndarray = np.einsum("...i,ij,...j->...", s, self.P, s)
        return value

    def force_batch(self, obs: np.ndarray) -> np.ndarray:
        """Forces ``clip(-K s)`` of shape ``(N,)``."""
        s = np.asarray(obs, dtype=np.float64)
        theta = wrap_angle(s[:, 2])
        u = -(s[:, 0] * self._k[0] + s[:, 1] * self._k[1] + theta * self._k[2] + s[:, 3] * self._k[3])
        return self.saturate(u)
