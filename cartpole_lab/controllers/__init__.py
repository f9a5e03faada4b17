"""Classical controllers: every one a :class:`ForceController` on the shared model."""

from cartpole_lab.controllers.base import (
    ContinuousForcePolicy,
    DiscreteForcePolicy,
    ForceController,
    Policy,
    wrap_angle,
)
from cartpole_lab.controllers.delay import DelayLQRController
from cartpole_lab.controllers.energy import EnergySwingUpController
from cartpole_lab.controllers.lqr import DEFAULT_Q, DEFAULT_R, LQRController
from cartpole_lab.controllers.modulation import SigmaDeltaDiscretePolicy
from cartpole_lab.controllers.mpc import MPCController
from cartpole_lab.controllers.pid import CascadedPIDController

__all__ = [
    "DEFAULT_Q",
    "DEFAULT_R",
    "CascadedPIDController",
    "ContinuousForcePolicy",
    "DelayLQRController",
    "DiscreteForcePolicy",
    "EnergySwingUpController",
    "ForceController",
    "LQRController",
    "MPCController",
    "Policy",
    "SigmaDeltaDiscretePolicy",
    "wrap_angle",
]
