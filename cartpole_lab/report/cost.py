"""What reaching the threshold costs each learner: environment steps and wall seconds.

Per method and variant (learners only): the seeds that reached the task's threshold, the
environment steps to the first greedy evaluation at the threshold (the teacher's steps charged),
the wall seconds at that evaluation (its ``wall_seconds`` in ``evaluations.csv``: seconds since the
trainer began, the same clock for DDQN, hill climbing and the ``sb3`` peers) and the total training
wall seconds. :func:`what_to_use` turns the rows into the README's one sentence: the method that
solves every seed in the fewest steps, and the one in the fewest wall seconds.

Wall seconds depend on the machine and on what else ran beside a run; they are comparable within
one study run, not across machines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cartpole_lab.report import stats
from cartpole_lab.report.analysis import StudyAnalysis
from cartpole_lab.report.targets import training_seconds, wall_seconds_to_threshold

WALL_NOTE = (
    "Wall seconds depend on the machine (report.json's provenance names the one that built the "
    "report; each run's summary.json names its host) and on the parallel load while the study ran; "
    "DDQN seeds trained together as one ensemble share one clock (each seed's seconds are the "
    "ensemble's), and a teacher trained in the run (hill climbing) is charged in steps but trains "
    "before the learner's clock starts."
)


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def cost_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """One row per trained method and variant.

    Columns: ``method``, ``variant``, ``role``, ``seeds`` (complete and failed runs), ``solved``,
    ``steps_<st>`` (+ CI, over the solved seeds), ``steps_max`` (the last seed to solve; ``inf``
    when a seed did not), the same for ``wall_to_threshold``, and ``training_seconds_<st>`` (+ CI,
    every complete run).
    """
    st = analysis.statistic
    rows: list[dict[str, Any]] = []
    for g in analysis.groups:
        if not g.trained:
            continue
        steps = np.asarray([m.greedy.steps for m in g.metrics], dtype=float)
        wall = np.asarray([wall_seconds_to_threshold(m) for m in g.metrics], dtype=float)
        train = np.asarray([training_seconds(m) for m in g.metrics], dtype=float)
        solved = np.isfinite(steps)
        n = len(g.metrics) + len(g.failed)
        row: dict[str, Any] = {"method": g.method, "variant": g.variant, "role": g.role,
                               "seeds": n, "solved": int(solved.sum())}  # fmt: skip
        for key, x in (("steps", steps), ("wall_to_threshold", wall)):
            est = stats.aggregate(x[solved & np.isfinite(x)], st, seed=seed)
            row[f"{key}_{st}"], row[f"{key}_{st}_ci_low"], row[f"{key}_{st}_ci_high"] = (
                est.value,
                est.low,
                est.high,
            )
            row[f"{key}_max"] = _max(x) if solved.all() and not g.failed else math.inf
        est = stats.aggregate(train, st, seed=seed)
        row[f"training_seconds_{st}"] = est.value
        row[f"training_seconds_{st}_ci_low"], row[f"training_seconds_{st}_ci_high"] = est.low, est.high
        rows.append(row)
    return rows


def _fmt(x: float, unit: str = "") -> str:
    if not math.isfinite(x):
        return "n/a"
    return f"{x:,.0f}{unit}" if unit == "" else f"{x:,.1f}{unit}"


def what_to_use(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> str:
    """One sentence from :func:`cost_rows`' rows of one variant: the fastest method to solve every
    seed, in env steps and in wall seconds, with the numbers (``""`` without rows)."""
    if not rows:
        return ""
    s = statistic.upper()
    full = [r for r in rows if r["seeds"] and r["solved"] == r["seeds"]]
    if not full:
        best = max(rows, key=lambda r: r["solved"])
        return (
            f"What to use: no method solved every seed; the most seeds solved: {best['method']} "
            f"({best['solved']}/{best['seeds']})."
        )

    def key(name: str):
        def k(r: Mapping[str, Any]) -> float:
            v = r.get(f"{name}_{statistic}", math.nan)
            return v if math.isfinite(v) else math.inf

        return k

    by_steps = min(full, key=key("steps"))
    by_wall = min(full, key=key("wall_to_threshold"))
    n = f"{by_steps['solved']}/{by_steps['seeds']}"
    text = (
        f"What to use: fewest env steps to solve {n} seeds (teacher charged): {by_steps['method']} "
        f"({s} {_fmt(by_steps[f'steps_{statistic}'])}, the last seed by {_fmt(by_steps['steps_max'])})"
    )
    wall = by_wall.get(f"wall_to_threshold_{statistic}", math.nan)
    if math.isfinite(wall):
        text += (
            f"; fewest wall seconds: {by_wall['method']} ({s} {_fmt(wall, ' s')}, the last seed by "
            f"{_fmt(by_wall['wall_to_threshold_max'], ' s')}; machine-dependent)"
        )
    return text + "."
