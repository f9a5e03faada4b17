"""The teacher's part in a DDQN run, behind one object the training loop asks at fixed points.

:mod:`cartpole_lab.agents.ddqn` is plain (Double) DQN. Everything a teacher adds — the prefill of
the replay memory with its episodes, pretraining on them (DQfD), a separate demo memory and the
demo share of each minibatch, the guided start (Jump-Start RL) and its curriculum, and the seed
report's learning prefill (defect 1) — lives in :class:`TeacherAssist`. The loop asks it:

- :meth:`TeacherAssist.collect` once the seeds exist: the teacher's episodes (one reset seed
  drawn from each seed's generator), and :meth:`TeacherAssist.demo_steps` what they cost;
- :meth:`TeacherAssist.before_training`: fill the memories, learn during the prefill (defect 1)
  and pretrain, through the trainer's own gradient step (:class:`Learner`);
- :meth:`TeacherAssist.sample` for every minibatch;
- :meth:`TeacherAssist.start_episode` at each episode start (the guided horizon) and
  :meth:`TeacherAssist.act` while the teacher has the controls;
- :meth:`TeacherAssist.after_evaluation` after each greedy evaluation (the curriculum).

Without a teacher (no ``prefill_episodes``, no ``guided_steps``) every answer is the plain one.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.agents.defects import SeedReportDefects
from cartpole_lab.agents.networks import QNetworkStack
from cartpole_lab.agents.nstep import n_step_transitions
from cartpole_lab.agents.prefill import TeacherEpisodes, collect_teacher_episodes, with_mirror
from cartpole_lab.agents.replay import Batch, ReplayBuffers
from cartpole_lab.controllers.base import Policy
from cartpole_lab.errors import ConfigError


class Learner(Protocol):
    """What the assist uses of the trainer: its memories, its networks and its gradient step."""

    buffers: ReplayBuffers
    stack: QNetworkStack

    def update(self, rows: list[int], demo_only: bool = False) -> None:
        """One gradient step of the seeds at stack ``rows`` (``demo_only``: on the demos alone)."""
        ...


class TeacherAssist:
    """The teacher features of one training call, for every seed of it.

    Parameters
    ----------
    cfg : DDQNConfig
        ``prefill_episodes``, ``demo_buffer``, ``demo_fraction``, ``demo_mirror``, ``pretrain_steps``,
        ``pretrain_target_interval``, ``guided_*``.
    defects : SeedReportDefects
        The report's defects the run reproduces (defect 1 makes the prefill learn; defect 2 how
        the teacher's time limits are stored).
    teacher : Policy, sequence of Policy, or None
        One policy for every seed (copied per seed) or one per seed.
    n_seeds : int
        Seeds of the call.

    Raises
    ------
    ValueError
        A teacher count that is not one per seed, ``prefill_episodes`` / ``guided_steps``
        without a teacher, or a teacher option without the one it needs (``demo_buffer`` and
        ``pretrain_steps`` need ``prefill_episodes``, ``pretrain_target_interval`` needs
        ``pretrain_steps``).
    """

    def __init__(
        self,
        cfg: DDQNConfig,
        defects: SeedReportDefects,
        teacher: Policy | Sequence[Policy] | None,
        n_seeds: int,
    ) -> None:
        if teacher is None or not isinstance(teacher, Sequence):
            teachers: list[Policy | None] = [teacher] * n_seeds
        elif len(teacher) != n_seeds:
            raise ConfigError(f"teacher: expected one teacher per seed ({n_seeds}), got {len(teacher)}")
        else:
            teachers = list(teacher)
        if cfg.uses_teacher and any(t is None for t in teachers):
            raise ConfigError("teacher: prefill_episodes or guided_steps need a teacher policy")
        # What the teacher options need of each other: checked here, when training starts, not in
        # the config, whose partial forms (a tuning space's base and one parameter) may lack them.
        if cfg.demo_buffer and cfg.prefill_episodes == 0:
            raise ConfigError("demo_buffer: needs prefill_episodes > 0 (the demos come from the prefill)")
        if cfg.pretrain_steps and cfg.prefill_episodes == 0:
            raise ConfigError("pretrain_steps: needs prefill_episodes > 0 (pretraining uses the demos)")
        if cfg.pretrain_target_interval is not None and cfg.pretrain_steps == 0:
            raise ConfigError("pretrain_target_interval: needs pretrain_steps > 0")
        if cfg.demo_mirror and cfg.prefill_episodes == 0:
            raise ConfigError("demo_mirror: needs prefill_episodes > 0 (it mirrors the demos)")
        self.cfg = cfg
        self.defects = defects
        self.teachers = [copy.deepcopy(t) for t in teachers]  # a stateful teacher is not shared
        self.demos: list[TeacherEpisodes | None] = [None] * n_seeds  # what the teacher ran (charged)
        self.stored: list[TeacherEpisodes | None] = [None] * n_seeds  # what goes into the memories
        self.horizons = [float(cfg.guidance.steps)] * n_seeds  # the performance curriculum's horizon

    # ----- before training -----
    def collect(self, rngs: Sequence[np.random.Generator], env_id: str, env_kwargs: dict[str, Any]) -> None:
        """Run each seed's teacher for ``prefill_episodes`` episodes (their reset seed drawn from
        the seed's generator, in seed order); nothing without a prefill."""
        if not self.cfg.prefill_episodes:
            return
        n_actions = 0
        if self.cfg.demo_mirror:
            env = gym.make(env_id, disable_env_checker=True, **env_kwargs)
            space = env.action_space
            env.close()
            if not isinstance(space, gym.spaces.Discrete):
                raise ConfigError(f"demo_mirror: needs a discrete action space, {env_id} has {space}")
            n_actions = int(space.n)
        for index, rng in enumerate(rngs):
            teacher = self.teachers[index]
            assert teacher is not None  # checked in __init__
            reset_seed = int(rng.integers(2**31 - 1))
            self.demos[index] = data = collect_teacher_episodes(
                teacher, env_id, self.cfg.prefill_episodes, reset_seed, env_kwargs
            )
            self.stored[index] = with_mirror(data, n_actions) if self.cfg.demo_mirror else data

    @property
    def demo_capacity(self) -> int:
        """Capacity of each seed's demo memory: the longest prefill, with ``demo_buffer`` (else 0)."""
        if not self.cfg.demo_buffer:
            return 0
        return max((data.steps for data in self.stored if data is not None), default=0)

    def demo_steps(self, index: int) -> int:
        """Environment steps of seed ``index``'s prefill episodes (charged to the seed)."""
        data = self.demos[index]
        return 0 if data is None else data.steps

    def before_training(self, learner: Learner) -> None:
        """Put the teacher's episodes into the memories, then pretrain ``pretrain_steps`` updates.

        With defect 1 the prefill learns as it fills (:meth:`_prefill_with_learning`); with
        ``demo_buffer`` the episodes go to the demo memories, else to the ordinary ones; with
        ``n_step > 1`` as n-step transitions (:func:`~cartpole_lab.agents.nstep.n_step_transitions`).
        """
        cfg = self.cfg
        if self.defects.prefill_learns and cfg.prefill_episodes:
            self._prefill_with_learning(learner)
        else:
            for index, data in enumerate(self.stored):
                if data is None:
                    continue
                terminal = self.defects.terminal_flag(data.terminated, data.truncated)
                if cfg.n_step == 1:
                    learner.buffers.extend(
                        index,
                        data.obs,
                        data.actions,
                        data.rewards,
                        data.next_obs,
                        terminal,
                        demo=True,
                        to_demo_buffer=cfg.demo_buffer,
                    )
                    continue
                # n-step returns: the teacher's episodes through the same window as the learner's steps
                ended = np.logical_or(data.terminated, data.truncated)
                o, a, r, o2, term, _, counts = n_step_transitions(
                    data.obs,
                    data.actions,
                    data.rewards,
                    data.next_obs,
                    terminal,
                    ended,
                    cfg.n_step,
                    cfg.gamma,
                )
                learner.buffers.extend(
                    index, o, a, r, o2, term, demo=True, to_demo_buffer=cfg.demo_buffer, steps=counts
                )
        every = cfg.pretrain_target_interval
        rows = list(range(learner.stack.n_rows))
        for number in range(1, cfg.pretrain_steps + 1):
            learner.update(rows, demo_only=True)
            if every is not None and number % every == 0:
                learner.stack.copy_target()

    def _prefill_with_learning(self, learner: Learner) -> None:
        """Defect 1 as the report has it: the prefill adds one teacher transition at a time to each
        seed's memory and takes a gradient step after each once the memory holds a batch (epsilon
        decaying per gradient step, so it reaches its floor before the agent's first own step)."""
        longest = max(data.steps for data in self.stored if data is not None)
        for t in range(longest):
            rows = []
            for index, data in enumerate(self.stored):
                if data is None or t >= data.steps:
                    continue
                step = slice(t, t + 1)
                learner.buffers.extend(
                    index,
                    data.obs[step],
                    data.actions[step],
                    data.rewards[step],
                    data.next_obs[step],
                    self.defects.terminal_flag(data.terminated[step], data.truncated[step]),
                    demo=True,
                )
                if learner.buffers.sizes()[index] >= self.cfg.start_learning_at:
                    rows.append(index)
            if rows:
                learner.update(rows)

    # ----- during training -----
    def sample(
        self,
        buffers: ReplayBuffers,
        slots: Sequence[int],
        rngs: Sequence[np.random.Generator],
        demo_only: bool = False,
    ) -> Batch:
        """The minibatch of each seed in ``slots``: ``demo_fraction`` of it from the demo memory
        with ``demo_buffer``, all of it from the demos when pretraining (``demo_only``)."""
        cfg = self.cfg
        if demo_only:
            return buffers.sample_demos(slots, rngs, cfg.batch_size)
        demo_count = round(cfg.demo_fraction * cfg.batch_size) if cfg.demo_buffer else 0
        return buffers.sample(slots, rngs, cfg.batch_size, demo_count)

    @property
    def guides(self) -> bool:
        """Whether the teacher guides the start of training episodes (``guided_steps > 0``)."""
        return self.cfg.guidance.steps > 0

    @property
    def reads_evaluations(self) -> bool:
        """Whether training reads the greedy evaluations (the ``"performance"`` curriculum)."""
        return self.guides and self.cfg.guidance.schedule == "performance"

    def start_episode(self, index: int, episodes_done: int) -> int:
        """The guided horizon of seed ``index``'s next episode: the teacher acts for its first steps.

        ``"linear"``: ``guided_steps`` shrinking to 0 over ``guided_episodes``; ``"performance"``:
        the curriculum's current stage (:meth:`after_evaluation`). Resets a stateful teacher.
        """
        guidance = self.cfg.guidance
        if not self.guides:
            return 0
        if guidance.schedule == "performance":
            horizon = round(self.horizons[index])
        else:
            horizon = round(guidance.steps * max(0.0, 1.0 - episodes_done / guidance.episodes))
        reset = getattr(self.teachers[index], "reset", None)  # a stateful teacher starts afresh
        if horizon and reset is not None:
            reset(1)
        return horizon

    def act(self, index: int, obs: np.ndarray) -> int:
        """The teacher's action for seed ``index`` (within the guided horizon)."""
        teacher = self.teachers[index]
        assert teacher is not None  # a horizon > 0 needs guided_steps, which needs a teacher
        return int(teacher.act(obs))

    def after_evaluation(self, index: int, mean_return: float) -> None:
        """The ``"performance"`` curriculum: a greedy mean return of ``guided_threshold`` or more
        moves seed ``index`` one stage on (the horizon shrinks by ``guided_steps / guided_stages``)."""
        guidance = self.cfg.guidance
        if guidance.schedule == "performance" and mean_return >= guidance.threshold:
            self.horizons[index] = max(0.0, self.horizons[index] - guidance.steps / guidance.stages)
