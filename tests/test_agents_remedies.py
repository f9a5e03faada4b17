"""The stability remedies of DDQN (issue 22): n-step returns, dueling heads, the terminal reserve,
acting with the target network or a moving average of the weights, and the freeze."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from cartpole_lab import load_policy
from cartpole_lab.agents import DDQNConfig, train_ddqn
from cartpole_lab.agents.config import REMEDY_DEFAULTS, flat_fields
from cartpole_lab.agents.ddqn import DDQNTrainer
from cartpole_lab.agents.networks import dueling_q, fold_dueling, init_row, network_sizes
from cartpole_lab.agents.nstep import NStepWindow, n_step_transitions
from cartpole_lab.agents.reference import ReferenceDDQN, q_network_from_row
from cartpole_lab.agents.replay import Batch, ReplayBuffers
from cartpole_lab.cli import main

QUIET = {"evaluation": {"every": 0, "final": False}, "stop_on_solved": False}

# ----- a scripted environment: four steps with known observations and rewards ------------------

SCRIPT_ID = "cartpole_lab_tests/Scripted-v0"


class ScriptedEnv(gym.Env):
    """Observations ``[t, t, t, t] / 10``, reward ``t + 1`` at step ``t``; the episode ends at step 4,
    terminated (``ending="terminated"``) or truncated."""

    def __init__(self, ending: str = "terminated") -> None:
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (4,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.ending, self.t = ending, 0

    def _obs(self) -> np.ndarray:
        return np.full(4, self.t / 10.0, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        reward = float(self.t + 1)
        self.t += 1
        end = self.t == 4
        return (
            self._obs(),
            reward,
            end and self.ending == "terminated",
            end and self.ending == "truncated",
            {},
        )


if SCRIPT_ID not in gym.registry:
    gym.register(id=SCRIPT_ID, entry_point=ScriptedEnv)


def _scripted_trainer(ending: str, n_step: int, gamma: float = 0.5) -> DDQNTrainer:
    """One episode of the scripted env stored (no learning: learning_starts above what it holds)."""
    cfg = DDQNConfig(
        episodes=1, n_step=n_step, gamma=gamma, batch_size=4, buffer_size=64, learning_starts=64, **QUIET
    )
    trainer = DDQNTrainer(cfg, [0], SCRIPT_ID, {"ending": ending})
    trainer.run()
    return trainer


def _stored(trainer: DDQNTrainer, count: int) -> Batch:
    ring = trainer.buffers.main
    return Batch(*ring.gather(np.array([0]), np.arange(count)[None]))


# ----- n-step returns ---------------------------------------------------------------------------


def test_n_step_window_on_a_hand_built_trajectory_with_a_termination_inside_the_window():
    window, gamma = NStepWindow(3, 0.5), 0.5
    s = [np.full(4, t, dtype=np.float32) for t in range(5)]
    out = []
    for t in range(4):  # rewards 1, 2, 3, 4; terminated at the 4th step
        out += window.push(s[t], t % 2, float(t + 1), s[t + 1], terminal=t == 3, ended=t == 3)
    assert [(o.steps, o.terminal) for o in out] == [(3, False), (3, True), (2, True), (1, True)]
    assert [o.reward for o in out] == [
        1 + gamma * 2 + gamma**2 * 3,
        2 + gamma * 3 + gamma**2 * 4,
        3 + gamma * 4,
        4,
    ]
    assert [o.obs[0] for o in out] == [0, 1, 2, 3] and [o.action for o in out] == [0, 1, 0, 1]
    assert [o.next_obs[0] for o in out] == [3, 4, 4, 4]  # the state 3 steps ahead, or the last one
    assert not window.pending


@pytest.mark.parametrize("ending", ["terminated", "truncated"])
def test_n_step_targets_of_the_trainer_on_a_scripted_3_step_trajectory(ending):
    """The trainer stores 3-step transitions and its loss is the one of the hand-computed targets
    R + gamma^k (1 - terminal) Q_target(s_{t+k}, argmax Q_online(s_{t+k})) (fails with n_step = 1)."""
    gamma = 0.5
    trainer = _scripted_trainer(ending, n_step=3, gamma=gamma)
    assert trainer.buffers.sizes()[0] == 4
    batch = _stored(trainer, 4)
    terminal = [0, 1, 1, 1] if ending == "terminated" else [0, 0, 0, 0]
    np.testing.assert_allclose(batch.rewards[0], [2.75, 4.5, 5.0, 4.0])
    np.testing.assert_array_equal(batch.terminal[0], terminal)
    np.testing.assert_array_equal(batch.steps[0], [3, 3, 2, 1])
    np.testing.assert_allclose(batch.next_obs[0][:, 0], [0.3, 0.4, 0.4, 0.4])
    np.testing.assert_allclose(batch.obs[0][:, 0], [0.0, 0.1, 0.2, 0.3])
    # the loss of one update against the targets computed by hand from the networks' Q-values
    stack = trainer.stack
    stack.target.flat.copy_(init_row(stack.sizes, torch.Generator().manual_seed(5))[None])
    online = load_q(stack.net.numpy_weights(0))
    target = load_q(stack.target.numpy_weights(0))
    next_q = online(batch.next_obs[0])
    bootstrap = target(batch.next_obs[0])[np.arange(4), next_q.argmax(1)]
    y = batch.rewards[0] + gamma ** batch.steps[0] * (1 - batch.terminal[0]) * bootstrap
    q_sa = online(batch.obs[0])[np.arange(4), batch.actions[0]]
    loss = float(stack.learn(batch)[0])
    assert loss == pytest.approx(float(np.mean((q_sa - y) ** 2)), rel=1e-5)
    wrong = batch.rewards[0] + gamma * (1 - batch.terminal[0]) * bootstrap  # one-step discount
    assert loss != pytest.approx(float(np.mean((q_sa - wrong) ** 2)), rel=1e-3)


def load_q(weights):
    """Q-values of plain weights (numpy), as the saved greedy policy computes them."""
    from cartpole_lab.agents.greedy import QNetworkPolicy

    return QNetworkPolicy(weights).q_values


def test_one_step_stores_one_step_transitions():
    """n_step = 1 (the default) is one-step DDQN: the targets above would not hold."""
    batch = _stored(_scripted_trainer("terminated", n_step=1), 4)
    np.testing.assert_array_equal(batch.rewards[0], [1, 2, 3, 4])
    np.testing.assert_array_equal(batch.steps[0], [1, 1, 1, 1])
    np.testing.assert_array_equal(batch.terminal[0], [0, 0, 0, 1])


def test_n_step_prefill_stores_the_teachers_episodes_as_n_step_transitions():
    cfg = DDQNConfig(episodes=1, n_step=4, gamma=0.9, prefill_episodes=1, **QUIET)
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1", {}, load_policy("lqr"), "lqr")
    trainer.before_training()
    size = trainer.buffers.sizes()[0]
    assert size == 500  # LQR balances the whole episode: one transition per step
    batch = _stored(trainer, 500)
    np.testing.assert_array_equal(batch.steps[0][:496], 4)
    np.testing.assert_array_equal(batch.steps[0][496:], [4, 3, 2, 1])  # the window at the time limit
    np.testing.assert_allclose(batch.rewards[0][:2], 1 + 0.9 + 0.81 + 0.729, rtol=1e-6)
    np.testing.assert_allclose(batch.rewards[0][-1], 1.0)
    assert not batch.terminal[0].any()  # a truncation bootstraps
    np.testing.assert_array_equal(batch.next_obs[0][0], batch.obs[0][4])  # the state 4 steps ahead
    assert batch.demo[0].all()


def test_n_step_transitions_refuses_an_unfinished_episode():
    obs = np.zeros((2, 4), dtype=np.float32)
    with pytest.raises(ValueError, match="does not end"):
        n_step_transitions(obs, np.zeros(2), np.ones(2), obs, np.zeros(2), np.zeros(2), 3, 0.9)


# ----- dueling heads ----------------------------------------------------------------------------


def test_dueling_heads_compute_v_plus_a_minus_mean_a():
    raw = torch.tensor([[1.0, 3.0, 10.0], [0.0, -2.0, 0.5]])  # A0, A1, V
    q = dueling_q(raw)
    expected = torch.tensor([[10 + 1 - 2.0, 10 + 3 - 2.0], [0.5 + 0 + 1.0, 0.5 - 2 + 1.0]])
    assert torch.allclose(q, expected)
    assert network_sizes((4, 64, 2), True) == (4, 64, 3) and network_sizes((4, 64, 2), False) == (4, 64, 2)


def _random_batch(k: int, b: int, seed: int = 3) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(
        obs=rng.normal(size=(k, b, 4)).astype(np.float32),
        actions=rng.integers(0, 2, size=(k, b)),
        rewards=rng.normal(size=(k, b)).astype(np.float32),
        next_obs=rng.normal(size=(k, b, 4)).astype(np.float32),
        terminal=(rng.random((k, b)) < 0.2).astype(np.float32),
        demo=rng.random((k, b)) < 0.5,
        steps=rng.integers(1, 4, size=(k, b)).astype(np.float32),
    )


@pytest.mark.parametrize(
    "options",
    [{"dueling": True}, {"dueling": True, "double": False, "loss": "huber", "margin_loss_weight": 0.5}],
    ids=["dueling-ddqn", "dueling-dqn-huber-margin"],
)
def test_dueling_gradient_equals_autograd(options):
    """The stack's hand-written backward through the dueling heads against torch autograd."""
    cfg = DDQNConfig(hidden=(16, 8), batch_size=32, n_step=3, **QUIET, **options)
    trainer = DDQNTrainer(cfg, [0, 1], "CartPole-v1")
    stack = trainer.stack
    assert stack.net.sizes == (4, 16, 8, 3)  # V after the two advantages
    stack.target.flat.copy_(stack.target.flat + 0.1 * torch.randn_like(stack.target.flat))
    batch = _random_batch(2, 32)
    refs = [ReferenceDDQN(cfg, trainer.sizes, stack.net.flat[k].clone()) for k in range(2)]
    for k, ref in enumerate(refs):
        ref.target = q_network_from_row(trainer.sizes, stack.target.flat[k].clone(), True)
    grads = []
    step = stack.opt.step
    stack.opt.step = lambda grad, mask=None, lrs=None: (grads.append(grad.clone()), step(grad, mask))
    losses = stack.learn(batch)
    for k, ref in enumerate(refs):
        loss = ref.loss(batch.of_seed(k))
        loss.backward()
        assert float(loss) == pytest.approx(float(losses[k]), rel=1e-5)
        auto = torch.cat([p.grad.T.flatten() if p.ndim == 2 else p.grad for p in ref.q.parameters()])
        mine = grads[0][k, : auto.numel()]
        assert torch.allclose(mine, auto, atol=1e-6, rtol=1e-5), (mine - auto).abs().max()
        assert auto.abs().max() > 1e-3


