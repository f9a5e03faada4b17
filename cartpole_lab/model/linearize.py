"""Exact linearization of the cart-pole with CasADi, handed to python-control."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi
import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.model.symbolic import dynamics_function, step_function

if TYPE_CHECKING:
    import control

UPRIGHT = np.zeros(4)
"""The upright equilibrium ``[0, 0, 0, 0]``."""

HANGING = np.array([0.0, 0.0, np.pi, 0.0])
"""The hanging-down equilibrium ``[0, 0, pi, 0]``."""

STATE_NAMES = ["x", "x_dot", "theta", "theta_dot"]


def jacobians(fn: casadi.Function, state: Any = UPRIGHT, force: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact Jacobians ``(d fn / d state, d fn / d force)`` of a CasADi ``fn(state, force)``."""
    s = casadi.SX.sym("s", 4)
    u = casadi.SX.sym("u")
    out = fn(s, u)
    jac = casadi.Function("cartpole_jacobians", [s, u], [casadi.jacobian(out, s), casadi.jacobian(out, u)])
    a, b = jac(np.asarray(state, dtype=float), float(force))
    return np.array(a, dtype=float), np.array(b, dtype=float).reshape(4, 1)


def linearize(
    params: CartPoleParams | None = None,
    state: Any = UPRIGHT,
    force: float = 0.0,
    dt: float | None = None,
) -> control.StateSpace:
    """Linear model of the cart-pole about ``(state, force)``.

    Parameters
    ----------
    params : CartPoleParams, optional
        Physical constants (CartPole-v1's by default).
    state : array_like of shape (4,)
        Operating point, upright by default.
    force : float
        Operating force, N.
    dt : float, optional
        If given, return the discrete-time model of one step of the chosen integrator
        (the exact Jacobian of :func:`cartpole_lab.model.step` with ``params.dt = dt``).
        Otherwise the continuous-time model.

    Returns
    -------
    control.StateSpace
        ``(A, B, C = I, D = 0)`` with states named ``x, x_dot, theta, theta_dot`` and input
        ``force``; discrete (``sys.dt = dt``) when ``dt`` is given.
    """
    p = params or CartPoleParams()
    if dt is None:
        a, b = jacobians(dynamics_function(p), state, force)
        sys_dt: float | None = 0
    else:
        p = p.replace(dt=dt)
        a, b = jacobians(step_function(p), state, force)
        sys_dt = p.dt
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ConfigError(f"linearize: the model overflows at these physical parameters ({p.to_dict()})")
    import control  # lazy: python-control imports matplotlib, scipy.signal (1.5 CPU-s)

    return control.ss(
        a,
        b,
        np.eye(4),
        np.zeros((4, 1)),
        dt=sys_dt,
        states=STATE_NAMES,
        inputs=["force"],
        outputs=STATE_NAMES,
    )


def linearize_discrete(
    params: CartPoleParams | None = None,
    state: Any = UPRIGHT,
    force: float = 0.0,
    method: str = "integrator",
) -> control.StateSpace:
    """Discrete-time linear model at the model's ``dt``.

    ``method="integrator"`` differentiates the chosen integrator's step exactly (what the
    simulation really does); ``method="zoh"`` discretizes the continuous linearization with a
    zero-order hold through ``control.c2d`` (the textbook model, for comparison).
    """
    p = params or CartPoleParams()
    if method == "integrator":
        return linearize(p, state, force, dt=p.dt)
    if method == "zoh":
        import control  # lazy: python-control imports matplotlib, scipy.signal (1.5 CPU-s)

        return control.c2d(linearize(p, state, force), p.dt, method="zoh")
    raise ConfigError(f"method: expected 'integrator' or 'zoh', got {method!r}")


def upright_closed_form(params: CartPoleParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` at the upright equilibrium from the closed-form formula (for checks and docs).

    With ``M = m_c + m_p``, ``l`` the half-length, ``d = l (4/3 - m_p / M)`` and pole friction
    ``mu_p`` (Coulomb cart friction has no first-order effect at rest)::

        A[3,2] = g / d                  A[3,3] = -mu_p / (m_p l d)
        A[1,2] = -(m_p l / M) A[3,2]    A[1,3] = -(m_p l / M) A[3,3]
        B[3]   = -1 / (M d)             B[1]   = 1 / M - (m_p l / M) B[3]
    """
    p = params or CartPoleParams()
    total, m, l, g = p.total_mass, p.pole_mass, p.pole_half_length, p.gravity  # noqa: E741
    d = l * (4.0 / 3.0 - m / total)
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    a[3, 2] = g / d
    a[3, 3] = -p.pole_friction / (m * l * d)
    a[1, 2] = -(m * l / total) * a[3, 2]
    a[1, 3] = -(m * l / total) * a[3, 3]
    b = np.zeros((4, 1))
    b[3, 0] = -1.0 / (total * d)
    b[1, 0] = 1.0 / total - (m * l / total) * b[3, 0]
    return a, b
