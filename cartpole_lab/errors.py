"""The exceptions that several layers share (a leaf module: it imports nothing of the project).

Mistakes the user can fix derive from :class:`UserError` (a ``ValueError``, so that
``except ValueError`` still catches them); the command line reports them in one line with exit
code 2, and any other exception as an internal error with exit code 1:

- :class:`ConfigError`: a bad value or name in a command line, a configuration or the arguments
  of a public function (a physical parameter, an environment option, an unknown preset,
  environment or trainer);
- :class:`InputFileError`: another file the user gave that cannot be read as expected (a
  measured log, a presets file);
- :class:`StudyFileError`: a study file that cannot be used (``cartpole_lab.study.StudySpecError``
  derives from it);
- :class:`UnknownPolicyError`, :class:`PolicyLoadError`: :func:`cartpole_lab.load_policy` and the
  saved-model loaders of :mod:`cartpole_lab.agents` (an unknown name; a missing, corrupted or
  mismatched model file);
- :class:`PolicyMismatchError`: :func:`cartpole_lab.policies.fit_policy` (a policy that cannot act
  on an environment);
- :class:`RecordsError`: records on disk that cannot be used as asked (broken runs with
  ``--no-redo``, a record of another layout).

:class:`TrainingDiverged` is not a user error but a failed computation (exit code 1): a NaN or
infinite loss (or return) in an agent's training, raised by the agents and by a study's run
context alike.
"""

from __future__ import annotations


class UserError(ValueError):
    """A mistake the user can fix; its message says what is wrong in one line."""


class ConfigError(UserError):
    """A bad value or name: a command-line flag, a parameter, an option, a preset or environment."""


class InputFileError(UserError):
    """A file the user gave that cannot be read as expected (a measured log, a presets file)."""


class StudyFileError(UserError):
    """A study file that cannot be used (unreadable, invalid TOML, a bad key or value)."""


class UnknownPolicyError(UserError):
    """Raised for a policy name that is neither registered nor an existing saved model."""


class PolicyLoadError(UserError):
    """Raised when a saved model cannot be loaded (missing, corrupted or mismatched files)."""


class PolicyMismatchError(UserError):
    """Raised when a policy cannot act on an environment (observation layout or actions differ)."""


class RecordsError(UserError):
    """Records on disk that cannot be used as asked (broken runs that may not be redone)."""


class TrainingDiverged(FloatingPointError):
    """The loss (or a return) became NaN or infinite; the message names the seed and the episode.

    A study records the run as failed with this error and goes on with the others.
    """


__all__ = [
    "ConfigError",
    "InputFileError",
    "PolicyLoadError",
    "PolicyMismatchError",
    "RecordsError",
    "StudyFileError",
    "TrainingDiverged",
    "UnknownPolicyError",
    "UserError",
]