def test_the_saved_dueling_policy_has_the_heads_q_values():
    cfg = DDQNConfig(dueling=True, **QUIET)
    trainer = DDQNTrainer(cfg, [0], "CartPole-v1")
    stack = trainer.stack
    obs = np.random.default_rng(0).normal(size=(7, 4)).astype(np.float32)
    raw, _ = stack.net.forward(torch.from_numpy(obs)[None])
    policy = stack.policy(0)
    assert policy.sizes == (4, 64, 64, 2)  # a plain network: loads and exports as any DDQN policy
    np.testing.assert_allclose(policy.q_values(obs), dueling_q(raw)[0].numpy(), atol=1e-5)
    np.testing.assert_array_equal(stack.greedy(obs[:1]), policy.act_batch(obs[:1]))
    assert len(fold_dueling(stack.net.numpy_weights(0))) == 6


# ----- the terminal reserve ---------------------------------------------------------------------


def _transitions(n: int, terminal: float, start: int = 0):
    obs = np.arange(start, start + n, dtype=np.float32)[:, None].repeat(4, 1)
    return obs, np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.float32), obs + 1, np.full(n, terminal)


@pytest.mark.parametrize("reserve", [0, 10])
def test_terminal_transitions_survive_many_non_terminal_steps_and_are_sampled_at_the_share(reserve):
    memory = ReplayBuffers(1, 100, 4, terminal_capacity=reserve, terminal_count=8)
    memory.extend(0, *_transitions(5, 1.0, start=-5), demo=False)  # five failures early on
    for t in range(2000):  # then many non-terminal steps, one at a time as the trainer adds them
        obs, a, r, nxt, term = _transitions(1, 0.0, start=t)
        memory.add(np.array([0]), obs, a, r, nxt, term)
    rng = np.random.default_rng(0)
    counts = [int(memory.sample([0], [rng], 64).terminal.sum()) for _ in range(200)]
    if reserve:
        assert memory.terminal_sizes()[0] == 5 and memory.sizes()[0] == 95
        assert counts == [8] * 200  # exactly the share of every batch: 8 of 64
        kept = sorted(memory.main.obs[0, 90:95, 0].tolist())
        assert kept == [-5, -4, -3, -2, -1]
    else:  # without the reserve the failures are long overwritten
        assert counts == [0] * 200 and memory.sizes()[0] == 100


