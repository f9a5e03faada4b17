"""Seeded excitation forces added to the policy's force, so that logs excite the dynamics.

``prbs:AMPLITUDE[:HOLD]``: a pseudo-random binary sequence, ``+-AMPLITUDE`` N, each level held
for ``HOLD`` steps (default 1), the signs drawn from a seeded generator.
``chirp:AMPLITUDE[:F0:F1]``: ``AMPLITUDE sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))``, a linear
sweep from ``F0`` (default 0.1 Hz) to ``F1`` (default a quarter of the loop's rate, at most 10 Hz)
over the run's duration ``T``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from cartpole_lab.errors import ConfigError


class Excitation(Protocol):
    """A force, N, for loop step ``step`` at scheduled time ``t`` (s); called once per step, in order."""

    def __call__(self, step: int, t: float) -> float:
        """The excitation force of this step."""
        ...


class PRBS:
    """Random ``+-amplitude`` levels held ``hold`` steps each, from ``numpy.random.default_rng(seed)``."""

    def __init__(self, amplitude: float, seed: int = 0, hold: int = 1) -> None:
        if not (math.isfinite(amplitude) and amplitude >= 0):
            raise ConfigError(f"prbs amplitude: expected a non-negative number of newtons, got {amplitude!r}")
        if hold < 1:
            raise ConfigError(f"prbs hold: expected a positive number of steps, got {hold!r}")
        self.amplitude = float(amplitude)
        self.hold = int(hold)
        self.rng = np.random.default_rng(seed)
        self._level = 0.0

    def __call__(self, step: int, t: float) -> float:
        """The level of this step (a new random sign every ``hold`` steps)."""
        if step % self.hold == 0:
            self._level = self.amplitude if self.rng.random() < 0.5 else -self.amplitude
        return self._level


class Chirp:
    """A linear sine sweep from ``f0`` to ``f1`` Hz over ``duration`` seconds."""

    def __init__(self, amplitude: float, f0: float, f1: float, duration: float) -> None:
        if not (math.isfinite(amplitude) and amplitude >= 0):
            raise ConfigError(
                f"chirp amplitude: expected a non-negative number of newtons, got {amplitude!r}"
            )
        if not (0 < f0 and 0 < f1 and duration > 0):
            raise ConfigError(
                f"chirp: expected positive frequencies and duration, got {f0!r}, {f1!r}, {duration!r}"
            )
        self.amplitude, self.f0, self.f1, self.duration = (
            float(amplitude),
            float(f0),
            float(f1),
            float(duration),
        )

    def __call__(self, step: int, t: float) -> float:
        """``A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T)))``."""
        phase = self.f0 * t + (self.f1 - self.f0) * t * t / (2.0 * self.duration)
        return self.amplitude * math.sin(2.0 * math.pi * phase)


MAX_AMPLITUDE = 100.0
"""Largest excitation amplitude, N (ten times the default force limit)."""


def parse_excitation(text: str, rate_hz: float, seconds: float, seed: int = 0) -> Excitation:
    """An excitation from ``prbs:A[:HOLD]`` or ``chirp:A[:F0:F1]`` (``ValueError`` names a bad one)."""
    kind, _, rest = text.partition(":")
    fields = rest.split(":") if rest else []
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise ConfigError(f"--excite {text!r}: expected numbers after the kind") from None
    if values and not (math.isfinite(values[0]) and 0 < values[0] <= MAX_AMPLITUDE):
        raise ConfigError(
            f"--excite {text!r}: the amplitude must be a positive force up to {MAX_AMPLITUDE:g} N"
        )
    if any(not math.isfinite(v) for v in values[1:]):
        raise ConfigError(f"--excite {text!r}: expected finite numbers")
    if kind == "prbs" and len(values) in (1, 2):
        hold = values[1] if len(values) == 2 else 1
        if hold != int(hold):
            raise ConfigError(f"--excite {text!r}: HOLD must be a whole number of steps")
        return PRBS(values[0], seed=seed, hold=int(hold))
    if kind == "chirp" and len(values) in (1, 3):
        f0, f1 = (values[1], values[2]) if len(values) == 3 else (0.1, min(10.0, rate_hz / 4.0))
        return Chirp(values[0], f0, f1, seconds)
    raise ConfigError(f"--excite {text!r}: expected prbs:AMPLITUDE[:HOLD] or chirp:AMPLITUDE[:F0:F1]")
