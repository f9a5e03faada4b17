"""A single-seed reference DDQN, written the plain way: ``nn.Sequential``, autograd, ``torch.optim.Adam``.

This is the algorithm of :mod:`cartpole_lab.agents.ddqn` without its batching and hand-written
backward pass, small enough to read top to bottom. Tests check that the two agree: fed the same
minibatches from the same initial weights, the stacked trainer's parameters stay within 1e-6 of
:class:`ReferenceDDQN`'s over hundreds of updates (MSE, Huber and the DQfD margin loss; Double DQN
and DQN; gradient clipping with a learning rate changing every update), and
:func:`train_reference_ddqn` gives a seed the same episode returns as
:func:`cartpole_lab.agents.train_ddqn`. It is slower (one seed, autograd) and covers plain DDQN
and the stability remedies that act during training (n-step returns, dueling heads, the terminal
reserve of the replay memory, acting with the target network or a moving average of the
weights): no teacher options, no evaluations (so no freeze), none of the report's defects.

Example::

    from cartpole_lab.agents import DDQNConfig
    from cartpole_lab.agents.reference import train_reference_ddqn
    returns = train_reference_ddqn(DDQNConfig(episodes=50), seed=0)
"""

from __future__ import annotations

import copy
import itertools
from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.defects import REPORT_DEFECT_FLAGS
from cartpole_lab.agents.networks import init_row, network_sizes
from cartpole_lab.agents.nstep import discounted_sum
from cartpole_lab.agents.replay import Batch, ReplayBuffers
from cartpole_lab.envs.registration import DEFAULT_ENV_ID
from cartpole_lab.errors import ConfigError


def mlp_from_row(sizes: Sequence[int], row: torch.Tensor) -> nn.Sequential:
    """A ReLU ``nn.Sequential`` MLP holding the weights of one stack row (:func:`init_row` layout).

    The stack stores ``W`` as ``(in, out)`` for ``h @ W + b``; ``nn.Linear.weight`` is ``W.T``.
    """
    layers: list[nn.Module] = []
    offset = 0
    with torch.no_grad():
        for fan_in, fan_out in itertools.pairwise(sizes):
            linear = nn.Linear(fan_in, fan_out)
            linear.weight.copy_(row[offset : offset + fan_in * fan_out].view(fan_in, fan_out).T)
            offset += fan_in * fan_out
            linear.bias.copy_(row[offset : offset + fan_out])
            offset += fan_out
            layers += [linear, nn.ReLU()]
    return nn.Sequential(*layers[:-1])


class DuelingHead(nn.Module):
    """``Q(s, a) = V(s) + A(s, a) - mean_b A(s, b)`` of a last layer giving ``A`` then ``V``."""

    def forward(self, raw: torch.Tensor) -> torch.Tensor:
        """Q-values ``(..., n)`` of the raw outputs ``(..., n + 1)``."""
        advantages = raw[..., :-1]
        return raw[..., -1:] + advantages - advantages.mean(dim=-1, keepdim=True)


def q_network_from_row(sizes: Sequence[int], row: torch.Tensor, dueling: bool) -> nn.Sequential:
    """The Q-network of a stack row: :func:`mlp_from_row`, with dueling heads after it when asked
    (``sizes`` ends in the number of actions; the row's last layer has one output more)."""
    net = mlp_from_row(network_sizes(sizes, dueling), row)
    return nn.Sequential(*net, DuelingHead()) if dueling else net


def row_of(net: nn.Sequential, width: int | None = None) -> torch.Tensor:
    """The parameters of ``net`` as one flat row in the stack's layout (zero-padded to ``width``)."""
    parts = []
    for layer in net:
        if isinstance(layer, nn.Linear):
            parts += [layer.weight.detach().T.flatten(), layer.bias.detach()]
    flat = torch.cat(parts)
    return flat if width is None else F.pad(flat, (0, width - flat.numel()))


