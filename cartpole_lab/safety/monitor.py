"""The filter that filters nothing: a safety wrapper that only measures (``filter = "none"``).

An environment declared with ``safety = { filter = "none" }`` is wrapped like a filtered one
(:class:`~cartpole_lab.safety.wrappers.SafeAction`), so its steps' ``info`` and its learner's
records count the constraint violations (track, angle, force) exactly as a filtered run's do,
but every action passes unchanged: the unfiltered side of a comparison, measured alike.
"""

from __future__ import annotations

import numpy as np

from cartpole_lab.safety.base import SafetyFilter


class PassThroughFilter(SafetyFilter):
    """A :class:`SafetyFilter` that commands every proposed force as it is (never intervenes).

    Parameters as :class:`SafetyFilter` (the limits are what violations are counted against).
    """

    name = "none"

    def choose(
        self, z: np.ndarray, proposed: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The proposals themselves, no fallback."""
        return np.array(proposed, dtype=np.float64), np.zeros(len(proposed), dtype=bool)

    def certified(self, states: np.ndarray) -> np.ndarray:
        """Every state (nothing is promised)."""
        return np.ones(len(np.atleast_2d(states)), dtype=bool)
