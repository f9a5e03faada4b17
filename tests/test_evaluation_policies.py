"""evaluate_policies: several policies on the same episodes in one vector env, the numbers of evaluate."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.agents import QNetworkPolicy
from cartpole_lab.evaluation import EvaluationResult, evaluate, evaluate_policies

FIELDS = (
    "returns",
    "lengths",
    "terminated",
    "truncated",
    "control_effort",
    "max_abs_x",
    "max_abs_theta",
    "time_to_upright",
)


def assert_same(batched: EvaluationResult, alone: EvaluationResult) -> None:
    assert (batched.env_id, batched.seed, batched.episodes) == (alone.env_id, alone.seed, alone.episodes)
    for name in FIELDS:
        a, b = getattr(batched, name), getattr(alone, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name  # bit for bit, NaN included


def q_networks(count: int) -> list[QNetworkPolicy]:
    rng = np.random.default_rng(0)
    sizes = ((4, 16), (16,), (16, 2), (2,))
    return [QNetworkPolicy([rng.normal(0.0, 0.5, s).astype(np.float32) for s in sizes]) for _ in range(count)]


def test_gymnasium_cartpole_blocks_start_the_same_episodes() -> None:
    policies = [*q_networks(5), load_policy("lqr")]
    results = evaluate_policies(policies, "CartPole-v1", episodes=7, seed=3)
    assert len(results) == len(policies)
    for policy, batched in zip(policies, results, strict=True):
        assert_same(batched, evaluate(policy, "CartPole-v1", episodes=7, seed=3))
    assert len({r.returns.tobytes() for r in results}) > 1  # the policies differ, so do their episodes


@pytest.mark.parametrize(
    ("env_id", "options"),
    [
        ("balance", {"randomize": {"pole_mass": [0.05, 0.5], "dt": [0.01, 0.03]}, "force_noise": 2.0}),
        ("balance-continuous", {"sensor_noise": 0.01, "random_pushes": {"rate": 1.0, "magnitude": 0.5}}),
        ("swingup", {}),
    ],
)
def test_cartpole_lab_envs_with_effects(env_id: str, options: dict) -> None:
    forces = (-10.0, 0.0, 10.0) if env_id == "swingup" else None
    lqr = load_policy("lqr", forces=forces) if forces else load_policy("lqr")
    policies = [lqr, load_policy("pid"), lqr]
    results = evaluate_policies(policies, env_id, episodes=4, seed=10, **options)
    for policy, batched in zip(policies, results, strict=True):
        assert_same(batched, evaluate(policy, env_id, episodes=4, seed=10, **options))


def test_a_stateful_policy_twice_keeps_a_state_per_block() -> None:
    pid = load_policy("pid")  # an integrator: state per episode
    results = evaluate_policies([pid, pid], "balance", episodes=3, seed=0, force_limit=5.0)
    alone = evaluate(pid, "balance", episodes=3, seed=0, force_limit=5.0)
    for batched in results:
        assert_same(batched, alone)


def test_no_policies_and_bad_episodes() -> None:
    assert evaluate_policies([], "CartPole-v1", episodes=3) == []
    with pytest.raises(ValueError, match="episodes"):
        evaluate_policies(q_networks(1), "CartPole-v1", episodes=0)
