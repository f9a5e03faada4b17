"""What the learning measures rely on: the full DDQN/DQN update, the main loop's stored flags and
epsilon schedules, evaluation at episode 0, the best checkpoint, and evaluations that consume no
training randomness."""

import math

import numpy as np
import pytest
import torch

from cartpole_lab import PolicyLoadError, evaluate, load_policy
from cartpole_lab.agents import (
    DDQNConfig,
    HillClimbingConfig,
    LinearPolicy,
    read_metadata,
    save_model,
    train_ddqn,
    train_ddqn_ensemble,
    train_hill_climbing,
)
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.networks import init_row
from cartpole_lab.agents.replay import Batch
from cartpole_lab.cli import main

OBS = np.random.default_rng(0).normal(size=(300, 4)).astype(np.float32)
QUIET = {"evaluation": {"every": 0, "final": False}, "stop_on_solved": False}


# ----- the full update: Double-DQN vs DQN targets, through the trainer's own gradient step -----


def _mlp(params, x):
    h = x
    for i in range(0, len(params), 2):
        h = h @ params[i] + params[i + 1]
        if i < len(params) - 2:
            h = torch.relu(h)
    return h


def _update_case(double: bool):
    """One ``DDQNTrainer.update`` on a fixed batch whose next states the two networks rank differently.

    Returns the trainer's loss, gradient and new weights, the online/target weights before it and
    the batch.
    """
    cfg = DDQNConfig(hidden=(8,), batch_size=16, buffer_size=16, lr=1e-2, gamma=0.9, double=double, **QUIET)
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {}, None, None, None)
    sizes = trainer.sizes
    trainer.stack.target.flat.copy_(init_row(sizes, torch.Generator().manual_seed(99))[None])
    rng = np.random.default_rng(3)
    b = cfg.batch_size
    batch = Batch(
        obs=rng.normal(size=(1, b, 4)).astype(np.float32),
        actions=rng.integers(0, 2, size=(1, b)),
        rewards=rng.normal(size=(1, b)).astype(np.float32),
        next_obs=(3 * rng.normal(size=(1, b, 4))).astype(np.float32),
        terminal=(rng.random((1, b)) < 0.2).astype(np.float32),
        demo=np.zeros((1, b), dtype=bool),
    )
    grads = []
    step = trainer.stack.opt.step

    def capture(grad, mask=None):
        grads.append(grad.clone())
        step(grad, mask)

    trainer.stack.opt.step = capture
    online = [torch.from_numpy(w) for w in trainer.stack.net.numpy_weights(0)]
    target = [torch.from_numpy(w) for w in trainer.stack.target.numpy_weights(0)]
    trainer.update([0], batch=batch)
    return trainer, trainer.seeds[0].loss_sum, grads[0][0], online, target, batch


def _reference(online, target, batch, gamma, lr, target_of):
    """Autograd loss, flat gradient and Adam-stepped weights for a target rule ``target_of``."""
    params = [torch.nn.Parameter(w.clone()) for w in online]
    s, s2 = torch.from_numpy(batch.obs[0]), torch.from_numpy(batch.next_obs[0])
    a = torch.from_numpy(batch.actions[0])
    r, d = torch.from_numpy(batch.rewards[0]), torch.from_numpy(batch.terminal[0])
    with torch.no_grad():
        y = r + gamma * (1 - d) * target_of(_mlp(online, s2), _mlp(target, s2))
    loss = ((_mlp(params, s).gather(1, a[:, None]).squeeze(1) - y) ** 2).mean()
    opt = torch.optim.Adam(params, lr=lr)
    loss.backward()
    flat = torch.cat([p.grad.flatten() for p in params])
    opt.step()
    return float(loss.detach()), flat, [p.detach() for p in params]


def _double(q_online, q_target):
    return q_target.gather(1, q_online.argmax(1, keepdim=True)).squeeze(1)


def _swapped(q_online, q_target):  # the bug: the target net selects, the online net evaluates
    return q_online.gather(1, q_target.argmax(1, keepdim=True)).squeeze(1)


def _dqn(q_online, q_target):
    return q_target.max(1).values


