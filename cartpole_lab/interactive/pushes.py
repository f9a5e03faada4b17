"""Push schedules of a comparison: ``"2.0:+20,4.0:-20"`` = at 2 s push with +20 N, at 4 s with -20 N.

A push of force ``F`` newtons acts on every cart during one time step ``dt``: it is the cart
impulse ``F * dt`` (N s) of the environment's push mechanism
(:meth:`cartpole_lab.envs.CartPoleLabEnv.push`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from cartpole_lab.errors import ConfigError

MAX_PUSH_TIME = 1e6
"""Latest push time, s (a push at 1e308 s would overflow the step index)."""

MAX_PUSH_FORCE = 1e6
"""Largest push force, N (larger ones overflow the simulation within a step)."""


@dataclass(frozen=True)
class Push:
    """A push of every cart at ``time`` seconds (of the shared clock) with ``force`` newtons.

    Positive forces push towards ``+x`` (to the right).
    """

    time: float
    force: float

    def __post_init__(self) -> None:
        for name in ("time", "force"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"push {name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not 0 <= self.time <= MAX_PUSH_TIME:
            raise ConfigError(f"push time: expected 0 to {MAX_PUSH_TIME:g} seconds, got {self.time!r}")
        if abs(self.force) > MAX_PUSH_FORCE:
            raise ConfigError(
                f"push force: expected at most {MAX_PUSH_FORCE:g} N in size, got {self.force!r}"
            )

    def step(self, dt: float) -> int:
        """Index of the shared step during which the push acts (the step that starts at ``time``)."""
        return round(self.time / dt)


def parse_pushes(text: str) -> tuple[Push, ...]:
    """Parse ``"T:F,T:F,..."`` (seconds : newtons) into pushes sorted by time.

    An empty string gives no push. A malformed item raises ``ValueError`` naming it.
    """
    pushes = []
    for raw in text.split(","):
        item = raw.strip()
        if not item and not text.strip():
            continue
        time_text, sep, force_text = item.partition(":")
        if not sep or ":" in force_text:
            raise ConfigError(f"--push item {item!r}: expected TIME:FORCE (seconds:newtons), e.g. 2.0:+20")
        try:
            time, force = float(time_text), float(force_text)
        except ValueError:
            raise ConfigError(f"--push item {item!r}: TIME and FORCE must be numbers") from None
        try:
            pushes.append(Push(time, force))
        except ValueError as exc:
            raise ConfigError(f"--push item {item!r}: {exc}") from None
    return tuple(sorted(pushes, key=lambda p: p.time))


def coerce_pushes(value: str | Iterable[Any] | None) -> tuple[Push, ...]:
    """Pushes from a ``"T:F,..."`` string, :class:`Push` objects or ``(time, force)`` pairs, or None."""
    if value is None:
        return ()
    if isinstance(value, str):
        return parse_pushes(value)
    pushes = []
    items: Iterable[Any] = value  # not a string: that was parsed above
    for item in items:
        if isinstance(item, Push):
            pushes.append(item)
            continue
        try:
            time, force = item
        except (TypeError, ValueError):
            raise ConfigError(f"pushes: expected (time, force) pairs or Push, got {item!r}") from None
        pushes.append(Push(time, force))
    return tuple(sorted(pushes, key=lambda p: p.time))
