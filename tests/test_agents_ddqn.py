import math

import numpy as np
import pytest
import torch

from cartpole_lab import evaluate, load_policy
from cartpole_lab.agents import (
    DDQNConfig,
    TrainingDiverged,
    ddqn_targets,
    train_ddqn,
    train_ddqn_ensemble,
)
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.networks import StackedAdam, StackedMLP, init_row

FAST = DDQNConfig(episodes=8, evaluation={"every": 4, "episodes": 3}, stop_on_solved=False)


def test_double_dqn_target_bootstraps_truncation_and_cuts_termination():
    q_online = torch.tensor([[1.0, 3.0], [5.0, 2.0]])  # online picks action 1, then action 0
    q_target = torch.tensor([[10.0, 20.0], [30.0, 40.0]])  # ... valued by the target net
    rewards = torch.tensor([1.0, 1.0])
    # A time-limit truncation is not terminal: it bootstraps like any other step.
    y = ddqn_targets(q_online, q_target, rewards, torch.tensor([0.0, 0.0]), 0.9)
    assert torch.allclose(y, torch.tensor([1 + 0.9 * 20, 1 + 0.9 * 30]))
    y = ddqn_targets(q_online, q_target, rewards, torch.tensor([1.0, 0.0]), 0.9)
    assert torch.allclose(y, torch.tensor([1.0, 1 + 0.9 * 30]))


@pytest.mark.slow
def test_manual_backward_and_adam_match_autograd():
    sizes = (4, 16, 16, 2)
    flat = init_row(sizes, torch.Generator().manual_seed(0))[None].clone()
    net, opt = StackedMLP(sizes, flat), StackedAdam(flat, 1e-2)
    params = [torch.nn.Parameter(torch.from_numpy(w.copy())) for w in net.numpy_weights(0)]
    ref_opt = torch.optim.Adam(params, lr=1e-2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(5):
        x = torch.randn(1, 32, 4, generator=gen)
        target = torch.randn(1, 32, 2, generator=gen)
        out, cache = net.forward(x, cache=True)
        opt.step(net.backward(cache, 2 * (out - target) / out.numel()))
        h = x[0]
        for i in range(0, len(params), 2):
            h = h @ params[i] + params[i + 1]
            if i < len(params) - 2:
                h = torch.relu(h)
        ref_opt.zero_grad()
        ((h - target[0]) ** 2).mean().backward()
        ref_opt.step()
    for mine, ref in zip(net.numpy_weights(0), params, strict=True):
        assert np.allclose(mine, ref.detach().numpy(), atol=1e-6)


@pytest.mark.slow
def test_learns_far_above_random():
    cfg = DDQNConfig(episodes=60, epsilon_decay=0.95, evaluation={"every": 0}, stop_on_solved=False)
    result = train_ddqn(cfg, seed=0)
    random_mean = evaluate(load_policy("random"), "CartPole-v1", 20, seed=cfg.evaluation.seed).returns.mean()
    assert random_mean < 30
    assert result.evaluations[-1].mean_return > 100 > 4 * random_mean


@pytest.mark.slow
def test_same_seed_same_returns_and_records():
    a, b = train_ddqn(FAST, seed=5), train_ddqn(FAST, seed=5)
    assert a.returns == b.returns
    assert [r.mean_loss for r in a.episodes] == [r.mean_loss for r in b.episodes]
    assert [e.mean_return for e in a.evaluations] == [e.mean_return for e in b.evaluations]
    assert train_ddqn(FAST, seed=6).returns != a.returns
    last = a.episodes[-1]
    assert last.env_steps == sum(r.length for r in a.episodes) and last.teacher_steps == 0
    assert a.episodes[0].epsilon == 1.0 and math.isclose(a.episodes[1].epsilon, 0.995)
    assert [e.episode for e in a.evaluations] == [0, 4, 8]


def _same(x, y):
    assert x.returns == y.returns
    assert [r.mean_loss for r in x.episodes] == [r.mean_loss for r in y.episodes]
    assert [e.mean_return for e in x.evaluations] == [e.mean_return for e in y.evaluations]
    obs = np.random.default_rng(0).normal(size=(200, 4)).astype(np.float32)
    assert np.array_equal(x.policy.q_values(obs), y.policy.q_values(obs))


@pytest.mark.slow
@pytest.mark.parametrize(
    "cfg",
    [
        FAST.replace(episodes=30, epsilon_decay=0.9),  # several hundred gradient steps
        # teacher options, and the report's prefill-with-learning (rows sit out updates)
        FAST.replace(
            episodes=4,
            prefill_episodes=2,
            demo_buffer=True,
            pretrain_steps=20,
            margin_loss_weight=1.0,
            guidance={"steps": 20, "episodes": 3},
            target={"update": "soft"},
        ),
        FAST.replace(episodes=4, prefill_episodes=2, epsilon_decay_per_update=True),
    ],
    ids=["plain", "hybrid-options", "report-prefill"],
)
def test_ensemble_seed_does_not_depend_on_its_neighbours(cfg):
    teacher = load_policy("random", seed=1) if cfg.uses_teacher else None
    alone = train_ddqn(cfg, seed=3, teacher=teacher)
    seeds = [1, 3, 4] if cfg.uses_teacher else [7, 3, 0, 1, 2, 4, 5, 6, 8, 9]  # K = 3 and K = 10
    together = train_ddqn_ensemble(cfg, seeds=seeds, teacher=teacher)
    assert [r.seed for r in together] == seeds
    _same(alone, together[1])
    assert together[0].returns != together[1].returns


@pytest.mark.slow
def test_prefill_fills_buffer_counts_teacher_steps_and_keeps_epsilon():
    cfg = DDQNConfig(episodes=1, prefill_episodes=3, evaluation={"episodes": 2})
    lqr = load_policy("lqr")
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {}, lqr, "lqr", None)
    assert trainer.buffers.sizes()[0] == 0
    trainer.before_training()
    # LQR balances: 3 episodes of 500 steps, stored as truncated (not terminal): they bootstrap.
    assert trainer.buffers.sizes()[0] == 1500
    assert trainer.buffers.main.terminal[0, :1500].sum() == 0 and trainer.buffers.main.demo[0, :1500].all()
    assert trainer.seeds[0].epsilon == 1.0 and trainer.seeds[0].teacher_steps == 1500

    result = train_ddqn(cfg, seed=0, teacher=lqr, teacher_name="lqr")
    first = result.episodes[0]
    assert first.epsilon == 1.0 and first.teacher_steps == 1500
    assert first.env_steps == 1500 + first.length and result.teacher == "lqr"

    # The report's truncation-as-terminal marks each episode's last step terminal.
    report = DDQNTrainer(cfg.replace(truncation_as_terminal=True), [0], "CartPole-v1", {}, lqr, "lqr", None)
    report.before_training()
    assert report.buffers.main.terminal[0, :1500].sum() == 3
    # The report's epsilon decay per gradient step consumes epsilon during the prefill.
    eaten = train_ddqn(cfg.replace(epsilon_decay_per_update=True), seed=0, teacher=lqr)
    assert eaten.episodes[0].epsilon == cfg.epsilon_min


