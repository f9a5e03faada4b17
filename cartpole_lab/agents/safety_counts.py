"""The safety fields of a training episode's record: the filter's interventions and the violations.

Behind a safety wrapper (the ``safety=`` env option, docs/safety.md) every step's ``info`` says
whether the filter changed the action (``safety_intervened``) and which constraints the true state
or the applied force broke (``safety_track_violation``, ``safety_angle_violation``,
``safety_force_violation``). :class:`SafetyCounts` adds them up per episode, for one seed's
:class:`~cartpole_lab.agents.results.EpisodeRecord` (an
:class:`~cartpole_lab.agents.hooks.EpisodeHook`); without a wrapper there is none, and the
records carry no safety field.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cartpole_lab.safety.measures import VIOLATION_KINDS
from cartpole_lab.safety.wrappers import safety_filter_name


class SafetyCounts:
    """Per-episode interventions and track/angle/force violations of one seed behind a safety wrapper.

    Parameters
    ----------
    filter_name : str
        The wrapper's filter (``"mpsf"``, ``"cbf"``, ...); ``"none"`` only measures, so its
        records count violations but no interventions.
    """

    def __init__(self, filter_name: str) -> None:
        self.filter_name = filter_name
        self.counts_interventions = filter_name != "none"
        self.interventions = 0  # steps whose action the filter changed, all training episodes
        self.episode_interventions = 0  # of them, in the current episode
        self.episode_violations = dict.fromkeys(VIOLATION_KINDS, 0)  # track/angle/force steps, this episode

    @classmethod
    def of(cls, env: Any) -> SafetyCounts | None:
        """The counts for ``env``, or ``None`` when no safety wrapper is on it."""
        name = safety_filter_name(env)
        return None if name is None else cls(name)

    def start_episode(self) -> None:
        """Zero the episode's counts."""
        self.episode_interventions = 0
        self.episode_violations = dict.fromkeys(VIOLATION_KINDS, 0)

    def step(self, info: Mapping[str, Any]) -> None:
        """Count one step's intervention and constraint violations (``info`` of the safety wrapper)."""
        if self.counts_interventions and info.get("safety_intervened"):
            self.interventions += 1
            self.episode_interventions += 1
        for kind in VIOLATION_KINDS:
            if info.get(f"safety_{kind}_violation"):
                self.episode_violations[kind] += 1

    def episode_fields(self) -> dict[str, int]:
        """``{kind}_violations`` for every kind, and ``interventions`` behind a filter that acts."""
        fields = {f"{kind}_violations": self.episode_violations[kind] for kind in VIOLATION_KINDS}
        if self.counts_interventions:
            fields["interventions"] = self.episode_interventions
        return fields
