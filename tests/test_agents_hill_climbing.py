import numpy as np
import pytest

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents import HillClimbingConfig, LinearPolicy, train_hill_climbing


@pytest.mark.slow
def test_finds_a_balancing_w_on_some_seed():
    balanced = []
    for seed in range(4):
        result = train_hill_climbing(HillClimbingConfig(final_eval=False), seed=seed)
        assert isinstance(result.policy, LinearPolicy) and result.policy.weights.shape == (4, 2)
        returns = evaluate(result.policy, "CartPole-v1", episodes=20, seed=500).returns
        balanced.append(bool((returns == 500).all()))
    assert any(balanced), "no seed's best W balanced 500 steps on all 20 evaluation episodes"


@pytest.mark.slow
def test_records_and_determinism():
    cfg = HillClimbingConfig(episodes=40, episodes_per_candidate=2, eval_every=20, eval_episodes=3)
    seen = []
    a = train_hill_climbing(cfg, seed=7, callback=lambda seed, rec: seen.append((seed, rec.kind)))
    b = train_hill_climbing(cfg, seed=7)
    assert a.returns == b.returns and np.array_equal(a.policy.weights, b.policy.weights)
    assert train_hill_climbing(cfg, seed=8).returns != a.returns
    assert [r.episode for r in a.episodes] == list(range(1, len(a.episodes) + 1))
    assert a.env_steps == sum(r.length for r in a.episodes)
    assert all(r.epsilon is None and r.teacher_steps == 0 for r in a.episodes)
    assert ("episode" in {k for _, k in seen}) and all(s == 7 for s, _ in seen)
    assert [e.episode for e in a.evaluations][:3] == [0, 20, 40] or a.solved_at_episode is not None


@pytest.mark.slow
def test_report_judging_on_one_episode_is_available():
    # episodes_per_candidate=1 is the report's behaviour (defect 5): one episode per candidate.
    result = train_hill_climbing(HillClimbingConfig(episodes=30, episodes_per_candidate=1), seed=0)
    assert len(result.episodes) <= 30 and result.config["episodes_per_candidate"] == 1


def test_short_window_solved_flag():
    # With a full window the run cannot stop before 100 episodes; the report's short window can.
    cfg = HillClimbingConfig(episodes=120, solved_threshold=1.0, final_eval=False)
    assert train_hill_climbing(cfg, seed=0).solved_at_episode == 100
    short = train_hill_climbing(cfg.replace(short_window_solved=True), seed=0)
    assert short.solved_at_episode == cfg.episodes_per_candidate


def test_stop_on_solved_off_trains_the_whole_budget():
    cfg = HillClimbingConfig(episodes=120, solved_threshold=1.0, final_eval=False)
    stopped = train_hill_climbing(cfg, seed=0)
    full = train_hill_climbing(cfg.replace(stop_on_solved=False), seed=0)
    assert len(stopped.episodes) == 100 and len(full.episodes) == 120
    assert full.solved_at_episode == stopped.solved_at_episode == 100  # the first solve is kept
    assert full.returns[:100] == stopped.returns  # the same run up to the solve


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="episodes_per_candidate"):
        HillClimbingConfig(episodes_per_candidate=0)
    with pytest.raises(ValueError, match="unknown field"):
        HillClimbingConfig.from_dict({"episodez": 3})


def test_random_policy_is_seeded():
    obs = np.zeros((50, 4))
    a = load_policy("random", seed=3).act_batch(obs)
    assert np.array_equal(a, load_policy("random", seed=3).act_batch(obs))
    assert not np.array_equal(a, load_policy("random", seed=4).act_batch(obs))
    assert set(np.unique(a)) == {0, 1}


def test_noise_halves_on_improvement_doubles_otherwise_and_candidates_perturb_the_best(monkeypatch):
    from cartpole_lab.agents import hill_climbing

    scores = [10.0, 20.0, 15.0, 15.0, 15.0, 15.0, 30.0, 5.0, 40.0, 40.0]
    tried = []

    def scripted(env, w):  # candidate k scores scores[k]; ties (episode 9) are no improvement
        tried.append(w.copy())
        return scores[len(tried) - 1], 10, True, False

    monkeypatch.setattr(hill_climbing, "_episode", scripted)
    cfg = HillClimbingConfig(
        episodes=len(scores),
        episodes_per_candidate=1,
        initial_noise=0.01,
        min_noise=0.005,
        max_noise=0.04,
        solved_threshold=1e9,
        eval_every=0,
        final_eval=False,
    )
    result = hill_climbing.train_hill_climbing(cfg, seed=11)
    # 0.01 -> halve (0.005), halve but floored (0.005), double x3 (0.01, 0.02, 0.04), capped (0.04),
    # halve (0.02), double (0.04), halve (0.02), tie: double (0.04)
    noise = [0.005, 0.005, 0.01, 0.02, 0.04, 0.04, 0.02, 0.04, 0.02, 0.04]
    best = [0, 1, 1, 1, 1, 1, 6, 6, 8, 8]  # index of the best candidate after each judgement
    rng = np.random.default_rng(11)  # the run's draws: reset seed, initial W, then one z per candidate
    rng.integers(2**31 - 1)
    assert np.array_equal(tried[0], rng.standard_normal((4, 2)) * cfg.init_scale)
    for k in range(len(scores) - 1):
        z = rng.standard_normal((4, 2))
        assert np.allclose(tried[k + 1], tried[best[k]] + noise[k] * z, rtol=0, atol=1e-12), k
    assert np.array_equal(result.policy.weights, tried[8])
