"""The stacked DDQN against the plain single-seed reference (autograd, ``torch.optim.Adam``)."""

import numpy as np
import pytest
import torch

from cartpole_lab.agents import DDQNConfig, train_ddqn
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.reference import ReferenceDDQN, mlp_from_row, row_of, train_reference_ddqn

QUIET = {"evaluation": {"every": 0, "final": False}, "stop_on_solved": False}


@pytest.fixture(autouse=True)
def _one_thread():
    """These networks are tiny: threads only add contention (train_ddqn uses one thread too)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _filled_trainer(cfg, seeds):
    """A trainer whose replay memories hold 500 random transitions, half marked demo; rewards
    N(0, 2), so Huber's TD errors fall on both sides of 1."""
    trainer = DDQNTrainer(cfg, seeds, "CartPole-v1", {}, None, None, None)
    rng, steps_rng = np.random.default_rng(11), np.random.default_rng(12)
    for s in trainer.seeds:
        n = 500
        obs = (rng.normal(size=(n, 4)) * [1.0, 1.0, 0.1, 1.0]).astype(np.float32)
        nxt = (obs + 0.05 * rng.normal(size=(n, 4))).astype(np.float32)
        trainer.buffers.extend(
            s.index,
            obs,
            rng.integers(0, 2, n),
            rng.normal(0.0, 2.0, n).astype(np.float32),
            nxt,
            (rng.random(n) < 0.05).astype(np.float32),
            demo=False,
        )
        trainer.buffers.main.demo[s.index, :n] = rng.random(n) < 0.5
        # n-step: 1 to 3 rewards summed (from a generator of their own: the other fields stay as they were)
        trainer.buffers.main.steps[s.index, :n] = steps_rng.integers(1, 4, n)
    return trainer


CASES = {
    "mse-double": {},
    "huber-double": {"loss": "huber"},
    "margin-double": {"margin_loss_weight": 1.0},
    "mse-dqn": {"double": False},
    "huber-margin-dqn": {"loss": "huber", "double": False, "margin_loss_weight": 0.5},
    "clip-mse-double": {"grad_clip_norm": 0.5},
    "clip-huber-margin": {"grad_clip_norm": 0.2, "loss": "huber", "margin_loss_weight": 1.0},
    "nstep-double": {"n_step": 3, "gamma": 0.5},
    "dueling-double": {"dueling": True},
    "dueling-nstep-margin-dqn": {
        "dueling": True,
        "n_step": 3,
        "gamma": 0.5,
        "margin_loss_weight": 1.0,
        "double": False,
    },
    "ema-clip-dueling": {
        "acting_weights": "ema",
        "acting_ema_decay": 0.9,
        "grad_clip_norm": 0.5,
        "dueling": True,
    },
}


@pytest.mark.slow
@pytest.mark.parametrize("options", CASES.values(), ids=CASES.keys())
def test_stacked_updates_match_the_reference_update_after_update(options):
    """Same initial weights, same minibatches: parameters within 1e-5 after each of 300 updates.

    float32 sums in another order (the stack's batched matmuls against autograd's) differ by ~1e-7
    per update, and Adam's normalised steps carry that on: on an AMD EPYC the plain-DQN case drifts
    to 3e-6 over 300 updates (2e-7 in the others); a wiring error moves parameters by ~1e-3.
    """
    cfg = DDQNConfig(**QUIET, **options)
    trainer = _filled_trainer(cfg, [4, 9])  # two seeds in the stack, each beside its own reference
    stack = trainer.stack
    refs = [ReferenceDDQN(cfg, trainer.sizes, stack.net.flat[k].cpu()) for k in range(2)]
    rngs = [np.random.default_rng(k) for k in range(2)]
    start = stack.net.flat.cpu().clone()
    for n in range(300):
        batch = trainer.buffers.sample([0, 1], rngs, cfg.batch_size)
        # a learning rate per row and update (a schedule) in half the cases; else the constant one
        lrs = [1e-3 * (1 - n / 400) * (k + 1) for k in range(2)] if "clip" in str(options) else None
        losses = stack.learn(batch, None, lrs)
        for k, ref in enumerate(refs):
            lr = None if lrs is None else lrs[k]
            assert ref.update(batch.of_seed(k), lr) == pytest.approx(float(losses[k]), rel=1e-5, abs=1e-6)
        if n % 50 == 49:  # the target network moves too
            for k, ref in enumerate(refs):
                stack.copy_target(k)
                ref.copy_target()
        for k, ref in enumerate(refs):
            gap = (row_of(ref.q, stack.net.width) - stack.net.flat[k].cpu()).abs().max().item()
            assert gap <= 1e-5, f"update {n}, seed row {k}: parameters differ by {gap:.2e}"
            if ref.average is not None:  # the moving average of the weights, too
                assert stack.average is not None
                gap = (row_of(ref.average, stack.net.width) - stack.average.flat[k].cpu()).abs().max().item()
                assert gap <= 1e-5, f"update {n}, seed row {k}: averages differ by {gap:.2e}"
    # The parameters did move (not two idle copies compared), and the two seeds differently.
    moved = stack.net.flat.cpu() - start
    assert moved.abs().amax(dim=1).min() > 1e-2
    assert not torch.allclose(moved[0], moved[1])


