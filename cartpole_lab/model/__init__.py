"""The cart-pole model: parameters, equations of motion (numpy / CasADi), linearization."""

from cartpole_lab.model.dynamics import (
    SCALAR_OPS,
    accelerations,
    derivatives,
    pole_energy,
    step,
    step_components,
    total_energy,
)
from cartpole_lab.model.linearize import (
    HANGING,
    UPRIGHT,
    linearize,
    linearize_discrete,
    upright_closed_form,
)
from cartpole_lab.model.params import INTEGRATORS, CartPoleParams
from cartpole_lab.model.symbolic import (
    SymbolicParams,
    dynamics_function,
    parametric_step_function,
    step_function,
)

__all__ = [
    "HANGING",
    "INTEGRATORS",
    "SCALAR_OPS",
    "UPRIGHT",
    "CartPoleParams",
    "SymbolicParams",
    "accelerations",
    "derivatives",
    "dynamics_function",
    "linearize",
    "linearize_discrete",
    "parametric_step_function",
    "pole_energy",
    "step",
    "step_components",
    "step_function",
    "total_energy",
    "upright_closed_form",
]