class ReferenceDDQN:
    """One DDQN agent: online and target network, Adam, and the update of the configured loss.

    Parameters
    ----------
    cfg : DDQNConfig
        ``lr``, ``gamma``, ``double``, ``loss``, ``margin_loss_weight``, ``margin``,
        ``grad_clip_norm``, ``n_step`` (the batch's ``steps``), ``dueling`` and ``acting_*`` are
        used (a scheduled learning rate is passed to :meth:`update`).
    sizes : sequence of int
        Layer widths, input first, the number of actions last.
    row : torch.Tensor
        Initial parameters, one row of the stack (``init_row(network_sizes(sizes, dueling), generator)``).
    """

    def __init__(self, cfg: DDQNConfig, sizes: Sequence[int], row: torch.Tensor) -> None:
        self.cfg = cfg
        self.n_actions = int(sizes[-1])
        self.q = q_network_from_row(sizes, row, cfg.dueling)
        self.target = copy.deepcopy(self.q)
        # acting_weights="ema": a moving average of the online weights, updated after each step
        self.average = copy.deepcopy(self.q) if cfg.acting_weights == "ema" else None
        self.optimizer = torch.optim.Adam(self.q.parameters(), lr=cfg.lr)  # betas 0.9/0.999, eps 1e-8

    @property
    def acting(self) -> nn.Sequential:
        """The network that acts greedily (``acting_weights``): online, target or the average."""
        if self.average is not None:
            return self.average
        return self.target if self.cfg.acting_weights == "target" else self.q

    def act(self, obs: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
        """Epsilon-greedy action (one ``rng.random()`` draw, then ``rng.integers`` if exploring), by
        the online network or, with ``acting_behaviour``, by the acting one."""
        if rng.random() < epsilon:
            return int(rng.integers(self.n_actions))
        net = self.acting if self.cfg.acting_behaviour else self.q
        with torch.no_grad():
            return int(net(torch.from_numpy(obs)).argmax())

    def loss(self, batch: Batch) -> torch.Tensor:
        """The loss of one seed's minibatch (arrays ``(B, ...)``), differentiable in ``self.q``."""
        cfg = self.cfg
        s, s2 = torch.from_numpy(batch.obs), torch.from_numpy(batch.next_obs)
        a = torch.from_numpy(batch.actions)[:, None]
        r, terminal = torch.from_numpy(batch.rewards), torch.from_numpy(batch.terminal)
        with torch.no_grad():  # the TD target is a constant
            q_next = self.target(s2)
            if cfg.double:  # the online network chooses a', the target network values it
                next_v = q_next.gather(1, self.q(s2).argmax(1, keepdim=True)).squeeze(1)
            else:  # DQN: the target network does both
                next_v = q_next.max(1).values
            # an n-step transition summed k = steps rewards: it bootstraps with gamma**k
            gamma = cfg.gamma if cfg.n_step == 1 else torch.pow(cfg.gamma, torch.from_numpy(batch.steps))
            y = r + gamma * (1.0 - terminal) * next_v
        q_s = self.q(s)
        q_sa = q_s.gather(1, a).squeeze(1)
        loss = F.mse_loss(q_sa, y) if cfg.loss == "mse" else F.huber_loss(q_sa, y, delta=1.0)
        if cfg.margin_loss_weight > 0:  # DQfD: max_a [Q(s, a) + margin (a != a_E)] - Q(s, a_E)
            margins = torch.full_like(q_s, cfg.margin).scatter_(1, a, 0.0)
            demo = torch.from_numpy(batch.demo).to(q_s.dtype)
            margin_loss = ((q_s + margins).max(1).values - q_sa) * demo
            loss = loss + cfg.margin_loss_weight * margin_loss.mean()
        return loss

    def update(self, batch: Batch, lr: float | None = None) -> float:
        """One gradient step on one seed's minibatch (at learning rate ``lr`` if given); returns the loss."""
        loss = self.loss(batch)
        self.optimizer.zero_grad()
        torch.autograd.backward(loss)
        if self.cfg.grad_clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.q.parameters(), self.cfg.grad_clip_norm)
        if lr is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = lr
        self.optimizer.step()
        if self.average is not None:  # average <- d average + (1 - d) online
            decay = self.cfg.acting_ema_decay
            with torch.no_grad():
                for a, p in zip(self.average.parameters(), self.q.parameters(), strict=True):
                    a.copy_(a * decay + p * (1.0 - decay))
        return float(loss.detach())

    def copy_target(self) -> None:
        """Target network <- online network."""
        self.target.load_state_dict(self.q.state_dict())

    def soft_target(self, tau: float) -> None:
        """Polyak averaging: target <- (1 - tau) target + tau online."""
        with torch.no_grad():
            for t, p in zip(self.target.parameters(), self.q.parameters(), strict=True):
                t.copy_(t * (1.0 - tau) + p * tau)


