"""The objectives of ``cartpole-lab tune``, by name: what one seed's greedy curve scores.

A trial's value is the space's ``[objective] statistic`` (IQM, median or mean) over its seeds of
one per-seed score, each in ``[0, 1]`` (1: the maximum return), computed from the seed's greedy
evaluations (:class:`~cartpole_lab.report.measures.GreedyCurve`: environment steps, the teacher's
charged, and mean returns). The curve is read as the report reads it: a step function, the return
of the latest evaluation holding until the next one (0 before the first), the last one holding to
the end of the budget ``B``.

- ``auc`` (reaching early and staying, weighted evenly over the budget): the area under the curve
  over ``[0, B]`` divided by ``B * max_return``, the report's
  :func:`~cartpole_lab.report.measures.normalised_auc`;
- ``last-half`` (keeping): the same area over ``[B/2, B]`` divided by ``B/2 * max_return``, the
  step-weighted mean greedy return over the last half of the budget;
- ``last`` (keeping, the checkpoint a run ends with): the mean return of the seed's last
  evaluation (the last checkpoint, evaluated when its training ended) divided by ``max_return``;
- ``reach-keep`` (reaching and keeping): ``(auc + last-half) / 2``; equivalently the first half
  of the budget weighs 1/4 and the second half 3/4 (``auc`` is the mean of the two halves' areas);
- ``speed-keep`` (reaching the threshold fast, on condition of keeping it): ``(1 - t / B) * k``,
  ``t`` the env steps of the first evaluation at the threshold (:data:`THRESHOLD_SHARE` of the
  maximum return: CartPole-v1's 475 of 500; never: the score is 0) and ``k`` the share of the later
  evaluations still at it (the report's stability); the two measures the study targets judge.

The keeping objectives (``last-half``, ``last``, ``reach-keep``, ``speed-keep``) are judged over at least
:data:`KEEPING_MIN_SEEDS` seeds: whether a setting keeps what it learned varies from seed to seed
more than how fast it learns, and three seeds cannot tell a collapse from bad luck.
Intermediate values for the pruner (every ``report_every`` steps) are the same score as if the
budget ended at that checkpoint, over the evaluations made by then (for ``auc``: the area so far).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cartpole_lab.errors import ConfigError
from cartpole_lab.report.measures import GreedyCurve, first_solve, normalised_auc, stability

KEEPING_MIN_SEEDS = 5
"""Fewest tuning seeds of a keeping objective (``last-half``, ``last``, ``reach-keep``)."""

THRESHOLD_SHARE = 0.95
"""``speed-keep``'s threshold as a share of the maximum return (CartPole-v1: 475 of 500, its
``reward_threshold``; the score knows the maximum return, not the task)."""

DEFAULT_OBJECTIVE = "auc"
"""The objective of a space that names none (the one every committed tuning run used)."""


def window_mean(curve: GreedyCurve, start: float, end: float, max_return: float) -> float:
    """Area under the greedy step curve over ``[start, end]`` env steps / ``((end - start) * max_return)``.

    The latest evaluation's return holds until the next one (0 before the first); the last one
    holds until ``end``. Over ``[0, budget]`` it is :func:`~cartpole_lab.report.measures.normalised_auc`.
    NaN without evaluations, an empty window or a task without a maximum return.
    """
    if not curve.size or not (math.isfinite(start) and math.isfinite(end) and end > start):
        return math.nan
    if not math.isfinite(max_return):
        return math.nan
    left = curve.steps.astype(float)
    right = np.r_[left[1:], max(end, float(left[-1]))]
    widths = np.clip(right, start, end) - np.clip(left, start, end)
    area = float(np.sum(curve.mean_return * np.maximum(widths, 0.0)))
    return area / ((end - start) * max_return)


def auc_score(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """``auc``: the normalised area under the greedy curve over ``[0, budget]``."""
    return float(normalised_auc(curve, budget, max_return))


def last_half_score(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """``last-half``: the normalised area over ``[budget / 2, budget]`` (the mean over the last half)."""
    return window_mean(curve, budget / 2, budget, max_return)


def last_score(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """``last``: the last evaluation's mean return / ``max_return`` (NaN without evaluations)."""
    if not curve.size or not math.isfinite(max_return):
        return math.nan
    return float(curve.mean_return[-1]) / max_return


