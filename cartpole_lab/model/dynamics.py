"""The cart-pole's equations of motion, written once and run by numpy, by CasADi, or on floats.

The equations are those of Florian (2007), "Correct equations for the dynamics of the cart-pole
system", with Coulomb friction between cart and track (coefficient ``mu_c``) and viscous
friction at the pivot (``mu_p``). With both coefficients at zero they reduce to the equations of
Barto, Sutton and Anderson (1983) that Gymnasium's ``CartPole-v1`` integrates, and they are
written so that in that case every floating-point operation is the one Gymnasium performs.

Conventions: state ``[x, x_dot, theta, theta_dot]``, ``theta = 0`` upright, positive ``theta``
leans towards positive ``x``; force on the cart in newtons, positive towards positive ``x``.

The normal force between cart and track, ``N_c``, is assumed positive (the cart never lifts off
its rail), so ``sgn(N_c x_dot) = sgn(x_dot)``. This holds whenever
``(m_c + m_p) g > m_p l (theta_ddot sin(theta) + theta_dot^2 cos(theta))``, i.e. for all motions
short of a pole whipping around at many revolutions per second.

All functions take an *ops* namespace that provides ``sin``, ``cos`` and ``sign``: the ``numpy``
module, the ``casadi`` module, or :data:`SCALAR_OPS` (the ``math`` module on Python floats, the
fastest path for one environment). The parameters are read by attribute, so a
:class:`cartpole_lab.model.SymbolicParams` (some fields CasADi symbols) gives the same equations as
functions of the parameters, for system identification.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from cartpole_lab.model.params import CartPoleParams

SCALAR_OPS = SimpleNamespace(
    sin=math.sin,
    cos=math.cos,
    sign=lambda v: 1.0 if v > 0 else (-1.0 if v < 0 else 0.0),
)
"""Operations on Python floats (``math``), for the single-environment fast path."""

State = tuple[Any, Any, Any, Any]


def accelerations(
    x_dot: Any, theta: Any, theta_dot: Any, force: Any, params: CartPoleParams, ops: Any
) -> tuple[Any, Any]:
    """Cart and pole accelerations ``(x_ddot, theta_ddot)`` for the given state components.

    Parameters
    ----------
    x_dot, theta, theta_dot : float, ndarray or CasADi expression
        State components (the cart position does not enter the dynamics).
    force : same kind
        Force on the cart, N.
    params : CartPoleParams
        Physical constants.
    ops : namespace
        Provides ``sin``, ``cos`` and ``sign`` for the kind of the inputs.
    """
    g = params.gravity
    m_p = params.pole_mass
    total = params.total_mass
    l = params.pole_half_length  # noqa: E741 - the textbook symbol
    ml = params.pole_mass_length
    mu_c = params.cart_friction
    mu_p = params.pole_friction

    sin_t = ops.sin(theta)
    cos_t = ops.cos(theta)
    if mu_c.__class__ is float and mu_p.__class__ is float and mu_c == 0.0 and mu_p == 0.0:
        # Friction-free: the same result as the general lines below with mu_c = mu_p = 0, without
        # their zero terms (Gymnasium's exact operations, and fewer of them).
        temp = (force + ml * (theta_dot * theta_dot) * sin_t) / total
        theta_acc = (g * sin_t - cos_t * temp) / (l * (4.0 / 3.0 - m_p * (cos_t * cos_t) / total))
        return temp - ml * theta_acc * cos_t / total, theta_acc
    slip = ops.sign(x_dot) * mu_c  # sgn(N_c x_dot) mu_c with N_c > 0

    # Florian (2007), eq. (21) with N_c > 0; the operations for mu_c = mu_p = 0 are Gymnasium's.
    temp = (force + ml * (theta_dot * theta_dot) * (sin_t + slip * cos_t)) / total
    theta_acc = (g * sin_t - cos_t * temp + cos_t * (slip * g) - mu_p * theta_dot / ml) / (
        l * (4.0 / 3.0 - m_p * (cos_t * (cos_t - slip)) / total)
    )
    # eq. (22)-(23), with the normal force N_c = total g - ml (theta_acc sin + theta_dot^2 cos)
    # substituted (its theta_dot^2 part is already inside ``temp``).
    x_acc = temp - ml * theta_acc * cos_t / total - slip * (g - ml * theta_acc * sin_t / total)
    return x_acc, theta_acc


def derivatives_components(state: State, force: Any, params: CartPoleParams, ops: Any) -> State:
    """Time derivative of the state, component by component."""
    _, x_dot, theta, theta_dot = state
    x_acc, theta_acc = accelerations(x_dot, theta, theta_dot, force, params, ops)
    return (x_dot, x_acc, theta_dot, theta_acc)


def step_components(state: State, force: Any, params: CartPoleParams, ops: Any) -> State:
    """One time step of ``params.integrator``, the force held constant over the step."""
    x, x_dot, theta, theta_dot = state
    tau = params.dt
    if params.integrator == "euler":
        x_acc, theta_acc = accelerations(x_dot, theta, theta_dot, force, params, ops)
        return (
            x + tau * x_dot,
            x_dot + tau * x_acc,
            theta + tau * theta_dot,
            theta_dot + tau * theta_acc,
        )
    if params.integrator == "semi-implicit":
        x_acc, theta_acc = accelerations(x_dot, theta, theta_dot, force, params, ops)
        x_dot = x_dot + tau * x_acc
        theta_dot = theta_dot + tau * theta_acc
        return (x + tau * x_dot, x_dot, theta + tau * theta_dot, theta_dot)
    # rk4
    k1 = derivatives_components(state, force, params, ops)
    k2 = derivatives_components(_axpy(state, 0.5 * tau, k1), force, params, ops)
    k3 = derivatives_components(_axpy(state, 0.5 * tau, k2), force, params, ops)
    k4 = derivatives_components(_axpy(state, tau, k3), force, params, ops)
    sixth = tau / 6.0
    return tuple(
        s + sixth * (a + 2.0 * b + 2.0 * c + d) for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    )


def _axpy(state: State, h: float, slope: State) -> State:
    return tuple(s + h * k for s, k in zip(state, slope, strict=True))


def _is_casadi(value: Any) -> bool:
    module = type(value).__module__
    return module.startswith("casadi")


def _apply(fn: Any, state: Any, force: Any, params: CartPoleParams) -> Any:
    if _is_casadi(state) or _is_casadi(force):
        import casadi

        comps = tuple(state[i] for i in range(4))
        return casadi.vertcat(*fn(comps, force, params, casadi))
    arr = np.asarray(state, dtype=np.float64)
    if arr.shape[-1:] != (4,):
        raise ValueError(f"state: expected shape (4,) or (N, 4), got {arr.shape}")
    f = np.asarray(force, dtype=np.float64)
    comps = (arr[..., 0], arr[..., 1], arr[..., 2], arr[..., 3])
    parts = fn(comps, f, params, np)
    out = np.empty((*np.broadcast_shapes(arr.shape[:-1], f.shape), 4))
    for i, part in enumerate(parts):
        out[..., i] = part
    return out


def derivatives(state: Any, force: Any, params: CartPoleParams | None = None) -> Any:
    """Continuous-time dynamics ``d/dt [x, x_dot, theta, theta_dot]``.

    Parameters
    ----------
    state : array_like of shape (4,) or (N, 4), or a CasADi vector of length 4
        The state(s).
    force : float, array_like of shape (N,), or CasADi scalar
        Force on the cart, N.
    params : CartPoleParams, optional
        Physical constants (CartPole-v1's by default).

    Returns
    -------
    ndarray of the state's shape, or a CasADi column vector.
    """
    return _apply(derivatives_components, state, force, params or CartPoleParams())


def step(state: Any, force: Any, params: CartPoleParams | None = None) -> Any:
    """State after one time step ``params.dt`` of ``params.integrator``.

    Same arguments and return shapes as :func:`derivatives`. With default parameters this is
    Gymnasium CartPole-v1's transition for ``force = +-10``.
    """
    return _apply(step_components, state, force, params or CartPoleParams())


def pole_energy(state: Any, params: CartPoleParams | None = None) -> Any:
    """Mechanical energy of the pole about its pivot frame, J, zero when hanging at rest.

    ``E = (2/3) m l^2 theta_dot^2 + m g l (1 + cos(theta))``: the kinetic energy of rotation of
    a uniform rod about its pivot (inertia ``(4/3) m l^2``) plus its potential energy. Equals
    ``2 m g l`` upright at rest.
    """
    p = params or CartPoleParams()
    s = np.asarray(state, dtype=np.float64)
    theta, theta_dot = s[..., 2], s[..., 3]
    m, l, g = p.pole_mass, p.pole_half_length, p.gravity  # noqa: E741
    return (2.0 / 3.0) * m * l * l * theta_dot**2 + m * g * l * (1.0 + np.cos(theta))


def total_energy(state: Any, params: CartPoleParams | None = None) -> Any:
    """Total mechanical energy of cart and pole, J (potential zero at the pivot's height).

    Kinetic energy of the cart, translational kinetic energy of the pole's centre of mass,
    rotational energy of the pole about its centre (inertia ``m l^2 / 3``), and the pole's
    potential energy ``m g l cos(theta)``. Conserved by the friction-free dynamics with no force.
    """
    p = params or CartPoleParams()
    s = np.asarray(state, dtype=np.float64)
    x_dot, theta, theta_dot = s[..., 1], s[..., 2], s[..., 3]
    m, mc, l, g = p.pole_mass, p.cart_mass, p.pole_half_length, p.gravity  # noqa: E741
    # centre of mass of the pole: (x + l sin th, l cos th)
    vx = x_dot + l * np.cos(theta) * theta_dot
    vy = -l * np.sin(theta) * theta_dot
    kinetic = 0.5 * mc * x_dot**2 + 0.5 * m * (vx**2 + vy**2) + 0.5 * (m * l * l / 3.0) * theta_dot**2
    return kinetic + m * g * l * np.cos(theta)
