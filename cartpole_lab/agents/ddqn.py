"""Double DQN (or plain DQN), alone or as a batched ensemble of independent seeds, with optional teacher help.

The algorithm, per environment step of a seed: act epsilon-greedily (or let the teacher act
during a guided start), step the environment, store the transition, and take one gradient step
on a minibatch of 64 drawn from the replay memory. The Double-DQN target is
``r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a))``: only true termination
cuts it, time-limit truncation bootstraps. With ``double=False`` it is DQN's
``r + gamma * (1 - terminated) * max_a Q_target(s', a)``. After each episode: copy the target
network (the report's schedule), decay epsilon, test "solved", and every ``eval_every`` episodes
evaluate greedily, keeping the network of the best evaluation as the best checkpoint.

:mod:`cartpole_lab.agents.reference` is the same algorithm for one seed written the plain way
(``torch.nn.Sequential``, autograd, ``torch.optim.Adam``); a test checks that both take the same
updates. This module is its fast form: ``K`` seeds train in lockstep, each with its own
environment, replay memory, numpy generator, torch generator, network, target network and Adam
state, and the networks of all seeds are the rows of one parameter stack
(:mod:`cartpole_lab.agents.networks`) with a hand-derived backward pass, so a gradient step of ten
seeds costs little more than one. :func:`train_ddqn` is the K = 1 case. A seed's results do not
depend on which other seeds train beside it.

The report's defects (epsilon decaying per gradient step with a prefill that learns, truncation
stored as terminal, "solved" on a short window) are not in this loop: it asks
:class:`~cartpole_lab.agents.defects.SeedReportDefects` the few questions they change.
Evaluations use their own seeded episodes and consume none of the training's randomness.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.defects import SeedReportDefects, prefill_with_learning
from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.agents.networks import StackedAdam, StackedMLP, clip_rows_, init_row
from cartpole_lab.agents.prefill import TeacherEpisodes, collect_teacher_episodes
from cartpole_lab.agents.records import (
    Callback,
    EpisodeRecord,
    EvaluationRecord,
    TrainingDiverged,
    TrainingResult,
    keeps_best,
)
from cartpole_lab.agents.replay import Batch, ReplayBuffers
from cartpole_lab.controllers.base import Policy
from cartpole_lab.errors import ConfigError
from cartpole_lab.evaluation import evaluate

DEFAULT_ENV_ID = "cartpole_lab/Balance-v0"
"""The training environment by default: the project's balance task (CartPole-v1's dynamics)."""


def ddqn_targets(
    q_next_online: torch.Tensor,
    q_next_target: torch.Tensor,
    rewards: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """Double-DQN targets ``r + gamma * (1 - terminal) * Q_target(s', argmax_a Q_online(s', a))``.

    Parameters
    ----------
    q_next_online, q_next_target : torch.Tensor
        Q-values of the next states, ``(..., n_actions)``, from the online and target networks.
    rewards, terminal : torch.Tensor
        ``(...)``; ``terminal`` is 1 only where the episode truly terminated (a time-limit
        truncation is 0 and bootstraps).
    gamma : float
        Discount.
    """
    next_a = q_next_online.argmax(dim=-1, keepdim=True)
    next_v = q_next_target.gather(-1, next_a).squeeze(-1)
    return rewards + gamma * (1.0 - terminal) * next_v


def dqn_targets(
    q_next_target: torch.Tensor, rewards: torch.Tensor, terminal: torch.Tensor, gamma: float
) -> torch.Tensor:
    """DQN targets ``r + gamma * (1 - terminal) * max_a Q_target(s', a)`` (``double=False``).

    Arguments as :func:`ddqn_targets`; the target network both selects and evaluates.
    """
    return rewards + gamma * (1.0 - terminal) * q_next_target.amax(dim=-1)


def loss_and_output_gradient(
    q_s: torch.Tensor,
    actions: torch.Tensor,
    y: torch.Tensor,
    demo: torch.Tensor | None,
    cfg: DDQNConfig,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The loss of each network and its gradient with respect to the network's outputs.

    Parameters
    ----------
    q_s : torch.Tensor
        ``Q(s_i, .)``, shape ``(K, B, n_actions)``.
    actions : torch.Tensor
        ``a_i``, shape ``(K, B, 1)`` int64.
    y : torch.Tensor
        The TD targets, ``(K, B)``: constants (no gradient flows through them).
    demo : torch.Tensor or None
        ``(K, B)``, 1 where the teacher acted (needed when ``margin_loss_weight > 0``).
    cfg : DDQNConfig
        ``loss`` (``"mse"`` or ``"huber"``), ``margin_loss_weight``, ``margin``.

    Returns
    -------
    loss : torch.Tensor
        ``(K,)``, the mean over the batch.
    dq : torch.Tensor
        ``dLoss/dQ(s_i, a)``, ``(K, B, n_actions)``, what :meth:`StackedMLP.backward` takes.
    """
    b = q_s.shape[1]
    q_sa = q_s.gather(2, actions).squeeze(2)
    diff = q_sa - y  # d_i = Q(s_i, a_i) - y_i
    if cfg.loss == "mse":
        # L = (1/B) sum_i d_i^2  =>  dL/dQ(s_i, a_i) = 2 d_i / B.
        loss = (diff * diff).mean(dim=1)
        g = diff * (2.0 / b)
    else:
        # Huber (delta 1): l(d) = d^2/2 for |d| < 1, |d| - 1/2 beyond, so l'(d) = d inside and
        # sign(d) outside, i.e. clamp(d, -1, 1); L = (1/B) sum_i l(d_i).
        ad = diff.abs()
        loss = torch.where(ad < 1.0, 0.5 * diff * diff, ad - 0.5).mean(dim=1)
        g = diff.clamp(-1.0, 1.0) * (1.0 / b)
    # Only the taken action's output enters the TD loss: dL/dQ(s_i, a) = 0 for a != a_i.
    dq = torch.zeros_like(q_s).scatter_(2, actions, g[..., None])
    if cfg.margin_loss_weight > 0:
        # DQfD margin on demo transitions: M_i = max_a [Q(s_i, a) + m (a != a_i)] - Q(s_i, a_i),
        # added as (lambda/B) sum_i demo_i M_i. Its (sub)gradient is +lambda demo_i / B at the
        # maximising action a*_i and -lambda demo_i / B at a_i (they cancel when a*_i = a_i).
        assert demo is not None
        margins = torch.full_like(q_s, cfg.margin).scatter_(2, actions, 0.0)
        augmented = q_s + margins
        a_star = augmented.argmax(dim=2, keepdim=True)
        margin_loss = (augmented.gather(2, a_star).squeeze(2) - q_sa) * demo
        loss = loss + cfg.margin_loss_weight * margin_loss.mean(dim=1)
        w = (cfg.margin_loss_weight / b) * demo[..., None]
        dq.scatter_add_(2, a_star, w)
        dq.scatter_add_(2, actions, -w)
    return loss, dq


def resolve_device(name: str) -> torch.device:
    """``"auto"`` → CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' requested but CUDA is not available")
    return torch.device(name)


class Step(NamedTuple):
    """What one environment step of one seed produced."""

    action: int
    reward: float  # the reward the agent learns from (shaped, when a wrapper shapes it)
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    by_teacher: bool

    @property
    def ends_episode(self) -> bool:
        """Whether the episode is over (terminated or truncated)."""
        return bool(self.terminated or self.truncated)


@dataclass
class _Episode:
    """The episode a seed is in."""

    obs: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    ret: float = 0.0  # return on the original reward
    length: int = 0
    horizon: int = 0  # guided start: the teacher acts for the first ``horizon`` steps


@dataclass
class _Counts:
    """A seed's running totals."""

    env_steps: int = 0  # teacher steps included
    teacher_steps: int = 0
    own_steps: int = 0  # steps in the training episodes (teacher-guided ones included)
    updates: int = 0  # gradient steps


@dataclass
class _LossMeter:
    """Sum of the value losses since the last episode end."""

    total: float = 0.0
    count: int = 0

    def take_mean(self, seed: int, where: str) -> float | None:
        """The mean since the last call (``None``: no gradient step); raises when not finite."""
        if self.count == 0:
            return None
        mean = self.total / self.count
        self.total, self.count = 0.0, 0
        if not math.isfinite(mean):
            raise TrainingDiverged(f"DDQN seed {seed}: loss became {mean} ({where})")
        return mean


@dataclass
class _Seed:
    """Everything one seed owns (never touched by another seed)."""

    index: int  # position in the call's seed list (its replay memory's slot)
    seed: int
    rng: np.random.Generator
    env: gym.Env
    teacher: Policy | None
    epsilon: float
    result: TrainingResult
    episode: _Episode = field(default_factory=_Episode)
    counts: _Counts = field(default_factory=_Counts)
    loss: _LossMeter = field(default_factory=_LossMeter)
    next_step_eval: int = 0  # eval_every_steps: evaluate at the first episode end at or past this
    guide_horizon: float = 0.0  # guided_schedule="performance": the curriculum's current horizon

    @property
    def episodes_done(self) -> int:
        return len(self.result.episodes)


class _Stack:
    """The online networks, target networks and Adam states of the seeds still training."""

    def __init__(self, sizes: tuple[int, ...], rows: list[torch.Tensor], cfg: DDQNConfig, device):
        flat = torch.stack(rows).to(device)
        self.sizes = sizes
        self.net = StackedMLP(sizes, flat)
        self.target = StackedMLP(sizes, flat.clone())
        self.opt = StackedAdam(flat, cfg.lr)
        self.device = device
        self._numpy_views()

    def _numpy_views(self) -> None:
        flat = self.net.flat
        self._cpu = flat if flat.device.type == "cpu" else None
        self.np_weights = self._views(flat.detach().cpu().numpy()) if self._cpu is not None else None

    def _views(self, arr: np.ndarray) -> list[np.ndarray]:
        k = arr.shape[0]
        out = []
        for offset, shape in self.net.entries:
            view = arr[:, offset : offset + math.prod(shape)]
            out.append(view.reshape(k, *shape) if len(shape) == 2 else view.reshape(k, 1, shape[0]))
        return out

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions of every row for one observation each, ``obs`` of shape ``(K, obs_dim)``."""
        ws = self.np_weights if self.np_weights is not None else self._views(self.net.flat.cpu().numpy())
        h = obs[:, None, :]
        last = len(ws) // 2 - 1
        with np.errstate(all="ignore"):  # a diverged network is reported by its loss, not here
            for i in range(last + 1):
                h = np.matmul(h, ws[2 * i]) + ws[2 * i + 1]
                if i < last:
                    np.maximum(h, 0.0, out=h)
        return np.argmax(h[:, 0, :], axis=1)

    def learn(
        self, batch: Batch, cfg: DDQNConfig, mask: np.ndarray | None, lrs: list[float] | None = None
    ) -> torch.Tensor:
        """One gradient step of every row on its minibatch (rows where ``mask`` is False keep their
        weights and Adam state; ``lrs``: each row's learning rate, when scheduled); returns each
        row's loss, ``(K,)``."""
        dev = self.device
        s = torch.from_numpy(batch.obs).to(dev)
        s2 = torch.from_numpy(batch.next_obs).to(dev)
        a = torch.from_numpy(batch.actions).to(dev)[..., None]
        r = torch.from_numpy(batch.rewards).to(dev)
        term = torch.from_numpy(batch.terminal).to(dev)
        b = cfg.batch_size
        q_next_target, _ = self.target.forward(s2)
        if cfg.double:  # one forward pass of the online net over s and s' together
            q, fc = self.net.forward(torch.cat([s, s2], dim=1), cache=True)
            q_s = q[:, :b]
            y = ddqn_targets(q[:, b:], q_next_target, r, term, cfg.gamma)
        else:  # the online net's values of s' are not needed
            q_s, fc = self.net.forward(s, cache=True)
            y = dqn_targets(q_next_target, r, term, cfg.gamma)
        demo = torch.from_numpy(batch.demo).to(dev).to(q_s.dtype) if cfg.margin_loss_weight > 0 else None
        loss, dq = loss_and_output_gradient(q_s, a, y, demo, cfg)
        grad = self.net.backward(fc, dq, rows=b)  # rows=b: s' carries no loss
        if cfg.grad_clip_norm is not None:
            clip_rows_(grad, cfg.grad_clip_norm)
        if lrs is None:
            self.opt.step(grad, mask)
        else:
            self.opt.step(grad, mask, lrs)
        return loss

    def keep(self, rows: list[int]) -> None:
        """Drop every row not in ``rows`` (seeds that finished)."""
        idx = torch.as_tensor(rows, dtype=torch.long, device=self.device)
        flat = self.net.flat.index_select(0, idx)
        self.opt = self.opt.select(rows, flat)
        self.net = StackedMLP(self.sizes, flat)
        self.target = StackedMLP(self.sizes, self.target.flat.index_select(0, idx))
        self._numpy_views()

    def copy_target(self, row: int) -> None:
        self.target.flat[row].copy_(self.net.flat[row])

    def soft_target(self, tau: float, mask: np.ndarray | None) -> None:
        mixed = self.target.flat * (1.0 - tau) + self.net.flat * tau
        if mask is None:
            self.target.flat.copy_(mixed)
        else:
            keep = torch.as_tensor(mask, device=self.device)[:, None]
            self.target.flat.copy_(torch.where(keep, mixed, self.target.flat))

    def policy(self, row: int) -> QNetworkPolicy:
        return QNetworkPolicy(self.net.numpy_weights(row))


class _Trainer:
    """The lockstep training loop of :func:`train_ddqn_ensemble` (one instance per call)."""

    def __init__(
        self,
        cfg: DDQNConfig,
        seeds: Sequence[int],
        env_id: str,
        env_kwargs: dict[str, Any],
        teacher: Policy | Sequence[Policy] | None,
        teacher_name: str | None,
        callback: Callback | None,
    ) -> None:
        if teacher is None or not isinstance(teacher, Sequence):
            teachers = [teacher] * len(seeds)
        elif len(teacher) != len(seeds):
            raise ConfigError(f"teacher: expected one teacher per seed ({len(seeds)}), got {len(teacher)}")
        else:
            teachers = list(teacher)
        if cfg.uses_teacher and any(t is None for t in teachers):
            raise ConfigError("teacher: prefill_episodes or guided_steps need a teacher policy")
        if cfg.demo_buffer and cfg.prefill_episodes == 0:
            raise ConfigError("demo_buffer: needs prefill_episodes > 0 (the demos come from the prefill)")
        self.defects = SeedReportDefects.of(cfg)
        if cfg.pretrain_steps and cfg.prefill_episodes == 0:
            raise ConfigError("pretrain_steps: needs prefill_episodes > 0 (pretraining uses the demos)")
        if cfg.pretrain_target_interval is not None and cfg.pretrain_steps == 0:
            raise ConfigError("pretrain_target_interval: needs pretrain_steps > 0")
        self.cfg = cfg
        self.decay_at = self.defects.epsilon_decays_on(cfg.epsilon_schedule)  # type: ignore[arg-type]
        self.env_id = env_id
        self.env_kwargs = env_kwargs
        self.callback = callback
        self.device = resolve_device(cfg.device)
        self.start = time.perf_counter()
        self.seeds: list[_Seed] = []
        rows: list[torch.Tensor] = []
        obs_dim = n_actions = 0
        for i, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            gen = torch.Generator().manual_seed(int(rng.integers(2**63 - 1)))
            env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
            if not isinstance(env.action_space, gym.spaces.Discrete):
                raise ConfigError(
                    f"env_id: DDQN needs a discrete action space, {env_id} has {env.action_space}"
                )
            obs_dim = int(np.prod(env.observation_space.shape))
            n_actions = int(env.action_space.n)
            self.sizes = (obs_dim, *cfg.hidden, n_actions)
            rows.append(init_row(self.sizes, gen))
            result = TrainingResult(
                method="ddqn",
                seed=int(seed),
                config=cfg.to_dict(),
                env_id=env_id,
                env_kwargs=dict(env_kwargs),
                policy=None,  # type: ignore[arg-type]  # set when the seed finishes
                teacher=teacher_name,
            )
            teacher_i = copy.deepcopy(teachers[i])
            self.seeds.append(_Seed(i, int(seed), rng, env, teacher_i, cfg.epsilon_start, result))
            self.seeds[-1].guide_horizon = float(cfg.guided_steps)
        self.n_actions = n_actions
        self.stack = _Stack(self.sizes, rows, cfg, self.device)
        self.active: list[_Seed] = list(self.seeds)  # row r of the stack is active[r]
        self.teacher_data: list[TeacherEpisodes | None] = [None] * len(self.seeds)
        demo_capacity = 0
        if cfg.prefill_episodes:
            for s in self.seeds:
                data = collect_teacher_episodes(
                    s.teacher, env_id, cfg.prefill_episodes, int(s.rng.integers(2**31 - 1)), env_kwargs
                )
                self.teacher_data[s.index] = data
                demo_capacity = max(demo_capacity, data.steps)
        self.buffers = ReplayBuffers(
            len(self.seeds), cfg.buffer_size, obs_dim, demo_capacity if cfg.demo_buffer else 0
        )
        self.demo_count = round(cfg.demo_fraction * cfg.batch_size) if cfg.demo_buffer else 0

    # ----- one gradient step of the seeds at some stack rows -----
    def _batch(self, rows: list[int], demo_only: bool = False) -> Batch:
        slots = [self.active[r].index for r in rows]
        rngs = [self.active[r].rng for r in rows]
        if demo_only:
            if self.buffers.demos is not None:
                batch = _sample_demos(self.buffers, slots, rngs, self.cfg.batch_size)
            else:
                batch = self.buffers.sample(slots, rngs, self.cfg.batch_size)
        else:
            batch = self.buffers.sample(slots, rngs, self.cfg.batch_size, self.demo_count)
        if len(rows) == len(self.active):
            return batch
        full = []  # rows that sit out get zeros (their update is masked away)
        for arr in (batch.obs, batch.actions, batch.rewards, batch.next_obs, batch.terminal, batch.demo):
            out = np.zeros((len(self.active), *arr.shape[1:]), dtype=arr.dtype)
            out[rows] = arr
            full.append(out)
        return Batch(*full)

    def update(self, rows: list[int], demo_only: bool = False) -> None:
        """One gradient step of the seeds at stack ``rows`` (``demo_only``: on demos alone)."""
        cfg = self.cfg
        k = len(self.active)
        mask = None if len(rows) == k else np.isin(np.arange(k), rows)
        lrs = None
        if cfg.lr_schedule != "constant":
            lrs = [cfg.lr_at(self._progress(s)) for s in self.active]
        losses = self.stack.learn(self._batch(rows, demo_only), cfg, mask, lrs).detach().cpu().numpy()
        for row in rows:
            seed = self.active[row]
            seed.loss.total += float(losses[row])
            seed.loss.count += 1
            seed.counts.updates += 1
            if self.decay_at == "update":
                self._decay_epsilon(seed)
            if cfg.target_update == "periodic" and seed.counts.updates % cfg.target_update_interval == 0:
                self.stack.copy_target(row)
        if cfg.target_update == "soft":
            self.stack.soft_target(cfg.tau, mask)

    def _progress(self, s: _Seed) -> float:
        """The spent fraction of seed ``s``'s budget (``max_env_steps`` when set, else episodes)."""
        cfg = self.cfg
        if cfg.max_env_steps is not None:
            return s.counts.env_steps / cfg.max_env_steps
        return s.episodes_done / cfg.episodes

    def _decay_epsilon(self, s: _Seed) -> None:
        s.epsilon = max(self.cfg.epsilon_min, s.epsilon * self.cfg.epsilon_decay)

    # ----- before interaction: teacher prefill and pretraining -----
    def prefill(self) -> None:
        cfg = self.cfg
        for s in self.seeds:
            data = self.teacher_data[s.index]
            if data is None:
                continue
            s.counts.env_steps += data.steps
            s.counts.teacher_steps += data.steps
            if not self.defects.prefill_learns:
                self.buffers.extend(
                    s.index,
                    data.obs,
                    data.actions,
                    data.rewards,
                    data.next_obs,
                    self.defects.terminal_flag(data.terminated, data.truncated),
                    demo=True,
                    to_demo_buffer=cfg.demo_buffer,
                )
        if self.defects.prefill_learns and cfg.prefill_episodes:
            prefill_with_learning(self)
        every = cfg.pretrain_target_interval
        for n in range(1, cfg.pretrain_steps + 1):
            self.update(list(range(len(self.active))), demo_only=True)
            if every is not None and n % every == 0:
                for row in range(len(self.active)):
                    self.stack.copy_target(row)
        for s in self.seeds:
            s.loss.take_mean(s.seed, "prefill/pretraining")

    # ----- the interaction loop -----
    def _start_episode(self, s: _Seed) -> None:
        cfg = self.cfg
        first = s.episodes_done == 0
        obs, _ = s.env.reset(seed=int(s.rng.integers(2**31 - 1))) if first else s.env.reset()
        s.episode = _Episode(obs=np.asarray(obs, dtype=np.float32))
        if cfg.guided_steps:
            if cfg.guided_schedule == "performance":
                s.episode.horizon = round(s.guide_horizon)
            else:
                frac = max(0.0, 1.0 - s.episodes_done / cfg.guided_episodes)
                s.episode.horizon = round(cfg.guided_steps * frac)
            if s.episode.horizon and hasattr(s.teacher, "reset"):
                s.teacher.reset(1)  # type: ignore[union-attr]

    def _act(self, s: _Seed, greedy_action: int) -> tuple[int, bool]:
        """The action of seed ``s`` and whether the teacher chose it (guided start)."""
        if s.episode.length < s.episode.horizon:
            return int(s.teacher.act(s.episode.obs)), True  # type: ignore[union-attr]
        if s.rng.random() < s.epsilon:
            return int(s.rng.integers(self.n_actions)), False
        return int(greedy_action), False

    def _env_step(self, s: _Seed, action: int, by_teacher: bool) -> Step:
        next_obs, reward, terminated, truncated, info = s.env.step(action)
        s.episode.ret += float(info.get("original_reward", reward))
        s.episode.length += 1
        s.counts.env_steps += 1
        s.counts.teacher_steps += by_teacher
        s.counts.own_steps += 1
        if self.decay_at == "step":
            self._decay_epsilon(s)
        return Step(action, float(reward), next_obs, terminated, truncated, by_teacher)

    def _store(self, seeds: list[_Seed], obs: np.ndarray, steps: list[Step]) -> None:
        """Write each seed's transition ``(obs, step)`` into its replay memory."""
        self.buffers.add(
            np.array([s.index for s in seeds]),
            obs,
            np.array([st.action for st in steps]),
            np.array([st.reward for st in steps]),
            np.stack([st.next_obs for st in steps]),
            self.defects.terminal_flag(
                np.array([st.terminated for st in steps]), np.array([st.truncated for st in steps])
            ),
            np.array([st.by_teacher for st in steps]),
        )

    def _evaluate(self, s: _Seed, row: int) -> None:
        """Greedy evaluation of stack row ``row``; keeps its weights when it is the best so far."""
        cfg = self.cfg
        policy = self.stack.policy(row)  # a copy of the row's weights
        res = evaluate(policy, self.env_id, cfg.eval_episodes, cfg.eval_seed, **self.env_kwargs)
        record = EvaluationRecord.of(
            res,
            episode=s.episodes_done,
            env_steps=s.counts.env_steps,
            teacher_steps=s.counts.teacher_steps,
            wall_seconds=time.perf_counter() - self.start,
        )
        s.result.evaluations.append(record)
        if cfg.eval_every_steps:
            s.next_step_eval = (s.counts.env_steps // cfg.eval_every_steps + 1) * cfg.eval_every_steps
        if cfg.guided_schedule == "performance" and record.mean_return >= cfg.guided_threshold:
            s.guide_horizon = max(0.0, s.guide_horizon - cfg.guided_steps / cfg.guided_stages)
        if keeps_best(record, s.result.best_evaluation):
            s.result.best_evaluation, s.result.best_policy = record, policy
        if self.callback:
            self.callback(s.seed, record)

    def _solved(self, s: _Seed) -> bool:
        """The report's criterion: mean training return of the last ``solved_window`` episodes."""
        cfg = self.cfg
        if not self.defects.can_judge_solved(s.episodes_done, cfg.solved_window):
            return False
        window = [e.episode_return for e in s.result.episodes[-cfg.solved_window :]]
        return sum(window) / len(window) >= cfg.solved_threshold

    def _end_episode(self, s: _Seed, row: int, step: Step) -> bool:
        """Record the episode; returns True when this seed is finished."""
        cfg = self.cfg
        number = s.episodes_done + 1
        try:
            mean_loss = s.loss.take_mean(s.seed, f"episode {number}")
        except TrainingDiverged as exc:
            if cfg.on_divergence == "raise":
                raise
            s.result.failed = str(exc)
            return True
        record = EpisodeRecord(
            episode=number,
            env_steps=s.counts.env_steps,
            teacher_steps=s.counts.teacher_steps,
            episode_return=s.episode.ret,
            length=s.episode.length,
            terminated=bool(step.terminated),
            truncated=bool(step.truncated and not step.terminated),
            epsilon=s.epsilon,
            mean_loss=mean_loss,
            wall_seconds=time.perf_counter() - self.start,
            guided_horizon=s.episode.horizon if cfg.guided_steps else None,
        )
        s.result.episodes.append(record)
        if self.callback:
            self.callback(s.seed, record)
        if cfg.target_update == "episode":
            self.stack.copy_target(row)
        if self.decay_at == "episode":
            self._decay_epsilon(s)
        solved = self._solved(s)
        if solved and s.result.solved_at_episode is None:
            s.result.solved_at_episode = number
        done = (
            number >= cfg.episodes
            or (cfg.max_env_steps is not None and s.counts.env_steps >= cfg.max_env_steps)
            or (solved and cfg.stop_on_solved)
        )
        due = (cfg.eval_every and number % cfg.eval_every == 0) or (
            cfg.eval_every_steps and s.counts.env_steps >= s.next_step_eval
        )
        if due or (done and cfg.final_eval):
            self._evaluate(s, row)
            if cfg.eval_stop_threshold is not None:
                done = done or s.result.evaluations[-1].mean_return >= cfg.eval_stop_threshold
        if not done:
            self._start_episode(s)
        return done

    def _finish(self, s: _Seed, row: int) -> None:
        s.result.policy = self.stack.policy(row)
        s.result.wall_seconds = time.perf_counter() - self.start
        s.env.close()

    def _spent_before_training(self) -> None:
        """Finish the seeds whose budget the teacher already spent (``max_env_steps``)."""
        cfg = self.cfg
        if cfg.max_env_steps is None:
            return
        spent = [row for row, s in enumerate(self.active) if s.counts.env_steps >= cfg.max_env_steps]
        for row in spent:
            s = self.active[row]
            if cfg.final_eval and not s.result.evaluations:
                self._evaluate(s, row)
            self._finish(s, row)
        if spent:
            keep = [row for row in range(len(self.active)) if row not in spent]
            self.active = [self.active[row] for row in keep]
            if keep:
                self.stack.keep(keep)

    def run(self) -> list[TrainingResult]:
        cfg = self.cfg
        self.prefill()
        if cfg.eval_every or cfg.eval_every_steps:  # episode 0: what prefill/pretraining achieved
            for row, s in enumerate(self.active):
                self._evaluate(s, row)
        self._spent_before_training()
        for s in self.active:
            self._start_episode(s)
        while self.active:
            active = self.active
            obs = np.stack([s.episode.obs for s in active])
            greedy = self.stack.greedy(obs)
            steps = [self._env_step(s, *self._act(s, greedy[row])) for row, s in enumerate(active)]
            self._store(active, obs, steps)
            sizes = self.buffers.sizes()
            learning = [
                row
                for row, s in enumerate(active)
                if sizes[s.index] >= cfg.start_learning_at and s.counts.own_steps % cfg.train_freq == 0
            ]
            if learning:
                self.update(learning)
            finished = []
            for row, (s, step) in enumerate(zip(active, steps, strict=True)):
                s.episode.obs = np.asarray(step.next_obs, dtype=np.float32)
                if step.ends_episode and self._end_episode(s, row, step):
                    finished.append(row)
            if finished:
                for row in finished:
                    self._finish(active[row], row)
                keep = [row for row in range(len(active)) if row not in finished]
                self.active = [active[row] for row in keep]
                if keep:
                    self.stack.keep(keep)
        return [s.result for s in self.seeds]


def _sample_demos(buffers: ReplayBuffers, slots, rngs, batch_size: int) -> Batch:
    """A minibatch drawn from the demo memories only (pretraining)."""
    demos = buffers.demos
    slots_arr = np.asarray(slots, dtype=np.int64)
    idx = np.stack(
        [rng.integers(0, demos.size[s], batch_size) for s, rng in zip(slots_arr, rngs, strict=True)]
    )
    return Batch(*demos.gather(slots_arr, idx))


def train_ddqn_ensemble(
    config: DDQNConfig | None = None,
    seeds: Sequence[int] = (0,),
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    teacher: Policy | Sequence[Policy] | None = None,
    teacher_name: str | None = None,
    callback: Callback | None = None,
    charge_steps: int | Sequence[int] = 0,
) -> list[TrainingResult]:
    """Train one independent DDQN agent per seed, all in one batched stack; one result per seed.

    Parameters
    ----------
    config : DDQNConfig, optional
        Hyper-parameters (the report's defaults with its defects fixed).
    seeds : sequence of int
        One agent per seed, in this order in the result. A seed's result is the same whichever
        other seeds train beside it.
    env_id : str
        Gymnasium id of the training (and evaluation) environment.
    env_kwargs : dict, optional
        Keyword arguments of ``gymnasium.make(env_id, ...)``.
    teacher : Policy or sequence of Policy, optional
        Needed for ``prefill_episodes`` and ``guided_steps``: any policy (e.g.
        ``load_policy("lqr")``), copied per seed, or one teacher per seed (e.g. each seed's own
        hill-climbing result).
    teacher_name : str, optional
        Recorded in the results and in saved metadata.
    callback : callable, optional
        ``callback(seed, record)`` for every episode and evaluation record as it is made.
    charge_steps : int or sequence of int
        Environment steps spent before this call to make the teacher (e.g. training a
        hill-climbing teacher), added to the seed's ``env_steps`` and ``teacher_steps`` (one
        number for all seeds, or one per seed).

    Raises
    ------
    TrainingDiverged
        A loss became NaN/inf (with ``on_divergence="raise"``).
    ValueError
        Inconsistent options (e.g. prefill without a teacher).
    """
    cfg = config or DDQNConfig()
    if len(seeds) == 0:
        raise ConfigError("seeds: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: expected distinct seeds, got {list(seeds)}")
    previous = torch.get_num_threads()
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    # Adam moments of parameters with zero gradient (dead ReLUs) decay through the subnormal
    # range, where CPU arithmetic is very slow; flushing subnormals to zero made training ~20%
    # faster (measured) and is deterministic. PyTorch's default (off) is restored afterwards.
    flushed = torch.set_flush_denormal(True)
    try:
        trainer = _Trainer(cfg, seeds, env_id, dict(env_kwargs or {}), teacher, teacher_name, callback)
        charges = [charge_steps] * len(seeds) if isinstance(charge_steps, int) else list(charge_steps)
        if len(charges) != len(seeds):
            raise ValueError(f"charge_steps: expected one number per seed ({len(seeds)}), got {len(charges)}")
        for s, charge in zip(trainer.seeds, charges, strict=True):
            s.counts.env_steps = s.counts.teacher_steps = int(charge)
        return trainer.run()
    finally:
        torch.set_num_threads(previous)
        if flushed:
            torch.set_flush_denormal(False)


def train_ddqn(
    config: DDQNConfig | None = None,
    seed: int = 0,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    teacher: Policy | None = None,
    teacher_name: str | None = None,
    callback: Callback | None = None,
    charge_steps: int = 0,
) -> TrainingResult:
    """Train one DDQN agent (the K = 1 case of :func:`train_ddqn_ensemble`, same arguments)."""
    return train_ddqn_ensemble(
        config, [seed], env_id, env_kwargs, teacher, teacher_name, callback, charge_steps
    )[0]
