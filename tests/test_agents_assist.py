"""The teacher's assist (the one interface the DDQN loop asks), the config's cross-field checks and
its grouped views of the evaluation, target and guidance families."""

import numpy as np
import pytest
from pydantic import ValidationError

from cartpole_lab import load_policy
from cartpole_lab.agents import DDQNConfig, train_ddqn
from cartpole_lab.agents.assist import TeacherAssist
from cartpole_lab.agents.config import EvaluationConfig, GuidanceConfig, TargetConfig
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.defects import SeedReportDefects
from cartpole_lab.agents.replay import ReplayBuffers

LQR = load_policy("lqr")
QUIET = {"evaluation": {"every": 0, "final": False}, "stop_on_solved": False}


def _assist(cfg, teacher=LQR, n=2):
    return TeacherAssist(cfg, SeedReportDefects.of(cfg), teacher, n)


def test_without_a_teacher_every_answer_is_the_plain_one():
    cfg = DDQNConfig(**QUIET)
    assist = _assist(cfg, teacher=None)
    assert not assist.guides and assist.demo_capacity == 0
    assert [assist.start_episode(i, 0) for i in range(2)] == [0, 0]
    assert assist.demo_steps(0) == 0
    assist.collect([np.random.default_rng(0), np.random.default_rng(1)], "CartPole-v1", {})
    assert assist.demos == [None, None]
    # A plain minibatch: nothing marked demo, the generator's draws as ReplayBuffers.sample's.
    buffers = ReplayBuffers(1, 100, 4)
    state = np.ones((1, 4), np.float32)
    buffers.add(np.array([0]), state, np.array([1]), np.array([1.0]), state, np.array([0.0]))
    batch = assist.sample(buffers, [0], [np.random.default_rng(5)])
    expected = buffers.sample([0], [np.random.default_rng(5)], cfg.batch_size)
    assert np.array_equal(batch.obs, expected.obs) and not batch.demo.any()


def test_a_missing_or_miscounted_teacher_is_refused():
    with pytest.raises(ValueError, match="teacher"):
        _assist(DDQNConfig(prefill_episodes=1), teacher=None)
    with pytest.raises(ValueError, match="one teacher per seed"):
        _assist(DDQNConfig(prefill_episodes=1), teacher=[LQR], n=2)


def test_linear_guidance_shrinks_to_zero_and_the_curriculum_moves_on_evaluations():
    linear = _assist(DDQNConfig(guidance={"steps": 40, "episodes": 4}, **QUIET))
    assert [linear.start_episode(0, e) for e in range(6)] == [40, 30, 20, 10, 0, 0]
    cfg = DDQNConfig(guidance={"steps": 40, "schedule": "performance", "stages": 4, "threshold": 400.0})
    curriculum = _assist(cfg)
    assert curriculum.start_episode(0, 10) == 40
    curriculum.after_evaluation(0, 399.0)  # below the threshold: no stage
    assert curriculum.start_episode(0, 11) == 40
    curriculum.after_evaluation(0, 400.0)
    assert curriculum.start_episode(0, 12) == 30 and curriculum.start_episode(1, 12) == 40  # seed 1 stays
    for _ in range(5):
        curriculum.after_evaluation(0, 500.0)
    assert curriculum.start_episode(0, 13) == 0
    # The teacher acts through the assist (a copy per seed).
    obs = np.array([0.0, 0.0, 0.05, 0.0], np.float32)
    assert curriculum.act(1, obs) == int(LQR.act(obs)) and curriculum.teachers[0] is not LQR


def test_before_training_charges_the_prefill_and_fills_the_demo_memory():
    cfg = DDQNConfig(episodes=1, prefill_episodes=2, demo_buffer=True, **QUIET)
    trainer = DDQNTrainer(cfg, [0, 1], "CartPole-v1", {}, LQR, "lqr")
    steps = [trainer.assist.demo_steps(i) for i in range(2)]
    assert steps == [1000, 1000] and trainer.assist.demo_capacity == 1000
    trainer.before_training()
    assert list(trainer.buffers.demo_sizes()) == steps and list(trainer.buffers.sizes()) == [0, 0]
    assert [s.teacher_steps for s in trainer.seeds] == [s.env_steps for s in trainer.seeds] == steps
    # demo_fraction of each minibatch comes from the demo memory once the ordinary one has data.
    states, zeros = np.zeros((5, 4), np.float32), np.zeros(5, np.float32)
    trainer.buffers.extend(0, states, np.zeros(5, np.int64), zeros, states, zeros, demo=False)
    batch = trainer.sample([0])
    assert int(batch.demo[0].sum()) == round(cfg.demo_fraction * cfg.batch_size)


@pytest.mark.parametrize(
    ("options", "needs"),
    [
        ({"demo_buffer": True}, "demo_buffer: needs prefill_episodes"),
        ({"pretrain_steps": 5}, "pretrain_steps: needs prefill_episodes"),
        (
            {"prefill_episodes": 1, "pretrain_target_interval": 3},
            "pretrain_target_interval: needs pretrain_steps",
        ),
    ],
)
def test_teacher_options_that_need_another_are_refused_when_training_starts(options, needs):
    cfg = DDQNConfig(**options)  # a partial config is valid (a tuning space builds such)
    with pytest.raises(ValueError, match=needs):
        _assist(cfg)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        (
            {"prefill_episodes": 1, "demo_buffer": True, "epsilon_decay_per_update": True},
            "epsilon_decay_per_update",
        ),
        (  # a family's check is located on its nested key
            {"guidance": {"steps": 10, "schedule": "performance"}, "evaluation": {"every": 0}},
            "guidance.schedule",
        ),
    ],
)
def test_teacher_option_dependencies_are_checked_by_the_config_on_their_field(options, field):
    with pytest.raises(ValidationError) as caught:
        DDQNConfig(**options)
    assert [e["loc"] for e in caught.value.errors()] == [tuple(field.split("."))]


def test_grouped_views_of_the_knob_families():
    cfg = DDQNConfig(
        evaluation={"every": 0, "every_steps": 100, "stop_threshold": 475.0},
        target={"update": "soft", "tau": 0.01},
        guidance={"steps": 7, "episodes": 9},
    )
    assert cfg.evaluation == EvaluationConfig(0, 100, 20, True, 1_000_000, 475.0)
    assert cfg.target == TargetConfig("soft", 500, 0.01)
    assert cfg.guidance == GuidanceConfig(7, "linear", 9, 4, 475.0)
    ev = cfg.evaluation
    assert ev.periodic and ev.next_step_eval_after(250) == 300
    assert ev.due(3, 300, 300) and not ev.due(3, 299, 300)
    assert ev.stops(475.0) and not ev.stops(474.9)
    by_episodes = DDQNConfig(evaluation={"every": 5}).evaluation
    assert by_episodes.due(10, 0, 0) and not by_episodes.due(11, 10**6, 0)
    assert by_episodes.next_step_eval_after(123) == 0
    assert not DDQNConfig(evaluation={"every": 0}).evaluation.periodic
    assert cfg.replace(target={"tau": 0.5}).target.tau == 0.5  # a replaced config has its own families


def test_eval_stop_threshold_stops_a_seed_at_its_first_good_evaluation():
    cfg = DDQNConfig(
        episodes=30, evaluation={"every": 1, "episodes": 2, "stop_threshold": 1.0}, stop_on_solved=False
    )
    result = train_ddqn(cfg, seed=0)
    assert len(result.episodes) == 1 and result.evaluations[-1].mean_return >= 1.0