def test_the_trainer_routes_failures_to_the_reserve():
    cfg = DDQNConfig(episodes=6, terminal_reserve=0.1, terminal_fraction=0.25, buffer_size=1000, **QUIET)
    trainer = DDQNTrainer(cfg, [0, 1], "CartPole-v1")
    assert trainer.buffers.main.capacity == 900 and trainer.buffers.main.reserve == 100
    results = trainer.run()
    for slot, result in enumerate(results):
        failures = sum(e.terminated for e in result.episodes)
        assert trainer.buffers.terminal_sizes()[slot] == failures == 6
        assert not trainer.buffers.main.terminal[slot, :900].any()
    rngs = [np.random.default_rng(k) for k in range(2)]
    batch = trainer.assist.sample(trainer.buffers, [0, 1], rngs)  # as the trainer samples
    assert batch.terminal.sum(axis=1).tolist() == [16, 16]  # 0.25 of 64


def test_remedy_options_are_checked():
    with pytest.raises(ValueError, match="terminal_reserve"):
        DDQNConfig(terminal_reserve=0.999, buffer_size=100)
    with pytest.raises(ValueError, match="terminal_fraction"):
        DDQNConfig(terminal_reserve=0.1, terminal_fraction=0.8, demo_buffer=True, demo_fraction=0.25)
    with pytest.raises(ValueError, match="freeze_after"):
        DDQNConfig(freeze_after=2, evaluation={"every": 0})
    with pytest.raises(ValueError, match="n_step"):
        DDQNConfig(n_step=3, epsilon_decay_per_update=True)
    with pytest.raises(ValueError, match="acting_weights"):
        DDQNConfig(acting_weights="best")


