"""The seed report's DDQN defects, fenced in one place: a preset and the few questions the loop asks.

The training loop of :mod:`cartpole_lab.agents.ddqn` is plain (Double) DQN. Where the report's
code behaves differently, the loop asks :class:`SeedReportDefects` one question and does what the
answer says; nothing else about the defects lives in the loop:

- defect 1 (``epsilon_decay_per_update``): epsilon decays on every gradient step
  (:meth:`SeedReportDefects.epsilon_decays_on` answers ``"update"``), and the prefill learns as it
  fills the memory (:meth:`SeedReportDefects.prefill_learns`, done by :func:`prefill_with_learning`);
- defect 2 (``truncation_as_terminal``): the time limit is stored as terminal
  (:meth:`SeedReportDefects.terminal_flag`);
- defect 3 (``short_window_solved``): "solved" judged on fewer than ``solved_window`` episodes
  (:meth:`SeedReportDefects.can_judge_solved`).

:func:`with_report_defects` is the preset that turns all three on (the report's code as it ran).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.errors import ConfigError

if TYPE_CHECKING:  # pragma: no cover
    from cartpole_lab.agents.ddqn import _Trainer

REPORT_DEFECT_FLAGS = ("epsilon_decay_per_update", "truncation_as_terminal", "short_window_solved")
"""The :class:`DDQNConfig` fields that reproduce the report's DDQN defects (1, 2, 3)."""


def with_report_defects(config: DDQNConfig | None = None) -> DDQNConfig:
    """The preset: ``config`` (default :class:`DDQNConfig`) with all of the report's DDQN defects on."""
    return (config or DDQNConfig()).replace(**dict.fromkeys(REPORT_DEFECT_FLAGS, True))


@dataclass(frozen=True)
class SeedReportDefects:
    """Which of the report's defects a run reproduces, and the answers the training loop needs."""

    epsilon_decay_per_update: bool = False
    truncation_as_terminal: bool = False
    short_window_solved: bool = False

    @classmethod
    def of(cls, cfg: DDQNConfig) -> SeedReportDefects:
        """The defects ``cfg`` turns on; raises ``ValueError`` for a combination the report never had."""
        if cfg.epsilon_decay_per_update and cfg.demo_buffer:
            raise ConfigError(
                "epsilon_decay_per_update: reproduces the report's prefill, which has no demo buffer "
                "(use it without demo_buffer)"
            )
        return cls(cfg.epsilon_decay_per_update, cfg.truncation_as_terminal, cfg.short_window_solved)

    def terminal_flag(self, terminated: np.ndarray | bool, truncated: np.ndarray | bool) -> np.ndarray:
        """The stored ``terminal`` (float32): true termination only; with defect 2 also the time limit."""
        flag = np.logical_or(terminated, truncated) if self.truncation_as_terminal else terminated
        return np.asarray(flag, dtype=np.float32)

    def epsilon_decays_on(self, schedule: Literal["episode", "step"]) -> Literal["episode", "step", "update"]:
        """When epsilon decays: the configured ``schedule``, or on every gradient step (defect 1)."""
        return "update" if self.epsilon_decay_per_update else schedule

    @property
    def prefill_learns(self) -> bool:
        """Defect 1: the prefill adds one transition at a time and learns after each."""
        return self.epsilon_decay_per_update

    def can_judge_solved(self, episodes: int, window: int) -> bool:
        """Whether "solved" may be judged after ``episodes`` episodes (defect 3: always)."""
        return self.short_window_solved or episodes >= window


def prefill_with_learning(trainer: _Trainer) -> None:
    """Defect 1 as the report has it: the prefill adds one teacher transition at a time to each
    seed's memory and takes a gradient step after each once the memory holds a batch (epsilon
    decaying per gradient step, so it reaches its floor before the agent's first own step)."""
    cfg, defects = trainer.cfg, trainer.defects
    data = [trainer.teacher_data[s.index] for s in trainer.active]
    longest = max(d.steps for d in data if d is not None)
    for t in range(longest):
        rows = []
        for row, (s, d) in enumerate(zip(trainer.active, data, strict=True)):
            if d is None or t >= d.steps:
                continue
            step = slice(t, t + 1)
            trainer.buffers.extend(
                s.index,
                d.obs[step],
                d.actions[step],
                d.rewards[step],
                d.next_obs[step],
                defects.terminal_flag(d.terminated[step], d.truncated[step]),
                demo=True,
            )
            if trainer.buffers.sizes()[s.index] >= cfg.start_learning_at:
                rows.append(row)
        if rows:
            trainer.update(rows)