def _flat_order(trainer):
    """The trainer's flat gradient reordered as W0, b0, W1, b1, ... (the reference's order)."""
    return lambda g: torch.cat([g[o : o + math.prod(s)] for o, s in trainer.stack.net.entries])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("double", "right", "wrong"),
    [(True, _double, (_swapped, _dqn)), (False, _dqn, (_double, _swapped))],
    ids=["double-dqn", "plain-dqn"],
)
def test_full_update_matches_autograd_of_the_right_target_only(double, right, wrong):
    """Double DQN: the online net's argmax valued by the target net; DQN: the target net's max."""
    trainer, loss, grad, online, target, batch = _update_case(double)
    s2 = torch.from_numpy(batch.next_obs[0])
    disagree = _mlp(online, s2).argmax(1) != _mlp(target, s2).argmax(1)
    assert 3 <= int(disagree.sum()) < len(disagree)  # the case separates the candidate rules
    cfg = trainer.cfg
    ref_loss, ref_grad, ref_params = _reference(online, target, batch, cfg.gamma, cfg.lr, right)
    mine = _flat_order(trainer)(grad)
    assert math.isclose(loss, ref_loss, rel_tol=1e-5)
    assert torch.allclose(mine, ref_grad, atol=1e-6)
    for w, ref in zip(trainer.stack.net.numpy_weights(0), ref_params, strict=True):
        assert np.allclose(w, ref.numpy(), atol=1e-6)
    # A trainer with the networks swapped (or the other rule) would give another loss and gradient.
    for rule in wrong:
        bad_loss, bad_grad, _ = _reference(online, target, batch, cfg.gamma, cfg.lr, rule)
        assert abs(bad_loss - loss) > 1e-3 and (bad_grad - mine).abs().max() > 1e-3
    # The target network is not trained by the update.
    assert all(
        np.array_equal(w, t.numpy())
        for w, t in zip(trainer.stack.target.numpy_weights(0), target, strict=True)
    )


def test_double_flag_is_validated_and_changes_training():
    with pytest.raises(ValueError, match="double"):
        DDQNConfig(double="no")
    cfg = DDQNConfig(episodes=6, **QUIET)
    assert (
        train_ddqn(cfg, seed=0).episodes[-1].mean_loss
        != train_ddqn(cfg.replace(double=False), seed=0).episodes[-1].mean_loss
    )


# ----- the main interaction loop -----


@pytest.mark.slow
@pytest.mark.parametrize("as_terminal", [False, True])
def test_main_loop_stores_time_limit_truncation_as_terminal_only_with_the_flag(as_terminal):
    cfg = DDQNConfig(episodes=8, truncation_as_terminal=as_terminal, **QUIET)
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {"max_episode_steps": 15}, None, None, None)
    result = trainer.run()[0]
    ends = np.cumsum([e.length for e in result.episodes]) - 1
    stored = trainer.buffers.main.terminal[0, : ends[-1] + 1]
    truncated = [e.truncated for e in result.episodes]
    assert any(truncated) and not all(truncated)  # both kinds of ending occur
    for e, end in zip(result.episodes, ends, strict=True):
        expected = 1.0 if e.terminated or (as_terminal and e.truncated) else 0.0
        assert stored[end] == expected
    inner = np.setdiff1d(np.arange(ends[-1] + 1), ends)
    assert not stored[inner].any()


@pytest.mark.slow
def test_main_loop_epsilon_decays_per_gradient_step_with_the_flag():
    cfg = DDQNConfig(episodes=14, epsilon_decay_per_update=True, epsilon_decay=0.97, epsilon_min=0.1, **QUIET)
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {}, None, None, None)
    result = trainer.run()[0]
    start = cfg.start_learning_at
    for e in result.episodes:  # one gradient step per environment step once 64 are stored
        n = max(0, e.env_steps - start + 1)
        assert math.isclose(e.epsilon, max(cfg.epsilon_min, cfg.epsilon_start * cfg.epsilon_decay**n))
    assert trainer.seeds[0].updates == result.env_steps - start + 1
    eps = [e.epsilon for e in result.episodes]
    assert eps[0] == 1.0 and any(cfg.epsilon_min < x < 1 for x in eps) and eps[-1] == cfg.epsilon_min