# ----- acting weights ---------------------------------------------------------------------------


def _filled(cfg, seeds=(0,)):
    trainer = DDQNTrainer(cfg, list(seeds), "CartPole-v1")
    for s in trainer.seeds:
        trainer.buffers.extend(s.index, *_random_transitions(300, s.index), demo=False)
    return trainer


def _random_transitions(n, seed):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    return obs, rng.integers(0, 2, n), rng.normal(size=n).astype(np.float32), obs * 0.9, np.zeros(n)


def test_ema_acting_weights_equal_the_average_after_k_updates():
    decay, k = 0.8, 7
    cfg = DDQNConfig(acting_weights="ema", acting_ema_decay=decay, lr=1e-2, **QUIET)
    trainer = _filled(cfg, seeds=(0, 1))
    stack = trainer.stack
    expected = stack.net.flat.clone()
    for n in range(k):
        rows = [0, 1] if n % 3 else [1]  # seed row 0 sits out some updates: its average does not move
        trainer.update(rows)
        for r in rows:
            expected[r] = decay * expected[r] + (1 - decay) * stack.net.flat[r]
    assert torch.allclose(stack.average.flat, expected, atol=1e-7)
    assert (stack.average.flat - stack.net.flat).abs().max() > 1e-3  # not the online weights
    # the greedy policy (evaluations, checkpoints) holds the average; training acts with the online net
    for got, want in zip(stack.policy(1).weights, stack.average.numpy_weights(1), strict=True):
        np.testing.assert_array_equal(got, want)
    obs = np.random.default_rng(1).normal(size=(2, 4)).astype(np.float32) * 3
    online = [load_q(stack.net.numpy_weights(r))(obs[r : r + 1]).argmax() for r in range(2)]
    assert stack.greedy(obs).tolist() == online


def test_target_acting_weights_and_behaviour():
    cfg = DDQNConfig(acting_weights="target", acting_behaviour=True, lr=1e-2, **QUIET)
    trainer = _filled(cfg)
    stack = trainer.stack
    before = stack.target.numpy_weights(0)
    for _ in range(5):
        trainer.update([0])
    policy = stack.policy(0)
    for got, want in zip(policy.weights, before, strict=True):
        np.testing.assert_array_equal(got, want)  # the target has not been copied yet
    assert (stack.net.flat - stack.target.flat).abs().max() > 1e-3
    obs = np.random.default_rng(1).normal(size=(1, 4)).astype(np.float32) * 3
    assert stack.greedy(obs)[0] == policy.act(obs[0])  # behaviour: the acting weights
    stack.copy_target(0)
    np.testing.assert_array_equal(stack.policy(0).weights[0], stack.net.numpy_weights(0)[0])


