"""CasADi functions of the cart-pole model, built from the same equations as the numpy path."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import casadi

from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import derivatives, step
from cartpole_lab.model.params import CartPoleParams

SYMBOLIC_FIELDS: tuple[str, ...] = (
    "gravity",
    "cart_mass",
    "pole_mass",
    "pole_half_length",
    "cart_friction",
    "pole_friction",
)
"""Fields of :class:`CartPoleParams` that :class:`SymbolicParams` may replace by CasADi symbols."""


class SymbolicParams:
    """The fields of a :class:`CartPoleParams`, some of them replaced by CasADi expressions.

    The equations of :mod:`cartpole_lab.model.dynamics` read parameters by attribute, so they
    accept this object wherever they accept :class:`CartPoleParams`: the same lines then give
    the dynamics as functions of the parameters too (for system identification). ``dt`` and
    ``integrator`` stay numbers.

    Parameters
    ----------
    base : CartPoleParams
        Values of the fields that are not replaced.
    symbols : mapping of str to CasADi expression
        Replacements, keyed by field name (one of :data:`SYMBOLIC_FIELDS`).
    """

    def __init__(self, base: CartPoleParams, symbols: Mapping[str, Any]) -> None:
        unknown = sorted(set(symbols) - set(SYMBOLIC_FIELDS))
        if unknown:
            raise ConfigError(
                f"SymbolicParams: cannot make {', '.join(unknown)} symbolic; "
                f"possible fields are {', '.join(SYMBOLIC_FIELDS)}"
            )
        for name, value in base.to_dict().items():
            setattr(self, name, symbols.get(name, value))

    # the derived quantities, computed by CartPoleParams' own definitions
    total_mass = CartPoleParams.total_mass
    pole_mass_length = CartPoleParams.pole_mass_length


@functools.lru_cache(maxsize=64)
def dynamics_function(params: CartPoleParams | None = None) -> casadi.Function:
    """``f(state[4], force) -> state_dot[4]``: the continuous dynamics as a ``casadi.Function``."""
    p = params or CartPoleParams()
    s = casadi.SX.sym("state", 4)
    u = casadi.SX.sym("force")
    return casadi.Function(
        "cartpole_dynamics", [s, u], [derivatives(s, u, p)], ["state", "force"], ["state_dot"]
    )


@functools.lru_cache(maxsize=64)
def step_function(params: CartPoleParams | None = None) -> casadi.Function:
    """``F(state[4], force) -> next_state[4]``: one step of ``params.integrator`` over ``params.dt``."""
    p = params or CartPoleParams()
    s = casadi.SX.sym("state", 4)
    u = casadi.SX.sym("force")
    return casadi.Function("cartpole_step", [s, u], [step(s, u, p)], ["state", "force"], ["next_state"])


def parametric_step_function(params: CartPoleParams, names: Sequence[str]) -> casadi.Function:
    """``F(state[4], force, theta[len(names)]) -> next_state[4]``: the step with free parameters.

    ``theta`` holds the values of the fields ``names`` (of :data:`SYMBOLIC_FIELDS`, in that
    order); the other fields are those of ``params``.
    """
    s = casadi.SX.sym("state", 4)
    u = casadi.SX.sym("force")
    theta = casadi.SX.sym("theta", len(names))
    sym = SymbolicParams(params, {n: theta[i] for i, n in enumerate(names)})
    return casadi.Function(
        "cartpole_step_parametric",
        [s, u, theta],
        [step(s, u, sym)],  # type: ignore[arg-type]
        ["state", "force", "theta"],
        ["next_state"],
    )