def reach_keep_score(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """``reach-keep``: ``(auc + last-half) / 2`` (the first half of the budget 1/4, the second 3/4)."""
    return (auc_score(curve, budget, max_return) + last_half_score(curve, budget, max_return)) / 2


def speed_keep_score(curve: GreedyCurve, budget: float, max_return: float) -> float:
    """``speed-keep``: ``(1 - t / budget) * k``, 0 for a seed that never reaches the threshold.

    ``t``: the env steps of the first evaluation whose mean return reaches :data:`THRESHOLD_SHARE`
    of ``max_return`` (clipped to ``budget``); ``k``: the share of the evaluations after it still
    at the threshold (:func:`~cartpole_lab.report.measures.stability`; a first solve at the last
    evaluation keeps 1). NaN without evaluations or a maximum return.
    """
    if not curve.size or not math.isfinite(max_return) or budget <= 0:
        return math.nan
    threshold = THRESHOLD_SHARE * max_return
    i = first_solve(curve, threshold)
    if i is None:
        return 0.0
    speed = 1.0 - min(float(curve.steps[i]), budget) / budget
    keep = stability(curve, threshold, final_return=float(curve.mean_return[-1]))
    return speed * keep


@dataclass(frozen=True)
class ObjectiveKind:
    """One named objective.

    Attributes
    ----------
    name : str
        Its name (``[objective] name``, ``--objective``).
    summary : str
        One line: what a seed scores (the report and ``--help`` quote it).
    score : callable
        ``score(curve, budget, max_return) -> float`` in ``[0, 1]`` for one seed.
    keeping : bool
        Whether it rewards keeping what was learned (then it needs :data:`KEEPING_MIN_SEEDS` seeds).
    """

    name: str
    summary: str
    score: Callable[[GreedyCurve, float, float], float]
    keeping: bool

    @property
    def min_seeds(self) -> int | None:
        """Fewest seeds it is judged over (``None``: the space's own minimum)."""
        return KEEPING_MIN_SEEDS if self.keeping else None


OBJECTIVES: dict[str, ObjectiveKind] = {
    o.name: o
    for o in (
        ObjectiveKind(
            "auc",
            "normalised area under the greedy curve over the whole budget (reaching early and staying)",
            auc_score,
            keeping=False,
        ),
        ObjectiveKind(
            "last-half",
            "mean greedy return over the last half of the budget (step-weighted area over [B/2, B]), "
            "normalised (keeping)",
            last_half_score,
            keeping=True,
        ),
        ObjectiveKind(
            "last",
            "the last checkpoint's greedy return (the seed's last evaluation), normalised (keeping)",
            last_score,
            keeping=True,
        ),
        ObjectiveKind(
            "reach-keep",
            "(auc + last-half) / 2: the first half of the budget weighs 1/4, the second 3/4 "
            "(reaching and keeping)",
            reach_keep_score,
            keeping=True,
        ),
        ObjectiveKind(
            "speed-keep",
            "(1 - t / B) * k: t the env steps to the first greedy evaluation at 95% of the maximum "
            "return, k the share of the later evaluations still there (reaching fast, if it keeps)",
            speed_keep_score,
            keeping=True,
        ),
    )
}
"""The objectives by name."""


def known_objectives() -> tuple[str, ...]:
    """The objectives' names, in their order of :data:`OBJECTIVES`."""
    return tuple(OBJECTIVES)


def get_objective(name: str) -> ObjectiveKind:
    """The objective ``name``; an unknown one is a ``ConfigError`` naming the known ones."""
    if name not in OBJECTIVES:
        raise ConfigError(f"unknown objective {name!r} (known: {', '.join(OBJECTIVES)})")
    return OBJECTIVES[name]


def cut(curve: GreedyCurve, upto: float) -> GreedyCurve:
    """The evaluations of ``curve`` made at or before ``upto`` environment steps."""
    keep = curve.steps <= upto
    return GreedyCurve(
        curve.steps[keep], curve.own_steps[keep], curve.episodes[keep], curve.mean_return[keep]
    )


def seed_scores(name: str, curves: list[GreedyCurve], budget: float, max_return: float) -> list[float]:
    """Objective ``name``'s score of each seed's curve over ``budget``."""
    score = get_objective(name).score
    return [score(c, budget, max_return) for c in curves]


def intermediate_scores(name: str, curves: list[GreedyCurve], upto: float, max_return: float) -> list[float]:
    """Each seed's score as if the budget ended at ``upto``, over its evaluations made by then (0
    for a seed with none yet: its curve is 0 before its first evaluation)."""
    score = get_objective(name).score
    return [score(c, upto, max_return) if c.size else 0.0 for c in (cut(c, upto) for c in curves)]
