"""Double DQN (or plain DQN), alone or as a batched ensemble of independent seeds, with optional teacher help.

One implementation trains ``K`` seeds in lockstep: each seed has its own environment, replay
memory, numpy generator, torch generator, network, target network and Adam state; the networks of
all seeds are the rows of one parameter stack (:mod:`cartpole_lab.agents.networks`), so a gradient
step of ten seeds costs little more than one. :func:`train_ddqn` is the K = 1 case. A seed's
results do not depend on which other seeds train beside it.

Per environment step of every seed: act (epsilon-greedy, greedy values from a numpy forward pass;
or the teacher during a guided start), step its environment, store the transition, and take one
gradient step on a minibatch of 64 (the report's schedule). The Double-DQN target is
``r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a))``: only true termination
cuts it, time-limit truncation bootstraps (unless ``truncation_as_terminal``). With
``double=False`` it is DQN's ``r + gamma * (1 - terminated) * max_a Q_target(s', a)``.

With ``eval_every > 0`` each seed is evaluated greedily at episode 0 (after any prefill and
pretraining) and every ``eval_every`` episodes; the network of the evaluation with the highest mean
return is copied out as the best checkpoint (only when it improves, so it costs nothing per step).
Evaluations use their own seeded episodes and consume none of the training's randomness.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.agents.networks import StackedAdam, StackedMLP, init_row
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


def resolve_device(name: str) -> torch.device:
    """``"auto"`` → CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device: 'cuda' requested but CUDA is not available")
    return torch.device(name)


