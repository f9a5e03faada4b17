"""DDQN's stability options, step-based evaluation, the jsrl curriculum, budgets and presets."""

import itertools

import pytest
import torch

from cartpole_lab import load_policy
from cartpole_lab.agents import DDQNConfig, train_ddqn, train_ddqn_ensemble
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.presets import get_preset, known_presets, load_presets, presets_path

FAST = DDQNConfig(episodes=8, evaluation={"every": 4, "episodes": 3}, stop_on_solved=False)
LQR = load_policy("lqr")


def _pretrained(cfg):
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {}, LQR, "lqr", None)
    start = trainer.stack.target.flat.clone()
    trainer.before_training()
    return trainer, start


@pytest.mark.slow
def test_pretrain_target_interval_syncs_the_target_every_n_pretraining_updates():
    base = FAST.replace(prefill_episodes=1, demo_buffer=True, pretrain_steps=9, margin_loss_weight=1.0)
    # Without it the per-episode target never moves during pretraining.
    plain, start = _pretrained(base)
    assert torch.equal(plain.stack.target.flat, start)
    assert not torch.equal(plain.stack.net.flat, start)
    # Every 3 updates: after 9 updates the target is the online net...
    nine, _ = _pretrained(base.replace(pretrain_target_interval=3))
    assert torch.equal(nine.stack.target.flat, nine.stack.net.flat)
    # ...and after 10 it is still the net of update 9 (same seed, same updates), not of update 10.
    ten, _ = _pretrained(base.replace(pretrain_steps=10, pretrain_target_interval=3))
    assert torch.equal(ten.stack.target.flat, nine.stack.net.flat)
    assert not torch.equal(ten.stack.target.flat, ten.stack.net.flat)
    # target_update="periodic" counts pretraining updates as gradient steps already.
    periodic, _ = _pretrained(base.replace(target={"update": "periodic", "interval": 3}))
    assert torch.equal(periodic.stack.target.flat, periodic.stack.net.flat)
    with pytest.raises(ValueError, match="pretrain_target_interval"):
        train_ddqn(FAST.replace(pretrain_target_interval=3), seed=0)