def test_main_loop_epsilon_decays_per_episode_by_default():
    cfg = DDQNConfig(episodes=12, epsilon_decay=0.8, epsilon_min=0.2, **QUIET)
    result = train_ddqn(cfg, seed=1)
    for k, e in enumerate(result.episodes):  # the record holds the rate in force during episode k+1
        assert math.isclose(e.epsilon, max(cfg.epsilon_min, cfg.epsilon_decay**k))
    assert result.episodes[-1].epsilon == cfg.epsilon_min


# ----- evaluation at episode 0, the best checkpoint, and evaluations without side effects -----


@pytest.mark.slow
def test_ddqn_evaluates_at_episode_0_with_teacher_steps_charged():
    cfg = DDQNConfig(
        episodes=2, prefill_episodes=2, evaluation={"every": 2, "episodes": 2}, stop_on_solved=False
    )
    result = train_ddqn(cfg, seed=0, teacher=load_policy("lqr"), charge_steps=7)
    first, last = result.evaluations[0], result.evaluations[-1]
    assert [e.episode for e in result.evaluations] == [0, 2]
    assert first.env_steps == first.teacher_steps == 1007  # two 500-step LQR episodes + charged
    assert last.teacher_steps == 1007 and last.env_steps - last.teacher_steps == sum(
        e.length for e in result.episodes
    )
    assert first.min_return <= first.mean_return <= first.max_return
    # Without a teacher, episode 0 scores the initial network.
    trainer = DDQNTrainer(cfg.replace(prefill_episodes=0), [4], "CartPole-v1", {}, None, None, None)
    initial = trainer.stack.policy(0)
    ev0 = trainer.run()[0].evaluations[0]
    ref = evaluate(initial, "CartPole-v1", cfg.evaluation.episodes, cfg.evaluation.seed).returns
    assert (ev0.episode, ev0.env_steps, ev0.teacher_steps) == (0, 0, 0)
    assert ev0.mean_return == ref.mean() and ev0.max_return == ref.max()


def test_hill_climbing_evaluates_its_initial_w_at_episode_0():
    cfg = HillClimbingConfig(episodes=10, eval_every=5, eval_episodes=3)
    result = train_hill_climbing(cfg, seed=3)
    rng = np.random.default_rng(3)  # the run's draws: the env's reset seed, then the initial W
    rng.integers(2**31 - 1)
    w0 = rng.standard_normal((4, 2)) * cfg.init_scale
    ref = evaluate(LinearPolicy(w0), "cartpole_lab/Balance-v0", 3, cfg.eval_seed).returns
    ev0 = result.evaluations[0]
    assert (ev0.episode, ev0.env_steps, ev0.teacher_steps) == (0, 0, 0)
    assert ev0.mean_return == ref.mean()


@pytest.mark.slow
@pytest.mark.parametrize(
    "cfg",
    [
        DDQNConfig(episodes=12, evaluation={"every": 4, "episodes": 3}, stop_on_solved=False),
        DDQNConfig(
            episodes=4,
            evaluation={"every": 2, "episodes": 2},
            prefill_episodes=2,
            demo_buffer=True,
            pretrain_steps=10,
        ),
    ],
    ids=["plain", "prefill-pretrain"],
)
def test_evaluations_consume_no_training_randomness(cfg):
    teacher = load_policy("lqr") if cfg.uses_teacher else None
    with_evals = train_ddqn_ensemble(cfg, seeds=[2, 5], teacher=teacher)
    without = train_ddqn_ensemble(cfg.replace(**QUIET), seeds=[2, 5], teacher=teacher)
    for x, y in zip(with_evals, without, strict=True):
        assert x.evaluations[0].episode == 0 and not y.evaluations and y.best_policy is None
        assert x.returns == y.returns
        assert [e.mean_loss for e in x.episodes] == [e.mean_loss for e in y.episodes]
        assert np.array_equal(x.policy.q_values(OBS), y.policy.q_values(OBS))
    hc = HillClimbingConfig(episodes=30, eval_every=5, eval_episodes=2)
    a = train_hill_climbing(hc, seed=1)
    b = train_hill_climbing(hc.replace(eval_every=0, final_eval=False), seed=1)
    assert a.returns == b.returns and np.array_equal(a.policy.weights, b.policy.weights)


