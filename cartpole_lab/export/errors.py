"""The export's one error: a policy that has no explicit law an exporter can write."""

from __future__ import annotations

from cartpole_lab.errors import ConfigError


class ExportError(ConfigError):
    """The policy has no explicit law that this exporter can write (the message says why)."""