def _expected_step_evaluations(result, every, start):
    """Episode numbers due for a step-based evaluation, derived from the episode records."""
    due, next_at = [], (start // every + 1) * every
    for e in result.episodes:
        if e.env_steps >= next_at:
            due.append(e.episode)
            next_at = (e.env_steps // every + 1) * every
    return due


@pytest.mark.slow
@pytest.mark.parametrize("prefill", [0, 2])
def test_eval_every_steps_evaluates_after_each_multiple_teacher_steps_included(prefill):
    cfg = FAST.replace(
        episodes=25, evaluation={"every": 0, "every_steps": 100, "final": False}, prefill_episodes=prefill
    )
    result = train_ddqn(cfg, seed=1, teacher=LQR if prefill else None)
    evals = result.evaluations
    assert evals[0].episode == 0 and evals[0].env_steps == 500 * prefill  # LQR: 500-step episodes
    assert [e.episode for e in evals[1:]] == _expected_step_evaluations(result, 100, 500 * prefill)
    assert len(evals) >= 4
    # Each evaluation is the first episode end past a new multiple of 100 steps.
    assert all(b.env_steps // 100 > a.env_steps // 100 for a, b in itertools.pairwise(evals))
    # With episode-based evaluations as well, an episode due by both is evaluated once.
    both = train_ddqn(cfg.replace(evaluation={"every": 5}), seed=1, teacher=LQR if prefill else None)
    numbers = [e.episode for e in both.evaluations]
    assert len(numbers) == len(set(numbers)) and {5, 10, 15, 20, 25} <= set(numbers)


@pytest.mark.slow
def test_linear_lr_schedule_changes_training_and_reaches_lr_final():
    cfg = DDQNConfig(lr=1e-3, lr_schedule="linear", lr_final=1e-4)
    assert cfg.lr_at(0.0) == 1e-3 and cfg.lr_at(2.0) == pytest.approx(1e-4)
    assert cfg.lr_at(0.5) == pytest.approx(5.5e-4)
    assert DDQNConfig(lr=1e-3).lr_at(0.9) == 1e-3
    run = FAST.replace(episodes=15, epsilon_decay=0.9, evaluation={"every": 0})
    constant = train_ddqn(run, seed=0)
    linear = train_ddqn(run.replace(lr_schedule="linear", lr_final=0.0), seed=0)
    assert constant.returns[0] == linear.returns[0]  # same seed, same start
    assert constant.returns != linear.returns


@pytest.mark.slow
def test_grad_clip_changes_training():
    run = FAST.replace(episodes=15, epsilon_decay=0.9, evaluation={"every": 0})
    assert train_ddqn(run, seed=0).returns != train_ddqn(run.replace(grad_clip_norm=0.1), seed=0).returns


@pytest.mark.slow
def test_new_options_keep_a_seed_independent_of_its_neighbours():
    cfg = FAST.replace(
        episodes=6,
        grad_clip_norm=1.0,
        lr_schedule="linear",
        evaluation={"every_steps": 200},
        guidance={"steps": 60, "schedule": "performance", "threshold": 20.0},
    )
    alone = train_ddqn(cfg, seed=3, teacher=LQR)
    together = train_ddqn_ensemble(cfg, seeds=[1, 3, 4], teacher=LQR)
    assert together[1].returns == alone.returns
    assert [e.to_dict() | {"wall_seconds": 0} for e in together[1].evaluations] == [
        e.to_dict() | {"wall_seconds": 0} for e in alone.evaluations
    ]
    a, b = alone.policy.weights, together[1].policy.weights
    assert all((x == y).all() for x, y in zip(a, b, strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("threshold", [30.0, 1e9])
def test_performance_curriculum_shrinks_the_horizon_only_when_an_evaluation_reaches_the_threshold(threshold):
    cfg = FAST.replace(
        episodes=14,
        evaluation={"every": 2},
        guidance={"steps": 120, "stages": 3, "schedule": "performance", "threshold": threshold},
    )
    result = train_ddqn(cfg, seed=0, teacher=LQR)
    horizons = [e.guided_horizon for e in result.episodes]
    # Derive the horizon from the evaluations: it drops by 40 after each that reaches the threshold.
    expected, h = [], 120.0
    passed = {ev.episode for ev in result.evaluations if ev.mean_return >= threshold}
    for e in result.episodes:
        if e.episode - 1 in passed:  # the evaluation after episode n sets episode n + 1's horizon
            h = max(0.0, h - 40.0)
        expected.append(round(h))
    assert horizons == expected
    for e in result.episodes:  # the teacher acted for the horizon's first steps (or the episode)
        assert e.guided_horizon is not None and e.guided_horizon <= 120
    if threshold > 1e6:
        assert set(horizons) == {120}
    else:
        assert horizons[-1] < 120 and horizons == sorted(horizons, reverse=True)
    # The linear schedule ignores evaluations: 120 shrinking over guided_episodes.
    linear = train_ddqn(cfg.replace(guidance={"schedule": "linear", "episodes": 4}), seed=0, teacher=LQR)
    assert [e.guided_horizon for e in linear.episodes][:5] == [120, 90, 60, 30, 0]


def test_performance_curriculum_needs_evaluations():
    with pytest.raises(ValueError, match=r"guidance\.schedule"):
        DDQNConfig(guidance={"steps": 50, "schedule": "performance"}, evaluation={"every": 0})
    DDQNConfig(
        guidance={"steps": 50, "schedule": "performance"}, evaluation={"every": 0, "every_steps": 1000}
    )


@pytest.mark.slow
def test_teacher_steps_spend_the_budget():
    # Prefill: 2 LQR episodes (1000 steps) of a 1,300-step budget leave one or so own episodes.
    cfg = FAST.replace(episodes=50, prefill_episodes=2, max_env_steps=1300)
    result = train_ddqn(cfg, seed=0, teacher=LQR)
    assert result.episodes[0].env_steps == 1000 + result.episodes[0].length
    assert result.env_steps >= 1300 and result.episodes[-2].env_steps < 1300
    # A charged teacher (e.g. hill climbing trained first) that already spent it: no own episode.
    spent = train_ddqn_ensemble(
        FAST.replace(episodes=500, max_env_steps=800), seeds=[0, 1], charge_steps=[800, 0]
    )
    assert spent[0].episodes == [] and spent[0].env_steps == 800 and spent[0].teacher_steps == 800
    assert len(spent[0].evaluations) == 1 and spent[0].policy is not None
    assert spent[1].episodes and spent[1].env_steps >= 800 > spent[1].episodes[-2].env_steps
    # Guided steps count too.
    guided = train_ddqn(
        FAST.replace(guidance={"steps": 100, "episodes": 50}, max_env_steps=400), seed=0, teacher=LQR
    )
    assert guided.teacher_steps >= 100 and guided.episodes[-1].env_steps >= 400


# --- presets -------------------------------------------------------------------------------------


def test_shipped_presets_build_and_seed_report_is_the_defaults():
    assert {"seed-report", "fast-reach", "dqfd", "jsrl"} <= set(known_presets())
    assert DDQNConfig.preset("seed-report") == DDQNConfig()
    for name in known_presets():
        preset = get_preset(name)
        cfg = DDQNConfig.preset(name)
        assert preset.description and preset.source
        saved = cfg.to_dict()  # the preset's keys are in the flat saved form
        for key, value in preset.config.items():
            assert saved[key] == value
    stable = DDQNConfig.preset("fast-reach")
    # the tuned preset keeps remedies the tuning fixed, and trains its whole budget
    assert not stable.stop_on_solved and stable.loss == "huber" and stable.target.update == "periodic"
    dqfd = DDQNConfig.preset("dqfd")
    assert dqfd.demo_buffer and dqfd.pretrain_target_interval and dqfd.epsilon_start < 0.1
    assert DDQNConfig.preset("jsrl").guidance.schedule == "performance"


def test_preset_overrides_and_unknown_names():
    cfg = DDQNConfig.preset("fast-reach", lr=5e-4, episodes=20)
    stable = DDQNConfig.preset("fast-reach")
    assert cfg.lr == 5e-4 and cfg.episodes == 20 and cfg.loss == "huber"  # the rest is the preset's
    assert cfg.replace(lr=stable.lr, episodes=stable.episodes) == stable
    with pytest.raises(
        ValueError,
        match=r"unknown preset 'nope' \(known: dqfd, dqfd-1demo-mirror-freeze, dqfd-6demo-freeze, "
        r"fast-reach, jsrl, nstep5-ema, seed-report; "
        r"deprecated: stable",
    ):
        DDQNConfig.preset("nope")
    with pytest.raises(ValueError, match="grad_clip_norm"):
        DDQNConfig.preset("fast-reach", grad_clip_norm=-1.0)


def test_presets_file_is_checked(tmp_path):
    assert presets_path().is_file()
    bad = tmp_path / "p.toml"
    bad.write_text('[x]\ndescription = "d"\nsource = "s"\nconfig = 3\n')
    with pytest.raises(ValueError, match=r"x\.config"):
        load_presets(bad)
    bad.write_text('[x]\ndescription = "d"\n')
    with pytest.raises(ValueError, match=r"x\.source"):
        load_presets(bad)
    good = tmp_path / "g.toml"
    good.write_text('[x]\ndescription = "d"\nsource = "s"\n[x.config]\nlr = 0.01\n')
    assert load_presets(good)["x"].config == {"lr": 0.01}


def test_every_new_option_defaults_off():
    defaults = DDQNConfig().to_dict()
    assert defaults["grad_clip_norm"] is None and defaults["lr_schedule"] == "constant"
    assert defaults["pretrain_target_interval"] is None and defaults["eval_every_steps"] == 0
    assert defaults["guided_schedule"] == "linear"
