"""cartpole-lab: classical control and reinforcement learning on one cart-pole model.

The public API::

    from cartpole_lab import CartPoleParams, linearize, load_policy, evaluate, compare
"""

from cartpole_lab._version import __version__
from cartpole_lab.controllers import LQRController
from cartpole_lab.envs import ENV_IDS, Effects  # (importing registers the environments)
from cartpole_lab.errors import PolicyLoadError, UnknownPolicyError
from cartpole_lab.evaluation import EvaluationResult, evaluate
from cartpole_lab.interactive import compare
from cartpole_lab.model import CartPoleParams, linearize, linearize_discrete
from cartpole_lab.policies import known_policies, load_policy, register_policy

__all__ = [
    "ENV_IDS",
    "CartPoleParams",
    "Effects",
    "EvaluationResult",
    "LQRController",
    "PolicyLoadError",
    "UnknownPolicyError",
    "__version__",
    "compare",
    "evaluate",
    "known_policies",
    "linearize",
    "linearize_discrete",
    "load_policy",
    "register_policy",
]
