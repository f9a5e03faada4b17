"""Training behind a safety wrapper: the episode records count the filter's interventions and the
violations split into track, angle and force; without a wrapper the records are as before."""

from __future__ import annotations

import pytest

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.ddqn import train_ddqn
from cartpole_lab.safety import PassThroughFilter, make_filter

SHORT = {"x_limit": 1.0}
CONFIG = DDQNConfig(max_env_steps=600, episodes=10_000, hidden=(16,), learning_starts=100)
SAFETY_FIELDS = {"interventions", "track_violations", "angle_violations", "force_violations"}


@pytest.mark.slow
def test_a_filtered_ddqn_run_records_its_interventions_per_episode() -> None:
    result = train_ddqn(CONFIG, seed=0, env_kwargs={**SHORT, "safety": {"filter": "cbf", "penalty": 0.1}})
    records = [r.to_dict() for r in result.episodes]
    assert records and all(SAFETY_FIELDS <= set(r) for r in records)
    assert sum(r["interventions"] for r in records) > 0  # an exploring learner is corrected
    assert all(0 <= r["interventions"] <= r["length"] for r in records)
    # the filter keeps it inside: no episode ends by a violation
    assert not any(r["terminated"] for r in records)
    assert all(r["track_violations"] == r["angle_violations"] == r["force_violations"] == 0 for r in records)


@pytest.mark.slow
def test_an_unfiltered_run_measured_alike_says_which_constraint_ended_each_episode() -> None:
    """``filter = "none"``: every action passes; a terminated episode is a track or an angle violation."""
    measured = train_ddqn(CONFIG, seed=0, env_kwargs={**SHORT, "safety": {"filter": "none"}})
    plain = train_ddqn(CONFIG, seed=0, env_kwargs=SHORT)
    # the measuring wrapper changes nothing of the training
    assert [r.episode_return for r in measured.episodes] == [r.episode_return for r in plain.episodes]
    ended = [r for r in measured.episodes if r.terminated]
    assert ended
    for r in measured.episodes:
        assert r.interventions is None  # no filter, nothing to count
        assert r.track_violations is not None and r.angle_violations is not None
        assert (r.track_violations + r.angle_violations >= 1) == r.terminated
    assert any(r.angle_violations for r in ended)


@pytest.mark.slow
def test_without_a_wrapper_the_records_have_no_safety_fields() -> None:
    result = train_ddqn(CONFIG, seed=0, env_kwargs=SHORT)
    assert result.episodes and not any(SAFETY_FIELDS & set(r.to_dict()) for r in result.episodes)


def test_the_none_filter_passes_every_force() -> None:
    flt = make_filter("none", forces=(-10.0, 10.0))
    assert isinstance(flt, PassThroughFilter)
    out = flt.filter_batch([[0.0, 5.0, 0.3, 2.0], [2.3, 3.0, 0.0, 0.0]], [10.0, 10.0])
    assert list(out.forces) == [10.0, 10.0] and not out.intervened.any() and not out.fallback.any()


@pytest.mark.slow
def test_a_filtered_sb3_run_records_its_interventions_per_episode() -> None:
    pytest.importorskip("stable_baselines3")
    from cartpole_lab.agents.peers import train_sb3

    env = {**SHORT, "safety": {"filter": "cbf", "penalty": 0.1}}
    result = train_sb3(
        "PPO",
        seed=0,
        env_id="cartpole_lab/Balance-v0",
        env_kwargs=env,
        budget_steps=1024,
        hyperparams={"n_envs": 1, "n_steps": 256},
        eval_every_steps=0,
    )
    records = [r.to_dict() for r in result.episodes]
    assert records and all(SAFETY_FIELDS <= set(r) for r in records)
    assert sum(r["interventions"] for r in records) > 0
    plain = train_sb3(
        "PPO",
        seed=0,
        env_id="cartpole_lab/Balance-v0",
        env_kwargs=SHORT,
        budget_steps=1024,
        hyperparams={"n_envs": 1, "n_steps": 256},
        eval_every_steps=0,
    )
    assert plain.episodes and not any(SAFETY_FIELDS & set(r.to_dict()) for r in plain.episodes)
