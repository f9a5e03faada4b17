"""The exceptions that several layers share (a leaf module: it imports nothing of the project).

- :class:`UnknownPolicyError`, :class:`PolicyLoadError`: :func:`cartpole_lab.load_policy` and the
  saved-model loaders of :mod:`cartpole_lab.agents`;
- :class:`PolicyMismatchError`: :func:`cartpole_lab.policies.fit_policy` (a policy that cannot act
  on an environment);
- :class:`TrainingDiverged`: a NaN or infinite loss (or return) in an agent's training, raised by
  the agents and by a study's run context alike (``cartpole_lab.study.NonFiniteLossError`` is
  the same class).
"""

from __future__ import annotations


class UnknownPolicyError(ValueError):
    """Raised for a policy name that is neither registered nor an existing saved model."""


class PolicyLoadError(ValueError):
    """Raised when a saved model cannot be loaded (missing, corrupted or mismatched files)."""


class PolicyMismatchError(ValueError):
    """Raised when a policy cannot act on an environment (observation layout or actions differ)."""


class TrainingDiverged(FloatingPointError):
    """The loss (or a return) became NaN or infinite; the message names the seed and the episode.

    A study records the run as failed with this error and goes on with the others.
    """


__all__ = ["PolicyLoadError", "PolicyMismatchError", "TrainingDiverged", "UnknownPolicyError"]
