"""The loop's rate against the rate a saved model was trained at (its environment's ``dt``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from cartpole_lab.errors import ConfigError
from cartpole_lab.export.describe import training_dt


class RateMismatchError(ConfigError):
    """A saved model would run at a rate other than its training rate."""


def check_training_rate(policy: str | Path, rate_hz: float, allow: bool = False) -> float | None:
    """Refuse (:class:`RateMismatchError`) a saved model at ``policy`` whose training ``dt`` is not
    ``1 / rate_hz`` (relative tolerance 1e-6), unless ``allow``; returns that ``dt`` (``None`` when
    ``policy`` is not a saved model's directory)."""
    meta_path = Path(policy) / "metadata.json"
    if not meta_path.is_file():
        return None
    dt = training_dt(json.loads(meta_path.read_text()))
    if not allow and not math.isclose(dt * rate_hz, 1.0, rel_tol=1e-6):
        raise RateMismatchError(
            f"{policy}: trained at dt = {dt:g} s ({1.0 / dt:g} Hz), the loop runs at {rate_hz:g} Hz "
            f"(set --rate {1.0 / dt:g}, or --allow-rate-mismatch)"
        )
    return dt
