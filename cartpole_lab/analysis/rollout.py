"""Batched closed-loop rollouts on the model, for analyses that need no Gymnasium env.

A thin loop around :func:`cartpole_lab.model.step`: N initial states advance side by side, the
policy sees the state (angle wrapped, optionally noisy) and its action becomes a force on a plant
whose parameters may differ from the controller's. Instead of whole trajectories (which would not
fit in memory for large grids) it keeps per-episode aggregates that success criteria need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_lab.controllers.base import (
    ContinuousForcePolicy,
    DiscreteForcePolicy,
    ForceController,
    wrap_angle,
)
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.dynamics import step
from cartpole_lab.model.params import CartPoleParams


@dataclass
class RolloutSummary:
    """Per-episode aggregates of a batched rollout (arrays of length N).

    Attributes
    ----------
    final_state : ndarray (N, 4)
        State after the last step (angle wrapped).
    max_abs_x : ndarray (N,)
        Largest ``|x|`` over the rollout (initial state included).
    max_abs_theta : ndarray (N,)
        Largest ``|wrap(theta)|`` over the rollout.
    last_unsettled : ndarray of int (N,)
        Index of the last state (0 = initial) with ``|wrap(theta)| > upright_angle``, -1 if none:
        from state ``last_unsettled + 1`` on, the pole stayed upright.
    effort : ndarray (N,)
        ``sum F^2 dt`` of the policy's force (disturbances excluded), N^2 s.
    impulse : ndarray (N,)
        ``sum |F| dt`` of the policy's force, N s.
    max_abs_force : ndarray (N,)
        Largest ``|F|`` the policy applied.
    states : ndarray (steps + 1, N, 4) or None
        The trajectory, when ``record=True``.
    forces : ndarray (steps, N) or None
        The policy's forces, when ``record=True``.
    """

    final_state: np.ndarray
    max_abs_x: np.ndarray
    max_abs_theta: np.ndarray
    last_unsettled: np.ndarray
    effort: np.ndarray
    impulse: np.ndarray
    max_abs_force: np.ndarray
    states: np.ndarray | None = None
    forces: np.ndarray | None = None


def policy_forces(
    policy: Any, obs: np.ndarray, action: str | None = None, forces: np.ndarray | None = None
) -> np.ndarray:
    """Forces, N, shape ``(N,)``, that ``policy`` applies for observations ``obs[N, 4]``.

    A :class:`ForceController` gives its force; the discrete / continuous adapters are decoded
    through their own force tables; any other policy needs ``action`` (``"discrete"``, with
    ``forces`` the force of each action index, or ``"continuous"``, action = force in N).
    """
    if isinstance(policy, ForceController):
        return policy.force_batch(obs)
    if isinstance(policy, DiscreteForcePolicy):
        return policy.forces[np.asarray(policy.act_batch(obs), dtype=np.int64)]
    if isinstance(policy, ContinuousForcePolicy) or action == "continuous":
        return np.asarray(policy.act_batch(obs), dtype=np.float64).reshape(len(obs))
    if action == "discrete":
        if forces is None:
            raise ConfigError("forces: required to decode the actions of a discrete policy")
        return np.asarray(forces, dtype=np.float64)[np.asarray(policy.act_batch(obs), dtype=np.int64)]
    raise ConfigError(f"action: expected 'discrete' or 'continuous' for a generic policy, got {action!r}")


def simulate(
    policy: Any,
    initial_states: np.ndarray,
    steps: int,
    *,
    plant: CartPoleParams | None = None,
    action: str | None = None,
    forces: Any = None,
    upright_angle: float = 0.2,
    obs_noise_std: Any = 0.0,
    disturbance: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    record: bool = False,
) -> RolloutSummary:
    """Run ``policy`` from each initial state for ``steps`` steps of the plant.

    Parameters
    ----------
    policy : ForceController, adapter or Policy
        See :func:`policy_forces`; its ``reset(N)`` is called first when it has one.
    initial_states : ndarray (N, 4)
        Start states.
    steps : int
        Number of steps (no early termination: criteria are applied to the aggregates).
    plant : CartPoleParams, optional
        The true plant (CartPole-v1's by default); may differ from the controller's model.
    action, forces
        How to decode a generic policy's actions (see :func:`policy_forces`); for
        ``action="discrete"`` the default force table is ``(-force_mag, +force_mag)`` of ``plant``.
    upright_angle : float
        Threshold, rad, of :attr:`RolloutSummary.last_unsettled`.
    obs_noise_std : float or sequence of 4 floats
        Standard deviation of Gaussian sensor noise added to each observation component.
    disturbance : ndarray (steps,) or (steps, N), optional
        Extra force on the plant, N, at each step (pushes), unseen by the policy.
    rng : numpy.random.Generator, optional
        Source of the sensor noise (required when ``obs_noise_std`` is not zero).
    record : bool
        Keep the full trajectory and forces.
    """
    p = plant or CartPoleParams()
    state = np.array(initial_states, dtype=np.float64)
    if state.ndim != 2 or state.shape[1] != 4:
        raise ValueError(f"initial_states: expected shape (N, 4), got {state.shape}")
    if steps < 0:
        raise ConfigError(f"steps: expected a non-negative integer, got {steps!r}")
    if action not in (None, "discrete", "continuous"):
        raise ConfigError(f"action: expected 'discrete', 'continuous' or None, got {action!r}")
    n = len(state)
    noise = np.broadcast_to(np.asarray(obs_noise_std, dtype=np.float64), (4,))
    noisy = bool(np.any(noise > 0))
    if noisy and rng is None:
        raise ValueError("rng: a numpy Generator is required for sensor noise")
    table = None
    if action == "discrete" and not isinstance(policy, (ForceController, DiscreteForcePolicy)):
        table = np.asarray(forces if forces is not None else (-p.force_mag, p.force_mag), dtype=np.float64)
    push = None
    if disturbance is not None:
        push = np.asarray(disturbance, dtype=np.float64)
        if push.shape not in ((steps,), (steps, n)):
            raise ValueError(f"disturbance: expected shape ({steps},) or ({steps}, {n}), got {push.shape}")
    if hasattr(policy, "reset"):
        policy.reset(n)

    state[:, 2] = wrap_angle(state[:, 2])
    max_abs_x = np.abs(state[:, 0])
    max_abs_theta = np.abs(state[:, 2])
    last_unsettled = np.where(max_abs_theta > upright_angle, 0, -1)
    effort = np.zeros(n)
    impulse = np.zeros(n)
    max_abs_force = np.zeros(n)
    states = np.empty((steps + 1, n, 4)) if record else None
    applied = np.empty((steps, n)) if record else None
    if states is not None:
        states[0] = state
    obs = np.empty_like(state)
    for t in range(steps):
        obs[:] = state
        if noisy and rng is not None:  # checked above: noise needs a generator
            obs += rng.normal(size=state.shape) * noise
        u = policy_forces(policy, obs, action, table)
        effort += u * u * p.dt
        impulse += np.abs(u) * p.dt
        np.maximum(max_abs_force, np.abs(u), out=max_abs_force)
        if applied is not None:
            applied[t] = u
        if push is not None:
            u = u + push[t]
        state = step(state, u, p)
        state[:, 2] = wrap_angle(state[:, 2])
        np.maximum(max_abs_x, np.abs(state[:, 0]), out=max_abs_x)
        abs_theta = np.abs(state[:, 2])
        np.maximum(max_abs_theta, abs_theta, out=max_abs_theta)
        last_unsettled[abs_theta > upright_angle] = t + 1
        if states is not None:
            states[t + 1] = state
    return RolloutSummary(
        final_state=state,
        max_abs_x=max_abs_x,
        max_abs_theta=max_abs_theta,
        last_unsettled=last_unsettled,
        effort=effort,
        impulse=impulse,
        max_abs_force=max_abs_force,
        states=states,
        forces=applied,
    )