def train_reference_ddqn(
    cfg: DDQNConfig | None = None,
    seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
) -> list[float]:
    """Train one DDQN agent the plain way; returns the training-episode returns.

    It draws its randomness in the order :func:`~cartpole_lab.agents.train_ddqn` does (network
    initialisation, first reset, exploration, minibatches), so the same seed gives the same returns.
    Evaluations are not run (in ``train_ddqn`` they consume no training randomness).

    Raises
    ------
    ValueError
        ``cfg`` uses a teacher option, one of the report's defects or the freeze (which needs
        evaluations); the reference has none of them.
    """
    cfg = cfg or DDQNConfig()
    extras = cfg.uses_teacher or cfg.demo_buffer or cfg.pretrain_steps > 0 or cfg.freeze_after > 0
    if extras or any(getattr(cfg, flag) for flag in REPORT_DEFECT_FLAGS):
        raise ConfigError(
            "cfg: the reference DDQN has no teacher options, no freeze and none of the report's defects"
        )
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(int(rng.integers(2**63 - 1)))
    env = gym.make(env_id, disable_env_checker=True, **(env_kwargs or {}))
    if not isinstance(env.action_space, gym.spaces.Discrete):
        raise ConfigError(f"env_id: DDQN needs a discrete action space, {env_id} has {env.action_space}")
    obs_dim, n_actions = int(np.prod(env.observation_space.shape or ())), int(env.action_space.n)
    sizes = (obs_dim, *cfg.hidden, n_actions)
    agent = ReferenceDDQN(cfg, sizes, init_row(network_sizes(sizes, cfg.dueling), generator))
    memory = ReplayBuffers(1, cfg.buffer_size, obs_dim, 0, cfg.terminal_capacity, cfg.terminal_count)
    pending: deque[tuple[np.ndarray, int, float]] = deque()  # n-step: the steps not yet stored
    epsilon, steps, updates, returns = cfg.epsilon_start, 0, 0, []
    obs, _ = env.reset(seed=int(rng.integers(2**31 - 1)))
    for episode in range(cfg.episodes):
        if episode > 0:
            obs, _ = env.reset()
        obs, episode_return, done = np.asarray(obs, dtype=np.float32), 0.0, False
        while not done:
            action = agent.act(obs, epsilon, rng)
            next_obs, reward, terminated, truncated, info = env.step(action)
            episode_return += float(info.get("original_reward", reward))
            steps += 1
            if cfg.epsilon_schedule == "step":
                epsilon = max(cfg.epsilon_min, epsilon * cfg.epsilon_decay)
            # Only true termination is terminal: a time-limit truncation bootstraps. With n steps,
            # the oldest pending step is stored once n rewards follow it, and every pending one at
            # an episode's end: (s_t, a_t, sum_i gamma^i r_{t+i}, the last state, terminated, k).
            pending.append((obs, action, float(reward)))
            while pending and (terminated or truncated or len(pending) == cfg.n_step):
                first_obs, first_action, _ = pending[0]
                rewards = [r for _, _, r in pending]
                memory.extend(
                    0,
                    first_obs[None],
                    np.array([first_action]),
                    np.array([discounted_sum(rewards, cfg.gamma)]),
                    np.asarray(next_obs, dtype=np.float32)[None],
                    np.array([float(terminated)]),
                    demo=False,
                    steps=np.array([len(rewards)], dtype=np.float32),
                )
                pending.popleft()
            if memory.sizes()[0] >= cfg.start_learning_at and steps % cfg.train_freq == 0:
                # the learning-rate schedule's progress: env steps of max_env_steps, else episodes
                progress = steps / cfg.max_env_steps if cfg.max_env_steps else episode / cfg.episodes
                agent.update(memory.sample([0], [rng], cfg.batch_size).of_seed(0), cfg.lr_at(progress))
                updates += 1
                if cfg.target.update == "periodic" and updates % cfg.target.interval == 0:
                    agent.copy_target()
                elif cfg.target.update == "soft":
                    agent.soft_target(cfg.target.tau)
            obs, done = np.asarray(next_obs, dtype=np.float32), terminated or truncated
        returns.append(episode_return)
        if cfg.target.update == "episode":
            agent.copy_target()
        if cfg.epsilon_schedule == "episode":
            epsilon = max(cfg.epsilon_min, epsilon * cfg.epsilon_decay)
        window = returns[-cfg.solved_window :]
        solved = len(window) == cfg.solved_window and sum(window) / len(window) >= cfg.solved_threshold
        if (solved and cfg.stop_on_solved) or (cfg.max_env_steps is not None and steps >= cfg.max_env_steps):
            break
    env.close()
    return returns
