import numpy as np
import pytest

from cartpole_lab import known_policies, load_policy
from cartpole_lab.controllers import (
    ContinuousForcePolicy,
    DiscreteForcePolicy,
    ForceController,
    SigmaDeltaDiscretePolicy,
)

NAMES = ["lqr-continuous", "energy-lqr", "mpc", "mpc-swingup", "pid"]


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_registered_and_adapted(name):
    assert name in known_policies()
    assert isinstance(load_policy(name, action="continuous"), ContinuousForcePolicy)
    assert isinstance(load_policy(name), DiscreteForcePolicy)
    obs = np.array([[0.0, 0.0, 0.05, 0.0], [0.1, 0.0, -0.05, 0.1]])
    policy = load_policy(name, action="continuous")
    policy.reset(2)
    forces = policy.act_batch(obs)
    assert forces.shape == (2, 1) and np.all(np.abs(forces) <= 10.0)
    assert forces[0, 0] > 0 > forces[1, 0]  # every controller pushes under a leaning pole


class _Constant(ForceController):
    def __init__(self, value):
        super().__init__()
        self.value = value

    def force_batch(self, obs):
        return np.full(len(obs), self.value)


@pytest.mark.parametrize("value", [3.3, -7.5, 0.4])
def test_sigma_delta_tracks_the_force_on_average(value):
    policy = SigmaDeltaDiscretePolicy(_Constant(value), (-10.0, 0.0, 10.0))
    policy.reset(3)
    obs = np.zeros((3, 4))
    applied = np.array([policy.forces[policy.act_batch(obs)] for _ in range(200)])
    np.testing.assert_allclose(applied.mean(axis=0), value, atol=10.0 / 200 + 1e-9)
    assert np.all(np.abs(policy.error) <= 5.0)
    # plain rounding loses it
    nearest = DiscreteForcePolicy(_Constant(value), (-10.0, 0.0, 10.0))
    assert abs(nearest.forces[nearest.act(obs[0])] - value) > 0.3
