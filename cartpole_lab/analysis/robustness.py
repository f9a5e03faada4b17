"""Robustness of controllers: success rates when the plant is not the model, under noise and pushes.

Each test is a batched rollout (:func:`cartpole_lab.analysis.rollout.simulate`) of a controller
designed on the nominal parameters against a plant that differs from them: pole length and
masses scaled by factors (one at a time, or all at once at random), Gaussian sensor noise, or a
push (an extra force over a few steps, unseen by the controller). Success is judged by
:class:`~cartpole_lab.analysis.roa.SuccessCriteria` (balance) or :class:`SwingUpCriteria`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_lab.analysis.roa import CARTPOLE_FALL_ANGLE, SuccessCriteria
from cartpole_lab.analysis.rollout import RolloutSummary, simulate
from cartpole_lab.errors import ConfigError
from cartpole_lab.model.params import CartPoleParams

MISMATCH_FIELDS: tuple[str, ...] = ("pole_half_length", "pole_mass", "cart_mass")
"""Parameters scaled by the mismatch tests."""

DEFAULT_FACTORS: tuple[float, ...] = (0.5, 0.625, 0.75, 0.875, 1.0, 1.125, 1.25, 1.375, 1.5)
"""Scale factors of the one-at-a-time mismatch sweep (up to +-50 %)."""

BALANCE_CRITERIA = SuccessCriteria(
    steps=500, track_limit=2.4, fall_angle=CARTPOLE_FALL_ANGLE, settle_angle=CARTPOLE_FALL_ANGLE
)
"""Balance success as in CartPole-v1 and ``Balance-v0``: 500 steps without termination (no final
settling required, so that sensor noise does not count against a controller that keeps balancing)."""

NOISE_UNIT: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01)
"""Sensor noise standard deviations at level 1: m, m/s, rad, rad/s."""


@dataclass(frozen=True)
class SwingUpCriteria:
    """Swing-up success: the cart stays on the track and the pole ends upright, held.

    Attributes
    ----------
    steps : int
        Episode length (the swing-up envs truncate at 1000 steps, 20 s).
    track_limit : float
        Bound on ``|x|`` over the whole episode, m (the swing-up envs' 5 m).
    upright_angle : float
        ``|theta|`` bound, rad, for "upright".
    hold_steps : int
        The pole must be upright over at least the last ``hold_steps`` steps.
    """

    steps: int = 1000
    track_limit: float = 5.0
    upright_angle: float = 0.2
    hold_steps: int = 100

    def __post_init__(self) -> None:
        for name in ("steps", "hold_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}: expected a positive integer, got {value!r}")
        if self.hold_steps > self.steps:
            raise ConfigError(f"hold_steps: expected at most steps ({self.steps}), got {self.hold_steps}")
        for name in ("track_limit", "upright_angle"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: expected a positive number, got {value!r}")

    def judge(self, summary: RolloutSummary) -> np.ndarray:
        """Boolean success per episode (the rollout must use ``upright_angle=self.upright_angle``)."""
        held = summary.last_unsettled < self.steps - self.hold_steps
        return (summary.max_abs_x <= self.track_limit) & held

    def swing_up_steps(self, summary: RolloutSummary) -> np.ndarray:
        """Steps until the pole is upright for good (``last_unsettled + 1``)."""
        return summary.last_unsettled + 1


Criteria = SuccessCriteria | SwingUpCriteria


def run_episodes(
    policy: Any, starts: np.ndarray, criteria: Criteria, **simulate_options: Any
) -> tuple[np.ndarray, RolloutSummary]:
    """Roll ``policy`` out from ``starts`` for ``criteria.steps``; ``(success[N], summary)``."""
    upright = getattr(criteria, "upright_angle", 0.2)
    summary = simulate(policy, starts, criteria.steps, upright_angle=upright, **simulate_options)
    return criteria.judge(summary), summary


def mismatch_sweep(
    policy: Any,
    starts: np.ndarray,
    criteria: Criteria,
    *,
    nominal: CartPoleParams | None = None,
    fields: Sequence[str] = MISMATCH_FIELDS,
    factors: Sequence[float] = DEFAULT_FACTORS,
    **simulate_options: Any,
) -> dict[str, np.ndarray]:
    """Success rate for each field scaled by each factor, the others nominal.

    Returns ``{field: rates[len(factors)]}``.
    """
    p = nominal or CartPoleParams()
    rates: dict[str, np.ndarray] = {}
    for name in fields:
        if name not in MISMATCH_FIELDS:
            raise ConfigError(f"fields: expected names among {', '.join(MISMATCH_FIELDS)}, got {name!r}")
        row = np.empty(len(factors))
        for i, factor in enumerate(factors):
            plant = p.replace(**{name: getattr(p, name) * float(factor)})
            ok, _ = run_episodes(policy, starts, criteria, plant=plant, **simulate_options)
            row[i] = ok.mean()
        rates[name] = row
    return rates


def random_mismatch(
    policy: Any,
    starts: np.ndarray,
    criteria: Criteria,
    rng: np.random.Generator,
    *,
    spread: float = 0.5,
    nominal: CartPoleParams | None = None,
    **simulate_options: Any,
) -> float:
    """Success rate when every mismatch field is scaled by its own factor in ``[1 - spread, 1 + spread]``.

    One plant is drawn per start (episode ``i`` runs ``starts[i]`` on plant ``i``).
    """
    if not (0 <= spread < 1):
        raise ConfigError(f"spread: expected a number in [0, 1), got {spread!r}")
    p = nominal or CartPoleParams()
    ok = np.empty(len(starts), dtype=bool)
    for i in range(len(starts)):
        scale = rng.uniform(1 - spread, 1 + spread, size=len(MISMATCH_FIELDS))
        plant = p.replace(**{f: getattr(p, f) * s for f, s in zip(MISMATCH_FIELDS, scale, strict=True)})
        ok[i] = run_episodes(policy, starts[i : i + 1], criteria, plant=plant, **simulate_options)[0][0]
    return float(ok.mean())


def noise_sweep(
    policy: Any,
    starts: np.ndarray,
    criteria: Criteria,
    levels: Sequence[float],
    rng: np.random.Generator,
    *,
    unit: Sequence[float] = NOISE_UNIT,
    **simulate_options: Any,
) -> np.ndarray:
    """Success rate at each sensor-noise level (standard deviations ``level * unit``)."""
    u = np.asarray(unit, dtype=np.float64)
    rates = np.empty(len(levels))
    for i, level in enumerate(levels):
        ok, _ = run_episodes(policy, starts, criteria, obs_noise_std=level * u, rng=rng, **simulate_options)
        rates[i] = ok.mean()
    return rates


def push_sweep(
    policy: Any,
    starts: np.ndarray,
    criteria: Criteria,
    impulses: Sequence[float],
    *,
    at_step: int = 100,
    duration_steps: int = 1,
    plant: CartPoleParams | None = None,
    **simulate_options: Any,
) -> np.ndarray:
    """Success rate after a push on the cart of each impulse (N s), half the episodes each way.

    The push is a constant extra force ``impulse / (duration_steps dt)`` over ``duration_steps``
    steps from ``at_step`` (by default one step, as a cart push of the environments); even-numbered
    episodes are pushed towards ``+x``, odd ones towards ``-x``.
    """
    p = plant or CartPoleParams()
    if not (0 <= at_step and at_step + duration_steps <= criteria.steps and duration_steps >= 1):
        raise ConfigError(f"at_step, duration_steps: the push must fit inside the {criteria.steps} steps")
    sign = np.where(np.arange(len(starts)) % 2 == 0, 1.0, -1.0)
    rates = np.empty(len(impulses))
    for i, impulse in enumerate(impulses):
        push = np.zeros((criteria.steps, len(starts)))
        push[at_step : at_step + duration_steps] = sign * float(impulse) / (duration_steps * p.dt)
        ok, _ = run_episodes(policy, starts, criteria, plant=p, disturbance=push, **simulate_options)
        rates[i] = ok.mean()
    return rates


def balance_starts(n: int, rng: np.random.Generator, spread: float = 0.05) -> np.ndarray:
    """CartPole-v1's reset distribution: every component uniform in ``[-spread, spread]``."""
    return rng.uniform(-spread, spread, size=(int(n), 4))


def hanging_starts(n: int, rng: np.random.Generator, spread: float = 0.05) -> np.ndarray:
    """The swing-up envs' reset distribution: hanging ``[0, 0, pi, 0]`` plus uniform ``+-spread``."""
    s = rng.uniform(-spread, spread, size=(int(n), 4))
    s[:, 2] += np.pi
    return s
