"""``safe(policy, filter)``: any policy with a safety filter between it and the plant."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cartpole_lab.controllers.base import PolicyInterface
from cartpole_lab.safety.base import FilterStep, SafetyFilter
from cartpole_lab.safety.factory import make_filter
from cartpole_lab.safety.limits import SafetyConfig
from cartpole_lab.safety.wrappers import observed_states


class SafePolicy:
    """A policy whose actions pass through a safety filter (``act`` / ``act_batch`` / ``reset``).

    The policy's action is mapped to its force (a discrete action's ``forces[i]``, or the
    continuous force), filtered, and mapped back to the action of the safe force. The last
    step's :class:`~cartpole_lab.safety.base.FilterStep` is :attr:`last`; :attr:`interventions`
    and :attr:`steps` count over the policy's life.

    Parameters
    ----------
    policy : Policy
        Any policy of the project (``act_batch(obs) -> actions``).
    filter : SafetyFilter
        The filter (its ``forces``, when set, are the discrete task's allowed forces).
    forces : sequence of float, optional
        The force of each discrete action, in action order; by default the policy's declared
        ones (``policy.interface.forces``) or the filter's.
    observation : {"state", "angle", "trig"}
        The observation layout the policy acts on.
    """

    def __init__(
        self, policy: Any, filter: SafetyFilter, forces: Any = None, observation: str = "state"
    ) -> None:
        self.policy = policy
        self.filter = filter
        interface: PolicyInterface | None = getattr(policy, "interface", None)
        if forces is None and interface is not None and interface.action == "discrete":
            forces = interface.forces
        if forces is None and filter.forces is not None:
            forces = filter.forces
        self.action_forces = None if forces is None else np.asarray(forces, dtype=np.float64)
        self.observation = observation
        self.name = f"{getattr(policy, 'name', type(policy).__name__)}+{filter.name}"
        if interface is not None:
            self.interface = interface
        self.last: FilterStep | None = None
        self.steps = 0
        self.interventions = 0
        self.fallbacks = 0

    def reset(self, n: int = 1) -> None:
        """Start ``n`` episodes: the policy's and the filter's."""
        if hasattr(self.policy, "reset"):
            self.policy.reset(n)
        self.filter.reset(n)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Safe actions for a batch of observations."""
        o = np.atleast_2d(np.asarray(obs))
        actions = np.asarray(self.policy.act_batch(o))
        n = len(o)
        if self.action_forces is None:
            proposed = actions.reshape(n).astype(np.float64)
        else:
            proposed = self.action_forces[actions.reshape(n).astype(np.int64)]
        out = self.filter.filter_batch(observed_states(o, self.observation), proposed)
        self.last = out
        self.steps += n
        self.interventions += int(out.intervened.sum())
        self.fallbacks += int(out.fallback.sum())
        if self.action_forces is None:
            return out.forces.reshape(actions.shape).astype(
                actions.dtype if actions.dtype.kind == "f" else np.float64
            )
        safe: np.ndarray = np.abs(out.forces[:, None] - self.action_forces[None, :]).argmin(axis=1)
        return safe.astype(actions.dtype)

    def act(self, obs: np.ndarray) -> Any:
        """Safe action for one observation."""
        action = self.act_batch(np.asarray(obs)[None])[0]
        return action.item() if np.ndim(action) == 0 else action


def safe(
    policy: Any,
    filter: SafetyFilter | SafetyConfig | Mapping[str, Any] | str,
    forces: Any = None,
    observation: str = "state",
) -> SafePolicy:
    """``policy`` behind a safety filter: a :class:`SafePolicy`.

    ``filter`` is a built :class:`~cartpole_lab.safety.base.SafetyFilter`, or a declaration
    (``"mpsf"``, ``"cbf"``, a :class:`~cartpole_lab.safety.limits.SafetyConfig` or its mapping)
    built on CartPole-v1's model and limits, with the discrete ``forces`` when given.
    """
    if not isinstance(filter, SafetyFilter):
        filter = make_filter(filter, forces=forces)
    return SafePolicy(policy, filter, forces, observation)