def _first_best(result):
    means = [e.mean_return for e in result.evaluations]
    return result.evaluations[means.index(max(means))]


@pytest.mark.slow
def test_ddqn_best_checkpoint_is_kept_saved_and_loaded(tmp_path):
    cfg = DDQNConfig(
        episodes=16, evaluation={"every": 2, "episodes": 3}, epsilon_decay=0.8, stop_on_solved=False
    )
    result = train_ddqn(cfg, seed=1)
    best = result.best_evaluation
    assert best is _first_best(result)  # highest mean; the first one reached wins ties
    assert best is not result.evaluations[-1]  # this seed's best is not its last: a real test
    assert not np.array_equal(result.best_policy.q_values(OBS), result.policy.q_values(OBS))
    assert result.summary()["best_eval_mean_return"] == best.mean_return
    path = save_model(result, tmp_path / "d")
    meta = read_metadata(path)
    assert meta["best"]["file"] == "best.safetensors" and (path / "best.safetensors").is_file()
    assert meta["best"]["evaluation"]["episode"] == best.episode
    loaded = load_policy(str(path), checkpoint="best")
    assert np.array_equal(loaded.q_values(OBS), result.best_policy.q_values(OBS))
    again = evaluate(loaded, result.env_id, best.episodes, best.seed).returns
    assert again.mean() == best.mean_return
    last = load_policy(str(path))
    assert np.array_equal(last.q_values(OBS), result.policy.q_values(OBS))
    assert np.array_equal(load_policy(str(path), checkpoint="last").q_values(OBS), last.q_values(OBS))
    # The CLI evaluates either checkpoint.
    assert (
        main(
            [
                "eval",
                str(path),
                "--checkpoint",
                "best",
                "--episodes",
                "3",
                "--seed",
                str(best.seed),
                "--env",
                result.env_id,
                "--json",
            ]
        )
        == 0
    )
    with pytest.raises(ValueError, match="checkpoint"):
        load_policy(str(path), checkpoint="middle")
    # The best file is checked like the last one.
    (path / "best.safetensors").write_bytes(b"x" + (path / "best.safetensors").read_bytes()[1:])
    with pytest.raises(PolicyLoadError, match="corrupted"):
        load_policy(str(path), checkpoint="best")


def test_no_evaluation_no_best_checkpoint(tmp_path, capsys):
    result = train_ddqn(DDQNConfig(episodes=2, **QUIET), seed=0)
    assert result.best_policy is None and result.best_evaluation is None
    path = save_model(result, tmp_path / "d")
    assert read_metadata(path)["best"] is None and not (path / "best.safetensors").exists()
    with pytest.raises(PolicyLoadError, match="without a best checkpoint"):
        load_policy(str(path), checkpoint="best")
    assert main(["eval", str(path), "--checkpoint", "best"]) == 2
    assert "best checkpoint" in capsys.readouterr().err
    assert main(["eval", "lqr", "--checkpoint", "best"]) == 2
    assert "--checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_hill_climbing_best_checkpoint_round_trip(tmp_path):
    cfg = HillClimbingConfig(episodes=60, eval_every=5, eval_episodes=3, episodes_per_candidate=1)
    result = train_hill_climbing(cfg, seed=4)
    best = result.best_evaluation
    assert best is _first_best(result) and len(result.evaluations) > 2
    path = save_model(result, tmp_path / "hc")
    assert read_metadata(path)["best"]["file"] == "best_weights.json"
    loaded = load_policy(str(path), checkpoint="best")
    assert np.array_equal(loaded.weights, result.best_policy.weights)
    again = evaluate(loaded, result.env_id, best.episodes, best.seed).returns
    assert again.mean() == best.mean_return


def test_cli_train_no_double(tmp_path):
    out = tmp_path / "dqn"
    args = ["train", "ddqn", "--no-double", "--episodes", "1", "--eval-episodes", "1", "--out", str(out)]
    assert main(args) == 0
    assert read_metadata(out)["config"]["double"] is False