def test_n_step_discounts_change_the_update():
    """The n-step cases above test something: gamma**steps moves the parameters differently."""
    losses = []  # (Adam's first step is lr * sign(g): the loss shows the targets' change better)
    for n_step in (1, 3):
        cfg = DDQNConfig(**QUIET, n_step=n_step, gamma=0.5)
        trainer = _filled_trainer(cfg, [4])
        losses.append(
            float(trainer.stack.learn(trainer.buffers.sample([0], [np.random.default_rng(0)], 64))[0])
        )
    assert losses[0] != pytest.approx(losses[1], rel=1e-3)


def test_margin_loss_changes_the_update():
    """The margin cases above test something: the margin term moves the parameters."""
    rows = []
    for weight in (0.0, 1.0):
        cfg = DDQNConfig(**QUIET, margin_loss_weight=weight)
        trainer = _filled_trainer(cfg, [4])
        trainer.stack.learn(trainer.buffers.sample([0], [np.random.default_rng(0)], 64))
        rows.append(trainer.stack.net.flat[0].cpu().clone())
    assert (rows[0] - rows[1]).abs().max() > 1e-5


def test_gradient_clipping_changes_the_update_and_bounds_the_step():
    """The clip cases above test something: clipping binds on this data and shrinks the step."""
    steps = {}
    for clip in (None, 0.05):
        cfg = DDQNConfig(**QUIET, grad_clip_norm=clip, lr=1e-3)
        trainer = _filled_trainer(cfg, [4])
        before = trainer.stack.net.flat[0].cpu().clone()
        batch = trainer.buffers.sample([0], [np.random.default_rng(0)], 64)
        trainer.stack.learn(batch)
        steps[clip] = trainer.stack.net.flat[0].cpu() - before
    assert (steps[None] - steps[0.05]).abs().max() > 1e-7
    # Adam's first step is lr * sign(g) wherever g != 0: clipping rescales g, not that step,
    # so the support (which parameters move) is the same.
    assert torch.equal(steps[None] != 0, steps[0.05] != 0)


def test_clip_rows_clips_each_row_to_the_norm():
    from cartpole_lab.agents.networks import clip_rows_

    grad = torch.tensor([[3.0, 4.0, 0.0], [0.3, 0.4, 0.0]])
    clip_rows_(grad, 1.0)
    assert torch.linalg.vector_norm(grad[0]).item() == pytest.approx(1.0, rel=1e-5)
    assert torch.allclose(grad[1], torch.tensor([0.3, 0.4, 0.0]))  # under the norm: untouched


def test_row_layout_round_trip():
    from cartpole_lab.agents.networks import StackedMLP, init_row

    sizes = (4, 8, 3)
    row = init_row(sizes, torch.Generator().manual_seed(0))
    net = mlp_from_row(sizes, row)
    x = torch.randn(5, 4)
    stacked, _ = StackedMLP(sizes, row[None].clone()).forward(x[None])
    assert torch.allclose(net(x), stacked[0], atol=1e-6)
    assert torch.equal(row_of(net, row.numel()), row)


@pytest.mark.slow
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"loss": "huber", "double": False, "target": {"update": "periodic", "interval": 100}},
        {"target": {"update": "soft"}, "epsilon_schedule": "step", "train_freq": 2},
        {"grad_clip_norm": 1.0, "lr_schedule": "linear", "lr_final": 1e-4},
        {"lr_schedule": "linear", "max_env_steps": 3000, "loss": "huber"},
        {"n_step": 3, "dueling": True},
        {"n_step": 5, "terminal_reserve": 0.05, "terminal_fraction": 0.2, "buffer_size": 2000},
        {"acting_weights": "ema", "acting_ema_decay": 0.9, "acting_behaviour": True, "dueling": True},
        {"acting_weights": "target", "acting_behaviour": True, "target": {"update": "soft", "tau": 0.05}},
    ],
    ids=[
        "ddqn-mse",
        "dqn-huber-periodic",
        "soft-step-freq2",
        "clip-lr-linear",
        "lr-linear-steps",
        "nstep-dueling",
        "nstep-terminal-reserve",
        "ema-behaviour-dueling",
        "target-behaviour-soft",
    ],
)
def test_reference_training_gives_train_ddqn_returns(options):
    """The whole loop: same seed, same randomness order, the same episode returns as train_ddqn."""
    cfg = DDQNConfig(episodes=25, epsilon_decay=0.9, **QUIET, **options)
    ref = train_reference_ddqn(cfg, seed=2)
    fast = train_ddqn(cfg, seed=2).returns
    assert len(ref) == 25 and sum(ref) > 200  # at least about a hundred gradient steps
    assert ref == fast


def test_reference_refuses_what_it_does_not_implement():
    with pytest.raises(ValueError, match="reference"):
        train_reference_ddqn(DDQNConfig(truncation_as_terminal=True))
    with pytest.raises(ValueError, match="reference"):
        train_reference_ddqn(DDQNConfig(prefill_episodes=2))
    with pytest.raises(ValueError, match="freeze"):
        train_reference_ddqn(DDQNConfig(freeze_after=2))