@pytest.mark.slow
def test_evaluations_and_checkpoints_use_the_acting_weights():
    """Same seed, same training (the online net explores): the saved checkpoint is the average's.
    With decay 0 the average is the online net, so the checkpoints are the plain run's."""
    cfg = DDQNConfig(
        episodes=12, epsilon_decay=0.8, evaluation={"every": 4, "episodes": 3}, stop_on_solved=False
    )
    plain = train_ddqn(cfg, seed=3)
    same = train_ddqn(cfg.replace(acting_weights="ema", acting_ema_decay=0.0), seed=3)
    ema = train_ddqn(cfg.replace(acting_weights="ema", acting_ema_decay=0.99), seed=3)
    assert plain.returns == same.returns == ema.returns
    for got, want in zip(same.policy.weights, plain.policy.weights, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-6)
    gap = max(
        float(np.abs(a - b).max()) for a, b in zip(ema.policy.weights, plain.policy.weights, strict=True)
    )
    assert gap > 1e-3


# ----- the freeze -------------------------------------------------------------------------------


@pytest.mark.slow
def test_freeze_stops_the_updates_after_m_good_evaluations_and_keeps_stepping():
    cfg = DDQNConfig(
        episodes=30,
        epsilon_decay=0.9,
        evaluation={"every": 5, "episodes": 2},
        stop_on_solved=False,
        freeze_after=2,
        freeze_threshold=0.0,  # every evaluation passes: frozen after the second (episodes 0 and 5)
    )
    result = train_ddqn(cfg, seed=0)
    assert result.frozen_at_episode == 5 and result.frozen_at_env_steps == result.evaluations[1].env_steps
    assert len(result.episodes) == 30  # it went on to the end of its budget, and was evaluated
    assert [e.episode for e in result.evaluations] == [0, 5, 10, 15, 20, 25, 30]
    losses = [e.mean_loss for e in result.episodes]
    assert any(loss is not None for loss in losses[:5])
    assert all(loss is None for loss in losses[5:])  # no gradient step after the freeze
    assert result.summary()["frozen_at_env_steps"] == result.frozen_at_env_steps
    never = train_ddqn(cfg.replace(freeze_threshold=1e9), seed=0)
    assert never.frozen_at_episode is None and never.episodes[-1].mean_loss is not None
    assert never.summary()["frozen_at_env_steps"] is None
    assert "frozen_at_env_steps" not in train_ddqn(cfg.replace(freeze_after=0, episodes=2), seed=0).summary()


def test_freeze_needs_consecutive_evaluations():
    from cartpole_lab.agents.greedy import QNetworkPolicy

    trainer = DDQNTrainer(
        DDQNConfig(freeze_after=2, evaluation={"every": 1, "episodes": 1}), [0], "CartPole-v1"
    )
    seed = trainer.seeds[0]
    good, bad = load_policy("lqr"), QNetworkPolicy([np.zeros((4, 2), np.float32), np.zeros(2, np.float32)])
    for episode, policy in enumerate([good, bad, good, good]):  # 500, ~9, 500, 500
        seed.pending = [
            (policy, {"episode": episode, "env_steps": episode, "teacher_steps": 0, "wall_seconds": 0})
        ]
        trainer.record_evaluations(seed)
        assert seed.frozen == (episode == 3)
    assert seed.result.frozen_at_episode == 3 and seed.good_evaluations == 2


# ----- reachable from study files and the CLI ---------------------------------------------------


def test_every_remedy_is_a_flag_and_saved_only_when_set():
    names = {name for name, _, _ in flat_fields(DDQNConfig)}
    assert set(REMEDY_DEFAULTS) <= names  # the CLI's flags are made from these
    assert not set(REMEDY_DEFAULTS) & set(DDQNConfig().to_dict())
    for name, default in REMEDY_DEFAULTS.items():
        assert getattr(DDQNConfig(), name) == default


@pytest.mark.slow
def test_cli_trains_with_the_remedies(tmp_path, capsys):
    out = tmp_path / "model"
    argv = ["train", "ddqn", "--episodes", "3", "--n-step", "3", "--dueling", "--terminal-reserve", "0.1"]
    argv += ["--acting-weights", "ema", "--out", str(out), "--json", "--no-progress"]
    assert main(argv) == 0
    config = json.loads((out / "metadata.json").read_text())["config"]
    assert config["n_step"] == 3 and config["dueling"] is True and config["acting_weights"] == "ema"
    assert load_policy(str(out)).sizes == (4, 64, 64, 2)
