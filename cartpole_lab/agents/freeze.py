"""The freeze, a stability remedy of DDQN: after enough good greedy evaluations a seed stops learning.

After ``freeze_after`` consecutive greedy evaluations whose mean return reaches
``freeze_threshold`` (see :class:`~cartpole_lab.agents.config.DDQNConfig`), a seed takes no more
gradient steps; it goes on acting and evaluating to the end of its budget, so its records stay
comparable with the others'. ``freeze_after = 0`` (the default) never freezes.
"""

from __future__ import annotations

from dataclasses import dataclass

from cartpole_lab.agents.results import EvaluationRecord
from cartpole_lab.agents.seeds import SeedState


@dataclass(frozen=True)
class FreezeRule:
    """When a seed freezes: ``after`` consecutive evaluations at ``threshold`` (``after = 0``: never)."""

    after: int = 0
    threshold: float = 0.0

    def judge(self, seed: SeedState, record: EvaluationRecord) -> None:
        """Count ``record`` towards ``seed``'s run of good evaluations; freeze the seed at ``after``
        (its result then says at which episode and environment step)."""
        if not self.after or seed.frozen:
            return
        seed.good_evaluations = seed.good_evaluations + 1 if record.mean_return >= self.threshold else 0
        if seed.good_evaluations >= self.after:
            seed.frozen = True
            seed.result.frozen_at_episode, seed.result.frozen_at_env_steps = record.episode, record.env_steps
