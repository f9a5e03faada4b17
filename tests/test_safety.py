"""The safety filters: safe actions pass, unsafe ones are replaced, the constraints hold on the true
nonlinear model, the barrier condition holds at every step, and a filtered learner never leaves."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cartpole_lab.agents import DDQNConfig
from cartpole_lab.agents.ddqn import train_ddqn
from cartpole_lab.cli import main
from cartpole_lab.envs import register_envs
from cartpole_lab.errors import ConfigError
from cartpole_lab.model import CartPoleParams, step
from cartpole_lab.policies import load_policy
from cartpole_lab.safety import (
    BarrierSafetyFilter,
    PredictiveSafetyFilter,
    SafeAction,
    SafetyConfig,
    SafetyLimits,
    SafetyStats,
    make_filter,
    safe,
)
from cartpole_lab.safety.evaluate import evaluate_safety

PARAMS = CartPoleParams()
SHORT = SafetyLimits(x_max=1.0)
DISCRETE = (-10.0, 10.0)


def _filter(index: int, limits: SafetyLimits = SHORT):
    """0, 1: predictive (continuous, discrete); 2, 3: barrier (continuous, discrete)."""
    kind = PredictiveSafetyFilter if index < 2 else BarrierSafetyFilter
    return kind(PARAMS, limits, forces=DISCRETE if index % 2 else None)


@pytest.mark.parametrize("index", range(4))
def test_a_safe_action_is_left_unchanged(index: int) -> None:
    flt = _filter(index)
    lqr = load_policy("lqr").controller
    state = np.array([0.02, -0.01, 0.01, 0.0])
    proposal = float(lqr.force(state)) if flt.forces is None else 10.0 * np.sign(lqr.force(state))
    force, info = flt.filter(state, proposal)
    assert force == pytest.approx(proposal)
    assert not info["intervened"] and not info["fallback"]


SLOW = pytest.mark.slow


@pytest.mark.parametrize(
    "index, share",
    [pytest.param(0, 0.5, marks=SLOW), (1, 0.5), pytest.param(2, 0.1, marks=SLOW), (3, 0.1)],
)
def test_from_states_heading_for_the_end_stop_the_cart_stays_on_the_track(index: int, share: float) -> None:
    """Many random states moving towards +x_max; the proposal pushes on at full force; the true
    nonlinear model (Euler, the plant's integrator) is stepped with the filtered force. The filter
    must know most of them recoverable (the barrier's safe set is smaller: a share of them)."""
    flt = _filter(index)
    rng = np.random.default_rng(7)
    n = 60
    starts = np.column_stack(
        (
            rng.uniform(0.0, 0.6, n),
            rng.uniform(0.3, 1.2, n),
            rng.uniform(-0.05, 0.05, n),
            rng.uniform(-0.2, 0.2, n),
        )
    )
    kept = flt.certified(starts)
    assert kept.mean() >= share
    states = starts[kept][:20]
    flt.reset(len(states))
    for _ in range(150):
        out = flt.filter_batch(states, np.full(len(states), 10.0))
        assert not out.fallback.any()
        states = step(states, out.forces, PARAMS)
        assert np.all(np.abs(states[:, 0]) <= SHORT.x_max)
        assert np.all(np.abs(states[:, 2]) <= SHORT.theta_max)
        assert np.all(np.abs(out.forces) <= SHORT.force_max + 1e-9)


@pytest.mark.parametrize("forces", [None, DISCRETE])
@pytest.mark.parametrize("limits", [SHORT, SafetyLimits(x_max=1.0, theta_max=None)])
def test_the_barrier_condition_holds_at_every_step(forces, limits) -> None:
    flt = BarrierSafetyFilter(PARAMS, limits, forces=forces)
    rng = np.random.default_rng(3)
    start_angle = 0.0 if limits.theta_max is not None else np.pi
    states = rng.uniform(-0.05, 0.05, (8, 4)) + np.array([0.0, 0.0, start_angle, 0.0])
    flt.reset(len(states))
    keep = 1.0 - flt.gamma
    checked = 0
    for _ in range(300):
        proposal = rng.choice([-10.0, 10.0], len(states)) if forces else rng.uniform(-10, 10, len(states))
        proposal[rng.random(len(states)) < 0.5] = 10.0  # a learner that likes one end of the track
        before = flt.barrier_values(states)
        out = flt.filter_batch(states, proposal)
        states = step(states, out.forces, PARAMS)
        after = flt.barrier_values(states)
        ok = ~out.fallback
        for name in before:
            assert np.all(after[name][ok] >= keep * before[name][ok] - 1e-9), name
        checked += int(ok.sum())
        assert np.all(np.abs(states[:, 0]) <= limits.x_max)
    assert checked > 0.95 * 300 * len(states)


@pytest.mark.slow
def test_the_filter_predicts_through_the_actuator_latency() -> None:
    """Latency 4: an always-right learner is kept on a 1 m track; without the filter it leaves."""
    register_envs()
    kwargs = {"x_limit": 1.0, "actuator_latency": 4}
    for name in ("mpsf", "cbf"):
        env = gym.make("cartpole_lab/Balance-v0", safety={"filter": name}, **kwargs)
        assert env.get_wrapper_attr("filter").latency == 4
        env.reset(seed=0)
        for _ in range(500):
            _, _, terminated, truncated, _ = env.step(1)
            assert not terminated, name
            if truncated:
                break
        assert truncated
    plain = gym.make("cartpole_lab/Balance-v0", **kwargs)
    plain.reset(seed=0)
    assert any(plain.step(1)[2] for _ in range(500))


def test_a_discrete_learners_record_says_which_actions_were_changed() -> None:
    register_envs()
    envs = gym.make_vec(
        "cartpole_lab/Balance-v0",
        num_envs=4,
        vectorization_mode="vector_entry_point",
        x_limit=1.0,
        safety={"filter": "mpsf", "penalty": 0.5},
    )
    envs.reset(seed=0)
    changed = 0
    for _ in range(200):
        _, reward, _, _, info = envs.step(np.ones(4, dtype=np.int64))
        intervened = info["safety_intervened"]
        assert np.array_equal(intervened, info["proposed_action"] != info["safe_action"])
        assert np.allclose(reward, info.get("original_reward", reward) - 0.5 * intervened)
        changed += int(intervened.sum())
    assert changed > 0
    assert envs.stats.interventions == changed
    assert envs.stats.track == 0


@pytest.mark.slow
def test_safe_wraps_any_policy() -> None:
    register_envs()
    wrapped = safe(load_policy("random"), "mpsf", forces=DISCRETE)
    result = evaluate_safety(wrapped, "balance", episodes=5, seed=0, safety=None)
    assert result.stats.violations == 0
    assert wrapped.interventions > 0
    alone = evaluate_safety(load_policy("random"), "balance", 5).returns.mean()
    assert result.summary()["mean_return"] > alone


def test_stats_count_per_thousand_steps_and_the_trend() -> None:
    stats = SafetyStats(SHORT, 0.02)
    for k in range(100):
        state = np.array([[1.5 if k < 10 else 0.0, 0.0, 0.0, 0.0]])
        stats.record(state, np.array([12.0 if k == 5 else 0.0]), np.array([k < 50]), np.array([False]), 1e-4)
    summary = stats.summary()
    assert summary["violations"] == {"track": 10, "angle": 0, "force": 1}
    assert summary["violations_per_1000"]["track"] == pytest.approx(100.0)
    assert summary["intervention_trend"] == [1.0] * 5 + [0.0] * 5
    assert summary["intervention_slope_per_window"] < 0
    assert summary["filter_ms_median"] == pytest.approx(0.1)


@pytest.mark.parametrize(
    "declared, words",
    [
        ({"filter": "mpsf", "horizon": 0}, "safety.horizon"),
        ({"filter": "mpsf", "x_max": float("inf")}, "safety.x_max"),
        ({"filter": "cbf", "x_max": float("nan")}, "safety.x_max"),
        ({"filter": "mpsf", "speed": 1}, "safety.speed: unknown key"),
        ({"filter": "mpsf", "x_max": 0.02}, "no backup keeps"),
        ({"filter": "cbf", "theta_max": 0.01}, "no backup keeps"),
    ],
)
def test_bad_declarations_are_one_line_errors(declared, words) -> None:
    register_envs()
    with pytest.raises(ConfigError, match=words):
        gym.make("cartpole_lab/Balance-v0", safety=declared)


@pytest.mark.slow
def test_eval_safety_on_the_command_line(capsys) -> None:
    assert main(["eval", "lqr", "--env", "balance", "--episodes", "3", "--safety", "cbf"]) == 0
    out = capsys.readouterr().out
    assert "violations per 1,000 steps track 0.00" in out and "filter" in out
    assert main(["eval", "lqr", "--env", "balance", "--safety", "mpsf", "--safety-option", "horizon=0"]) == 2
    assert "horizon" in capsys.readouterr().err
    assert main(["eval", "lqr", "--safety", "cbf"]) == 2  # Gymnasium's CartPole-v1 takes no filter
    assert "needs a cartpole_lab environment" in capsys.readouterr().err


def test_config_resolves_the_unset_limits_from_the_task() -> None:
    cfg = SafetyConfig.coerce({"filter": "cbf", "x_max": 1.0})
    limits = cfg.limits(2.4, 0.2, 3.0)
    assert (limits.x_max, limits.theta_max, limits.force_max) == (1.0, 0.2, 3.0)
    assert SafetyConfig.coerce({"free_angle": True}).limits(5.0, None, 10.0).theta_max is None
    assert isinstance(make_filter("cbf"), BarrierSafetyFilter)


@pytest.mark.slow
def test_a_learner_trained_with_the_filter_never_leaves_the_short_track() -> None:
    """A short seeded DDQN run on the 1 m track: filtered, no episode ends by leaving the track or
    dropping the pole (every one reaches its time limit); unfiltered, the same run's episodes do."""
    config = DDQNConfig(max_env_steps=2_000, episodes=10_000)
    base = {"x_limit": 1.0}
    filtered = train_ddqn(config, seed=0, env_kwargs={**base, "safety": {"filter": "mpsf", "penalty": 0.1}})
    unfiltered = train_ddqn(config, seed=0, env_kwargs=base)
    assert filtered.episodes and not any(e.terminated for e in filtered.episodes)
    assert any(e.terminated for e in unfiltered.episodes)


def test_a_safe_action_wrapper_keeps_the_reward_of_the_task() -> None:
    register_envs()
    env = SafeAction(gym.make("cartpole_lab/Balance-v0", x_limit=1.0), {"filter": "cbf", "penalty": 1.0})
    env.reset(seed=1)
    for _ in range(100):
        _, reward, terminated, _, info = env.step(1)
        assert info.get("original_reward", reward) == 1.0
        assert reward == (0.0 if info["safety_intervened"] else 1.0)
        assert not terminated
