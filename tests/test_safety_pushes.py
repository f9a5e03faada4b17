"""The predictive filter certifies against the environment's pushes (``pushes = "auto"``): a random
policy on the short track, kicked, stays on it; certified against the nominal model alone, it leaves."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab.envs.registration import register_envs
from cartpole_lab.errors import ConfigError
from cartpole_lab.safety import PredictiveSafetyFilter, SafetyLimits, filter_for_env

KICKED = {"x_limit": 1.0, "random_pushes": {"rate": 2.0, "magnitude": 0.3, "target": "pole"}}


def _track_violations(pushes: str) -> int:
    register_envs()
    envs = gym.make_vec(
        "cartpole_lab/Balance-v0",
        num_envs=16,
        vectorization_mode="vector_entry_point",
        **KICKED,
        safety={"filter": "mpsf", "tighten": 0.2, "pushes": pushes},
    )
    try:
        rng = np.random.default_rng(0)
        envs.reset(seed=0)
        for _ in range(500):
            envs.step(rng.integers(2, size=16))
        return int(envs.stats.track)
    finally:
        envs.close()


@pytest.mark.slow
def test_the_filter_robust_to_the_pushes_keeps_a_kicked_random_policy_on_the_track() -> None:
    assert _track_violations("auto") == 0
    assert _track_violations("ignore") > 0  # the nominal certificate: a kick knocks the cart off


def test_the_filter_takes_the_push_bound_from_the_environment() -> None:
    register_envs()
    env = gym.make("cartpole_lab/Balance-v0", **KICKED)
    try:
        robust = filter_for_env(env, {"filter": "mpsf"})
        assert isinstance(robust, PredictiveSafetyFilter) and robust.disturbances == (("pole", 0.3),)
        nominal = filter_for_env(env, {"filter": "mpsf", "pushes": "ignore"})
        assert isinstance(nominal, PredictiveSafetyFilter) and nominal.disturbances == ()
    finally:
        env.close()
    # a kicked state's margin is the smallest of the kicked ones: never above the nominal margin
    flt = PredictiveSafetyFilter(
        robust.params, SafetyLimits(x_max=1.0), forces=(-10.0, 10.0), disturbances=[("pole", 0.3)]
    )
    z = np.array([[0.5, 0.5, 0.05, 0.2], [0.0, 0.0, 0.0, 0.0]])
    f, prev = np.array([10.0, -10.0]), np.zeros(2)
    assert (flt.margins(z, f, prev) <= flt.nominal_margins(z, f, prev)).all()
    with pytest.raises(ConfigError, match="disturbances"):
        PredictiveSafetyFilter(robust.params, SafetyLimits(), disturbances=[("wheel", 1.0)])
