"""Double DQN (or plain DQN), alone or as a batched ensemble of independent seeds, with optional teacher help.

Per environment step of a seed: act epsilon-greedily (or let the teacher act during a guided
start), step the environment, store the transition, and take one gradient step on a minibatch
from the replay memory, towards ``r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a))``
(DQN's ``max_a Q_target(s', a)`` with ``double=False``; time-limit truncation bootstraps). After
each episode: copy the target network, decay epsilon, test "solved", and evaluate greedily when
due, keeping the network of the best evaluation as the best checkpoint.

:mod:`cartpole_lab.agents.reference` is the same algorithm for one seed written the plain way
(autograd, ``torch.optim.Adam``), tested against this one; this is its fast form, shaped like it:
:meth:`DDQNTrainer.run` is the loop, read top to bottom. ``K`` seeds train in lockstep, each with
its own environment, replay memory, generators, networks and Adam state, as the rows of one
:class:`~cartpole_lab.agents.networks.QNetworkStack`; a seed's results do not depend on the seeds
beside it. The loop asks, at fixed points, the objects that know what plain DDQN does not: the
teacher's features (:class:`~cartpole_lab.agents.assist.TeacherAssist`), the report's defects
(:class:`~cartpole_lab.agents.defects.SeedReportDefects`), each seed's per-episode bookkeeping
(:class:`~cartpole_lab.agents.hooks.EpisodeHook`: the safety counts) and the freeze
(:class:`~cartpole_lab.agents.freeze.FreezeRule`). Evaluations use no training randomness.

The stability remedies (all off by default, see :class:`~cartpole_lab.agents.config.DDQNConfig`):
n-step returns (each seed's :class:`~cartpole_lab.agents.nstep.NStepWindow` between the step and
the store), dueling heads and acting weights (in the stack), a terminal reserve (in the replay
memories), and the freeze (a seed stops learning after enough good greedy evaluations).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from cartpole_lab.agents.assist import TeacherAssist
from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.defects import SeedReportDefects
from cartpole_lab.agents.freeze import FreezeRule
from cartpole_lab.agents.networks import (
    QNetworkStack,
    init_row,
    network_sizes,
    resolve_device,
    small_network_settings,
)
from cartpole_lab.agents.nstep import store_n_steps
from cartpole_lab.agents.replay import Batch, ReplayBuffers
from cartpole_lab.agents.results import (
    Callback,
    EpisodeRecord,
    EvaluationRecord,
    TrainingDiverged,
    TrainingResult,
    keeps_best,
)
from cartpole_lab.agents.seeds import SeedState, charges_per_seed
from cartpole_lab.controllers.base import Policy
from cartpole_lab.envs.registration import DEFAULT_ENV_ID
from cartpole_lab.evaluation import evaluate_policies


class DDQNTrainer:
    """The lockstep training of :func:`train_ddqn_ensemble`: one instance per call, :meth:`run` once.

    Arguments as :func:`train_ddqn_ensemble`. Building it draws each seed's network (and, with a
    prefill, runs the teacher's episodes); nothing trains before :meth:`run`. Its parts are public
    for tests and benchmarks: ``seeds`` (:class:`SeedState`), ``stack`` (row ``r`` is
    ``active[r]``), ``buffers``, ``assist``, :meth:`sample` and :meth:`update`.
    """

    def __init__(
        self,
        cfg: DDQNConfig,
        seeds: Sequence[int],
        env_id: str = DEFAULT_ENV_ID,
        env_kwargs: dict[str, Any] | None = None,
        teacher: Policy | Sequence[Policy] | None = None,
        teacher_name: str | None = None,
        callback: Callback | None = None,
        charge_steps: int | Sequence[int] = 0,
    ) -> None:
        charges = charges_per_seed(seeds, charge_steps)
        self.cfg, self.env_id, self.env_kwargs, self.callback = cfg, env_id, dict(env_kwargs or {}), callback
        self.defects = SeedReportDefects.of(cfg)
        self.assist = TeacherAssist(cfg, self.defects, teacher, len(seeds))
        self.decay_at = self.defects.epsilon_decays_on(cfg.epsilon_schedule)
        self.freeze = FreezeRule(cfg.freeze_after, cfg.freeze_threshold)
        self.evaluate_now = (
            self.assist.reads_evaluations or cfg.evaluation.stop_threshold is not None or cfg.freeze_after > 0
        )
        self.start = time.perf_counter()
        self.seeds: list[SeedState] = []
        rows: list[torch.Tensor] = []
        for index, seed in enumerate(seeds):  # each seed: generator, environment, network
            state = SeedState.create(index, seed, cfg, env_id, self.env_kwargs, teacher_name, charges[index])
            generator = torch.Generator().manual_seed(int(state.rng.integers(2**63 - 1)))
            self.n_actions, obs_dim = state.n_actions, state.obs_dim
            self.sizes = (obs_dim, *cfg.hidden, self.n_actions)
            rows.append(init_row(network_sizes(self.sizes, cfg.dueling), generator))
            self.seeds.append(state)
        self.stack = QNetworkStack(self.sizes, rows, cfg, resolve_device(cfg.device))
        self.active: list[SeedState] = list(self.seeds)  # row r of the stack is active[r]
        self.assist.collect([s.rng for s in self.seeds], env_id, self.env_kwargs)
        self.buffers = ReplayBuffers(
            len(self.seeds),
            cfg.buffer_size,
            obs_dim,
            self.assist.demo_capacity,
            cfg.terminal_capacity,
            cfg.terminal_count,
        )

    def run(self) -> list[TrainingResult]:
        """Train every seed to the end of its budget; one result per seed, in seed order."""
        cfg, buffers = self.cfg, self.buffers
        self.before_training()
        if cfg.evaluation.periodic:  # episode 0: what prefill and pretraining achieved
            for row, seed in enumerate(self.active):
                self.evaluate(seed, row)
        spent = [row for row, s in enumerate(self.active) if cfg.budget_spent(0, s.env_steps)]
        for row in spent:  # the teacher's steps spent the whole budget (max_env_steps)
            if cfg.evaluation.final and not (self.active[row].result.evaluations or self.active[row].pending):
                self.evaluate(self.active[row], row)
        self._retire(spent)
        for seed in self.active:
            self._start_episode(seed)
        while self.active:
            active = self.active
            obs = np.stack([s.obs for s in active])
            greedy = self.stack.greedy(obs)
            steps = []
            for row, seed in enumerate(active):
                # act: the teacher within the guided horizon, else epsilon-greedy
                guided = seed.episode_length < seed.horizon
                if guided:
                    action = self.assist.act(seed.index, seed.obs)
                elif seed.rng.random() < seed.epsilon:
                    action = int(seed.rng.integers(self.n_actions))
                else:
                    action = int(greedy[row])
                # step
                observation, reward, term, trunc, info = seed.env.step(action)
                seed.episode_return += float(info.get("original_reward", reward))
                seed.episode_length += 1
                seed.env_steps += 1
                seed.teacher_steps += guided
                seed.own_steps += 1
                for hook in seed.hooks:
                    hook.step(info)
                if self.decay_at == "step":
                    self._decay_epsilon(seed)
                steps.append((action, float(reward), observation, term, trunc, guided))
            actions, rewards, next_obs, terminated, truncated, by_teacher = zip(*steps, strict=True)
            # store (the report's defect 2 stores the time limit as terminal)
            flags = self.defects.terminal_flag(np.array(terminated), np.array(truncated))
            if cfg.n_step == 1:
                buffers.add(
                    np.array([s.index for s in active]),
                    obs,
                    np.array(actions),
                    np.array(rewards),
                    np.stack(next_obs),
                    flags,
                    np.array(by_teacher),
                )
            else:
                ended = np.logical_or(terminated, truncated)
                windows = [(s.index, s.window) for s in active]
                store_n_steps(buffers, windows, obs, actions, rewards, next_obs, flags, ended, by_teacher)
            # update: every train_freq own steps, once the memory holds learning_starts transitions
            sizes, start, every = buffers.sizes(), cfg.start_learning_at, cfg.train_freq
            learning = [
                row
                for row, s in enumerate(active)
                if sizes[s.index] >= start and s.own_steps % every == 0 and not s.frozen
            ]
            if learning:
                self.update(learning)
            # end the episodes that ended (record, target copy, decay, solved, evaluate)
            finished = []
            for row, seed in enumerate(active):
                seed.obs = np.asarray(next_obs[row], dtype=np.float32)
                if (terminated[row] or truncated[row]) and self._end_episode(
                    seed, row, bool(terminated[row]), bool(truncated[row])
                ):
                    finished.append(row)
            self._retire(finished)
        return [s.result for s in self.seeds]

    def before_training(self) -> None:
        """Charge the teacher's prefill steps, then let the assist fill the memories and pretrain."""
        for seed in self.seeds:
            steps = self.assist.demo_steps(seed.index)
            seed.env_steps += steps
            seed.teacher_steps += steps
        self.assist.before_training(self)
        for seed in self.seeds:
            seed.take_mean_loss("prefill/pretraining")

    def sample(self, rows: list[int], demo_only: bool = False) -> Batch:
        """The minibatches of the seeds at stack ``rows``, as a batch for every active row (the
        others get zeros: their update is masked away)."""
        slots = [self.active[r].index for r in rows]
        batch = self.assist.sample(self.buffers, slots, [self.active[r].rng for r in rows], demo_only)
        return batch.placed_at(rows, len(self.active))

    def update(self, rows: list[int], demo_only: bool = False, batch: Batch | None = None) -> None:
        """One gradient step of the seeds at stack ``rows`` on their minibatches (``demo_only``: on
        demos alone; ``batch``: this one instead of :meth:`sample`'s), with the target updates
        that count gradient steps."""
        cfg, target, count = self.cfg, self.cfg.target, len(self.active)
        mask = None if len(rows) == count else np.isin(np.arange(count), rows)
        scheduled = cfg.lr_schedule != "constant"
        lrs = [cfg.lr_of(s.episodes_done, s.env_steps) for s in self.active] if scheduled else None
        batch = batch if batch is not None else self.sample(rows, demo_only)
        losses = self.stack.learn(batch, mask, lrs).detach().cpu().numpy()
        for row in rows:
            seed = self.active[row]
            seed.loss_sum += float(losses[row])
            seed.loss_count += 1
            seed.updates += 1
            if self.decay_at == "update":  # the report's defect 1
                self._decay_epsilon(seed)
            if target.update == "periodic" and seed.updates % target.interval == 0:
                self.stack.copy_target(row)
        if target.update == "soft":
            self.stack.soft_target(target.tau, mask)

    def evaluate(self, seed: SeedState, row: int) -> None:
        """Greedy evaluation of stack row ``row`` (a copy of its weights now), recorded at once when
        training reads it (``evaluate_now``), else when the seed finishes (see :meth:`record_evaluations`)."""
        when = dict(episode=seed.episodes_done, env_steps=seed.env_steps, teacher_steps=seed.teacher_steps)
        seed.pending.append(
            (self.stack.policy(row), {**when, "wall_seconds": time.perf_counter() - self.start})
        )
        seed.next_step_eval = self.cfg.evaluation.next_step_eval_after(seed.env_steps)
        if self.evaluate_now:
            self.record_evaluations(seed)

    def record_evaluations(self, seed: SeedState) -> None:
        """Run the seed's pending evaluations in one batch (:func:`evaluate_policies`: each one's numbers
        as alone) and record them in order; the best so far keeps its weights."""
        policies, evals = [policy for policy, _ in seed.pending], self.cfg.evaluation
        results = evaluate_policies(policies, self.env_id, evals.episodes, evals.seed, **self.env_kwargs)
        for (policy, when), returns in zip(seed.pending, results, strict=True):
            record = EvaluationRecord.of(returns, **when)
            seed.result.evaluations.append(record)
            self.assist.after_evaluation(seed.index, record.mean_return)
            self.freeze.judge(seed, record)
            if keeps_best(record, seed.result.best_evaluation):
                seed.result.best_evaluation, seed.result.best_policy = record, policy
            if self.callback:
                self.callback(seed.seed, record)
        seed.pending.clear()

    def _start_episode(self, seed: SeedState) -> None:
        """Reset the seed's environment (the first reset seeded from its generator)."""
        first = seed.episodes_done == 0
        obs, _ = seed.env.reset(seed=int(seed.rng.integers(2**31 - 1))) if first else seed.env.reset()
        seed.obs = np.asarray(obs, dtype=np.float32)
        seed.episode_return, seed.episode_length = 0.0, 0
        for hook in seed.hooks:
            hook.start_episode()
        seed.horizon = self.assist.start_episode(seed.index, seed.episodes_done)

    def _end_episode(self, seed: SeedState, row: int, terminated: bool, truncated: bool) -> bool:
        """Record the episode and do what follows it; returns True when this seed is finished."""
        cfg = self.cfg
        number = seed.episodes_done + 1
        try:
            mean_loss = seed.take_mean_loss(f"episode {number}")
        except TrainingDiverged as exc:
            if cfg.on_divergence == "raise":
                raise
            seed.result.failed = str(exc)
            return True
        record = EpisodeRecord(
            episode=number,
            env_steps=seed.env_steps,
            teacher_steps=seed.teacher_steps,
            episode_return=seed.episode_return,
            length=seed.episode_length,
            terminated=terminated,
            truncated=truncated and not terminated,
            epsilon=seed.epsilon,
            mean_loss=mean_loss,
            wall_seconds=time.perf_counter() - self.start,
            guided_horizon=seed.horizon if self.assist.guides else None,
            **{key: value for hook in seed.hooks for key, value in hook.episode_fields().items()},
        )
        seed.result.episodes.append(record)
        if self.callback:
            self.callback(seed.seed, record)
        if cfg.target.update == "episode":
            self.stack.copy_target(row)
        if self.decay_at == "episode":
            self._decay_epsilon(seed)
        # "solved": the mean training return of the last solved_window episodes (defect 3: fewer)
        window = [e.episode_return for e in seed.result.episodes[-cfg.solved_window :]]
        judged = self.defects.can_judge_solved(number, cfg.solved_window)
        solved = judged and sum(window) / len(window) >= cfg.solved_threshold
        if solved and seed.result.solved_at_episode is None:
            seed.result.solved_at_episode = number
        done = cfg.budget_spent(number, seed.env_steps) or (solved and cfg.stop_on_solved)
        if cfg.evaluation.due(number, seed.env_steps, seed.next_step_eval) or (done and cfg.evaluation.final):
            self.evaluate(seed, row)
            done = done or (
                self.evaluate_now and cfg.evaluation.stops(seed.result.evaluations[-1].mean_return)
            )
        if not done:
            self._start_episode(seed)
        return done

    def _decay_epsilon(self, seed: SeedState) -> None:
        seed.epsilon = max(self.cfg.epsilon_min, seed.epsilon * self.cfg.epsilon_decay)

    def _retire(self, rows: list[int]) -> None:
        """Finish the seeds at stack ``rows`` (their last policy, time, env) and drop their rows."""
        if not rows:
            return
        for row in rows:
            seed = self.active[row]
            self.record_evaluations(seed)
            seed.result.policy = self.stack.policy(row)
            seed.result.wall_seconds = time.perf_counter() - self.start
            seed.env.close()
        keep = [row for row in range(len(self.active)) if row not in rows]
        self.active = [self.active[row] for row in keep]
        if keep:
            self.stack.keep(keep)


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
        Needed for ``prefill_episodes`` and ``guided_steps``: any policy (e.g. ``load_policy("lqr")``),
        copied per seed, or one per seed (e.g. each seed's own hill-climbing result).
    teacher_name : str, optional
        Recorded in the results and in saved metadata.
    callback : callable, optional
        ``callback(seed, record)`` for every episode and evaluation record as it is made.
    charge_steps : int or sequence of int
        Environment steps spent making the teacher before this call (one number, or one per
        seed), added to each seed's ``env_steps`` and ``teacher_steps``.

    Raises
    ------
    TrainingDiverged
        A loss became NaN/inf (with ``on_divergence="raise"``).
    ValueError
        Inconsistent arguments (e.g. prefill without a teacher, repeated seeds).
    """
    cfg = config or DDQNConfig()
    with small_network_settings(cfg.num_threads):
        trainer = DDQNTrainer(cfg, seeds, env_id, env_kwargs, teacher, teacher_name, callback, charge_steps)
        return trainer.run()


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
