"""The penalty of an intervened step: flat per step, or sized by how far the filter moved the force."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab.envs import register_envs
from cartpole_lab.errors import ConfigError

PUSHING_OUT = 10.0  # full force towards the end stop: the filter must change it near the stop


def _run_single(declared: dict, env_id: str, action) -> list[tuple[float, float, dict]]:
    register_envs()
    env = gym.make(env_id, x_limit=1.0, safety=declared)
    env.reset(seed=2)
    out = []
    for _ in range(150):
        _, reward, terminated, truncated, info = env.step(action)
        out.append((float(reward), float(info.get("original_reward", reward)), info))
        if terminated or truncated:
            break
    env.close()
    return out


@pytest.mark.parametrize("scale", ["step", "change"])
def test_a_continuous_learner_is_charged_by_the_size_of_the_change(scale: str) -> None:
    steps = _run_single(
        {"filter": "cbf", "penalty": 0.5, "penalty_scale": scale},
        "cartpole_lab/BalanceContinuous-v0",
        np.array([PUSHING_OUT], dtype=np.float32),
    )
    changed = [(r, orig, i) for r, orig, i in steps if i["safety_intervened"]]
    assert changed  # driven at the stop: the filter steps in
    for reward, original, info in steps:
        size = abs(info["safe_force"] - info["proposed_force"]) / 10.0
        expected = (0.5 * size if scale == "change" else 0.5) if info["safety_intervened"] else 0.0
        assert original - reward == pytest.approx(expected, abs=1e-9)
    if scale == "change":  # sized: steps changed by different amounts are charged differently
        assert len({round(orig - r, 6) for r, orig, _ in changed}) > 1


def test_a_discrete_flip_costs_twice_the_penalty_when_sized_by_the_change() -> None:
    register_envs()
    envs = gym.make_vec(
        "cartpole_lab/Balance-v0",
        num_envs=4,
        vectorization_mode="vector_entry_point",
        x_limit=1.0,
        safety={"filter": "cbf", "penalty": 0.25, "penalty_scale": "change"},
    )
    envs.reset(seed=0)
    charged = 0
    for _ in range(60):
        _, reward, _, _, info = envs.step(np.ones(4, dtype=np.int64))
        original = np.asarray(info.get("original_reward", reward))
        np.testing.assert_allclose(original - reward, np.where(info["safety_intervened"], 0.5, 0.0))
        charged += int(np.asarray(info["safety_intervened"]).sum())
    envs.close()
    assert charged > 0


def test_an_unknown_penalty_scale_is_a_one_line_error() -> None:
    register_envs()
    with pytest.raises(ConfigError, match=r"safety\.penalty_scale"):
        gym.make("cartpole_lab/Balance-v0", safety={"filter": "cbf", "penalty_scale": "size"})