def test_prefill_needs_a_teacher_and_bad_options_are_named():
    with pytest.raises(ValueError, match="teacher"):
        train_ddqn(DDQNConfig(prefill_episodes=2), seed=0)
    with pytest.raises(ValueError, match="loss"):
        DDQNConfig(loss="l1")
    with pytest.raises(ValueError, match="seeds"):
        train_ddqn_ensemble(FAST, seeds=[1, 1])


def test_nan_loss_raises_or_is_recorded():
    bad = FAST.replace(lr=1e30, episodes=30)
    with pytest.raises(TrainingDiverged, match="seed 2"):
        train_ddqn(bad, seed=2)
    results = train_ddqn_ensemble(bad.replace(on_divergence="record"), seeds=[2, 3])
    assert all(r.failed and "loss became" in r.failed for r in results)


def test_guided_start_lets_the_teacher_act_first_and_counts_its_steps():
    cfg = FAST.replace(
        episodes=3, guidance={"steps": 40, "episodes": 2}, evaluation={"every": 0, "episodes": 2}
    )
    result = train_ddqn(cfg, seed=0, teacher=load_policy("lqr"))
    eps = result.episodes
    assert eps[0].length > 40 and eps[0].teacher_steps == 40  # horizon 40, then 20, then 0
    assert (
        eps[1].teacher_steps == 40 + min(20, eps[1].length) and eps[2].teacher_steps == eps[1].teacher_steps
    )
    assert eps[2].env_steps == sum(e.length for e in eps)