@dataclass
class _Seed:
    """Everything one seed owns (never touched by another seed)."""

    index: int
    seed: int
    rng: np.random.Generator
    env: gym.Env
    teacher: Policy | None
    epsilon: float
    obs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    episode: int = 0
    ep_return: float = 0.0
    ep_length: int = 0
    ep_teacher_steps: int = 0
    horizon: int = 0
    env_steps: int = 0
    teacher_steps: int = 0
    own_steps: int = 0
    updates: int = 0
    loss_sum: float = 0.0
    loss_count: int = 0
    returns: list[float] = field(default_factory=list)
    result: TrainingResult | None = None
    best: EvaluationRecord | None = None
    best_policy: QNetworkPolicy | None = None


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
            raise ValueError(f"teacher: expected one teacher per seed ({len(seeds)}), got {len(teacher)}")
        else:
            teachers = list(teacher)
        if cfg.uses_teacher and any(t is None for t in teachers):
            raise ValueError("teacher: prefill_episodes or guided_steps need a teacher policy")
        if cfg.demo_buffer and cfg.prefill_episodes == 0:
            raise ValueError("demo_buffer: needs prefill_episodes > 0 (the demos come from the prefill)")
        if cfg.demo_buffer and cfg.epsilon_decay_per_update:
            raise ValueError(
                "epsilon_decay_per_update: reproduces the report's prefill, which has no demo buffer "
                "(use it without demo_buffer)"
            )
        if cfg.pretrain_steps and cfg.prefill_episodes == 0:
            raise ValueError("pretrain_steps: needs prefill_episodes > 0 (pretraining uses the demos)")
        self.cfg = cfg
        self.env_id = env_id
        self.env_kwargs = env_kwargs
        self.teacher_name = teacher_name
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
                raise ValueError(
                    f"env_id: DDQN needs a discrete action space, {env_id} has {env.action_space}"
                )
            obs_dim = int(np.prod(env.observation_space.shape))
            n_actions = int(env.action_space.n)
            self.sizes = (obs_dim, *cfg.hidden, n_actions)
            rows.append(init_row(self.sizes, gen))
            s = _Seed(i, int(seed), rng, env, copy.deepcopy(teachers[i]), cfg.epsilon_start)
            self.seeds.append(s)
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

    # ----- one gradient step for the rows in ``mask`` (all rows when None) -----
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
        """One gradient step of the seeds at stack ``rows``."""
        cfg = self.cfg
        k = len(self.active)
        mask = None if len(rows) == k else np.isin(np.arange(k), rows)
        batch = self._batch(rows, demo_only)
        dev = self.device
        s = torch.from_numpy(batch.obs).to(dev)
        s2 = torch.from_numpy(batch.next_obs).to(dev)
        a = torch.from_numpy(batch.actions).to(dev)[..., None]
        r = torch.from_numpy(batch.rewards).to(dev)
        term = torch.from_numpy(batch.terminal).to(dev)
        b = cfg.batch_size
        net, target = self.stack.net, self.stack.target
        q_next_target, _ = target.forward(s2)
        if cfg.double:
            q, fc = net.forward(torch.cat([s, s2], dim=1), cache=True)
            q_s = q[:, :b]
            y = ddqn_targets(q[:, b:], q_next_target, r, term, cfg.gamma)
        else:  # the online net's values of s' are not needed
            q_s, fc = net.forward(s, cache=True)
            y = dqn_targets(q_next_target, r, term, cfg.gamma)
        q_sa = q_s.gather(2, a).squeeze(2)
        diff = q_sa - y
        if cfg.loss == "mse":
            loss = (diff * diff).mean(dim=1)
            g = diff * (2.0 / b)
        else:
            ad = diff.abs()
            loss = torch.where(ad < 1.0, 0.5 * diff * diff, ad - 0.5).mean(dim=1)
            g = diff.clamp(-1.0, 1.0) * (1.0 / b)
        dq = torch.zeros_like(q_s).scatter_(2, a, g[..., None])
        if cfg.margin_loss_weight > 0:
            demo = torch.from_numpy(batch.demo).to(dev).to(q_s.dtype)
            margins = torch.full_like(q_s, cfg.margin).scatter_(2, a, 0.0)
            augmented = q_s + margins
            a_star = augmented.argmax(dim=2, keepdim=True)
            margin_loss = (augmented.gather(2, a_star).squeeze(2) - q_sa) * demo
            loss = loss + cfg.margin_loss_weight * margin_loss.mean(dim=1)
            w = (cfg.margin_loss_weight / b) * demo[..., None]
            dq.scatter_add_(2, a_star, w)
            dq.scatter_add_(2, a, -w)
        grad = net.backward(fc, dq, rows=b)
        self.stack.opt.step(grad, mask)
        losses = loss.detach().cpu().numpy()
        for row in rows:
            seed = self.active[row]
            seed.loss_sum += float(losses[row])
            seed.loss_count += 1
            seed.updates += 1
            if cfg.epsilon_decay_per_update:
                seed.epsilon = max(cfg.epsilon_min, seed.epsilon * cfg.epsilon_decay)
            if cfg.target_update == "periodic" and seed.updates % cfg.target_update_interval == 0:
                self.stack.copy_target(row)
        if cfg.target_update == "soft":
            self.stack.soft_target(cfg.tau, mask)

    def _check_loss(self, seed: _Seed, where: str) -> float | None:
        if seed.loss_count == 0:
            return None
        mean = seed.loss_sum / seed.loss_count
        seed.loss_sum, seed.loss_count = 0.0, 0
        if not math.isfinite(mean):
            raise TrainingDiverged(f"DDQN seed {seed.seed}: loss became {mean} ({where})")
        return mean

    # ----- before interaction: teacher prefill and pretraining -----
    def prefill(self) -> None:
        cfg = self.cfg
        for s in self.seeds:
            data = self.teacher_data[s.index]
            if data is None:
                continue
            s.env_steps += data.steps
            s.teacher_steps += data.steps
            terminal = data.terminated | data.truncated if cfg.truncation_as_terminal else data.terminated
            if not cfg.epsilon_decay_per_update:
                self.buffers.extend(
                    s.index,
                    data.obs,
                    data.actions,
                    data.rewards,
                    data.next_obs,
                    terminal.astype(np.float32),
                    demo=True,
                    to_demo_buffer=cfg.demo_buffer,
                )
        if cfg.epsilon_decay_per_update and cfg.prefill_episodes:
            self._prefill_learning()
        for _ in range(cfg.pretrain_steps):
            self.update(list(range(len(self.active))), demo_only=True)
        for s in self.seeds:
            self._check_loss(s, "prefill/pretraining")

    def _prefill_learning(self) -> None:
        """Defect 1 as the report has it: prefill adds one transition at a time and learns after
        each (epsilon decaying per gradient step)."""
        cfg = self.cfg
        start = cfg.start_learning_at
        data = [self.teacher_data[s.index] for s in self.active]
        longest = max(d.steps for d in data if d is not None)
        for t in range(longest):
            rows = []
            for row, (s, d) in enumerate(zip(self.active, data, strict=True)):
                if d is None or t >= d.steps:
                    continue
                term = d.terminated[t] or (cfg.truncation_as_terminal and d.truncated[t])
                self.buffers.extend(
                    s.index,
                    d.obs[t : t + 1],
                    d.actions[t : t + 1],
                    d.rewards[t : t + 1],
                    d.next_obs[t : t + 1],
                    np.array([term], dtype=np.float32),
                    demo=True,
                    to_demo_buffer=cfg.demo_buffer,
                )
                size = self.buffers.demo_sizes() if cfg.demo_buffer else self.buffers.sizes()
                if size[s.index] >= start:
                    rows.append(row)
            if rows:
                self.update(rows)

    # ----- the interaction loop -----
    def _start_episode(self, s: _Seed) -> None:
        cfg = self.cfg
        if s.episode == 0:
            s.obs, _ = s.env.reset(seed=int(s.rng.integers(2**31 - 1)))
        else:
            s.obs, _ = s.env.reset()
        s.obs = np.asarray(s.obs, dtype=np.float32)
        s.ep_return, s.ep_length, s.ep_teacher_steps = 0.0, 0, 0
        if cfg.guided_steps:
            frac = max(0.0, 1.0 - s.episode / cfg.guided_episodes)
            s.horizon = round(cfg.guided_steps * frac)
            if s.horizon and hasattr(s.teacher, "reset"):
                s.teacher.reset(1)  # type: ignore[union-attr]

    def _evaluate(self, s: _Seed, row: int) -> None:
        """Greedy evaluation of stack row ``row``; keeps its weights when it is the best so far."""
        cfg = self.cfg
        policy = self.stack.policy(row)  # a copy of the row's weights
        res = evaluate(policy, self.env_id, cfg.eval_episodes, cfg.eval_seed, **self.env_kwargs)
        record = EvaluationRecord(
            episode=s.episode,
            env_steps=s.env_steps,
            teacher_steps=s.teacher_steps,
            mean_return=float(res.returns.mean()),
            std_return=float(res.returns.std()),
            min_return=float(res.returns.min()),
            max_return=float(res.returns.max()),
            episodes=cfg.eval_episodes,
            seed=cfg.eval_seed,
            wall_seconds=time.perf_counter() - self.start,
        )
        s.result.evaluations.append(record)  # type: ignore[union-attr]
        if keeps_best(record, s.best):
            s.best, s.best_policy = record, policy
        if self.callback:
            self.callback(s.seed, record)

    def _solved(self, s: _Seed) -> bool:
        cfg = self.cfg
        window = s.returns[-cfg.solved_window :]
        if len(window) < cfg.solved_window and not cfg.short_window_solved:
            return False
        return sum(window) / len(window) >= cfg.solved_threshold

    def _end_episode(self, s: _Seed, row: int, terminated: bool, truncated: bool) -> bool:
        """Record the episode; returns True when this seed is finished."""
        cfg = self.cfg
        s.episode += 1
        s.returns.append(s.ep_return)
        try:
            mean_loss = self._check_loss(s, f"episode {s.episode}")
        except TrainingDiverged as exc:
            if cfg.on_divergence == "raise":
                raise
            s.result.failed = str(exc)  # type: ignore[union-attr]
            return True
        record = EpisodeRecord(
            episode=s.episode,
            env_steps=s.env_steps,
            teacher_steps=s.teacher_steps,
            episode_return=s.ep_return,
            length=s.ep_length,
            terminated=bool(terminated),
            truncated=bool(truncated and not terminated),
            epsilon=s.epsilon,
            mean_loss=mean_loss,
            wall_seconds=time.perf_counter() - self.start,
        )
        s.result.episodes.append(record)  # type: ignore[union-attr]
        if self.callback:
            self.callback(s.seed, record)
        if cfg.target_update == "episode":
            self.stack.copy_target(row)
        if cfg.epsilon_schedule == "episode" and not cfg.epsilon_decay_per_update:
            s.epsilon = max(cfg.epsilon_min, s.epsilon * cfg.epsilon_decay)
        solved = self._solved(s)
        if solved and s.result.solved_at_episode is None:  # type: ignore[union-attr]
            s.result.solved_at_episode = s.episode  # type: ignore[union-attr]
        done = (
            s.episode >= cfg.episodes
            or (cfg.max_env_steps is not None and s.env_steps >= cfg.max_env_steps)
            or (solved and cfg.stop_on_solved)
        )
        if (cfg.eval_every and s.episode % cfg.eval_every == 0) or (done and cfg.final_eval):
            self._evaluate(s, row)
            if cfg.eval_stop_threshold is not None:
                done = done or s.result.evaluations[-1].mean_return >= cfg.eval_stop_threshold  # type: ignore[union-attr]
        if not done:
            self._start_episode(s)
        return done

    def _finish(self, s: _Seed, row: int) -> None:
        result = s.result
        result.policy = self.stack.policy(row)  # type: ignore[union-attr]
        result.best_policy, result.best_evaluation = s.best_policy, s.best  # type: ignore[union-attr]
        result.wall_seconds = time.perf_counter() - self.start  # type: ignore[union-attr]
        s.env.close()

    def run(self) -> list[TrainingResult]:
        cfg = self.cfg
        for s in self.seeds:
            s.result = TrainingResult(
                method="ddqn",
                seed=s.seed,
                config=cfg.to_dict(),
                env_id=self.env_id,
                env_kwargs=dict(self.env_kwargs),
                policy=None,  # type: ignore[arg-type]
                teacher=self.teacher_name,
            )
        self.prefill()
        if cfg.eval_every:  # episode 0: what the prefill/pretraining alone achieved
            for row, s in enumerate(self.active):
                self._evaluate(s, row)
        for s in self.seeds:
            self._start_episode(s)
        start = cfg.start_learning_at
        n_actions = self.n_actions
        while self.active:
            active = self.active
            obs = np.stack([s.obs for s in active])
            greedy = self.stack.greedy(obs)
            steps = []
            for row, s in enumerate(active):
                if s.ep_length < s.horizon:
                    action = int(s.teacher.act(s.obs))  # type: ignore[union-attr]
                    s.teacher_steps += 1
                    s.ep_teacher_steps += 1
                    by_teacher = True
                else:
                    by_teacher = False
                    if s.rng.random() < s.epsilon:
                        action = int(s.rng.integers(n_actions))
                    else:
                        action = int(greedy[row])
                next_obs, reward, terminated, truncated, info = s.env.step(action)
                s.ep_return += float(info.get("original_reward", reward))
                s.ep_length += 1
                s.env_steps += 1
                s.own_steps += 1
                steps.append((action, float(reward), next_obs, terminated, truncated, by_teacher))
                if cfg.epsilon_schedule == "step" and not cfg.epsilon_decay_per_update:
                    s.epsilon = max(cfg.epsilon_min, s.epsilon * cfg.epsilon_decay)
            slots = np.array([s.index for s in active])
            term = np.array(
                [st[3] or (cfg.truncation_as_terminal and st[4]) for st in steps], dtype=np.float32
            )
            self.buffers.add(
                slots,
                obs,
                np.array([st[0] for st in steps]),
                np.array([st[1] for st in steps]),
                np.stack([st[2] for st in steps]),
                term,
                np.array([st[5] for st in steps]),
            )
            sizes = self.buffers.sizes()
            rows = [
                row
                for row, s in enumerate(active)
                if sizes[s.index] >= start and s.own_steps % cfg.train_freq == 0
            ]
            if rows:
                self.update(rows)
            finished = []
            for row, (s, st) in enumerate(zip(active, steps, strict=True)):
                s.obs = np.asarray(st[2], dtype=np.float32)
                if (st[3] or st[4]) and self._end_episode(s, row, st[3], st[4]):
                    finished.append(row)
            if finished:
                for row in finished:
                    self._finish(active[row], row)
                keep = [row for row in range(len(active)) if row not in finished]
                self.active = [active[row] for row in keep]
                if keep:
                    self.stack.keep(keep)
        return [s.result for s in self.seeds]  # type: ignore[misc]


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
        raise ValueError("seeds: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: expected distinct seeds, got {list(seeds)}")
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
            s.env_steps = s.teacher_steps = int(charge)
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
