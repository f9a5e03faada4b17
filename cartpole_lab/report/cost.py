"""What reaching the threshold costs each learner, and whether it keeps it: env steps and wall seconds.

Per method and variant (learners only): the seeds that reached the task's threshold, the
environment steps to the first greedy evaluation at the threshold (the teacher's steps charged; a
seed that never reached it counts as ``inf``), the wall seconds at that evaluation (its
``wall_seconds`` in ``evaluations.csv``: seconds since the trainer began, the same clock for DDQN,
hill climbing and the ``sb3`` peers), the total training wall seconds, whether it **stays** solved
(stability after the first solve and the last checkpoint's final return), and what the runs spent:
training env steps and the env steps of the selection (periodic greedy) evaluations, which a rig
pays for as well. :func:`what_to_use` turns the rows into the README's one sentence: the method that
solves every seed in the fewest steps *and stays solved*, and says so in the same line when the
fastest one does not stay.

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
from cartpole_lab.report.measures import SOLVE_TOLERANCE
from cartpole_lab.report.targets import training_seconds, wall_seconds_to_threshold

WALL_NOTE = (
    "Wall seconds depend on the machine (report.json's provenance names the one that built the "
    "report; each run's summary.json names its host) and on the parallel load while the study ran; "
    "DDQN seeds trained together as one ensemble share one clock (each seed's seconds are the "
    "ensemble's), and a teacher trained in the run (hill climbing) is charged in steps but trains "
    "before the learner's clock starts."
)

STAYS_STABILITY = 0.9
"""A method *stays solved* when its stability statistic is at least this ..."""
STAYS_NOTE = (
    f"stays solved: stability at least {STAYS_STABILITY:g} and the last checkpoint's final return at "
    "the threshold (both the statistic across seeds)"
)
"""... and its last checkpoint's final-return statistic is at the task's threshold."""


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else math.nan


def _est(row: dict[str, Any], key: str, est: stats.Estimate) -> None:
    row[key], row[f"{key}_ci_low"], row[f"{key}_ci_high"] = est.value, est.low, est.high


def stays_solved(row: Mapping[str, Any], statistic: str = "iqm") -> bool | None:
    """Whether a cost row's method stays solved (:data:`STAYS_NOTE`); ``None``: not measured (an
    older digest without the columns, or a task without a threshold)."""
    stab = row.get(f"stability_{statistic}", math.nan)
    last = row.get(f"final_last_{statistic}", math.nan)
    threshold = row.get("threshold", math.nan)
    values = (stab, last, threshold)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        return None
    return bool(stab >= STAYS_STABILITY - SOLVE_TOLERANCE and last >= threshold - SOLVE_TOLERANCE)


def cost_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """One row per trained method and variant.

    Columns: ``method``, ``variant``, ``role``, ``threshold``, ``seeds`` (complete and failed runs),
    ``solved``, ``steps_<st>`` (+ CI, every complete run, never solved: ``inf``), ``steps_max`` (the
    last seed to solve; ``inf`` when a seed did not), the same for ``wall_to_threshold``,
    ``training_seconds_<st>`` (+ CI), ``stability_<st>`` and ``final_last_<st>`` (+ CI),
    ``seeds_at_threshold_last``, ``stays_solved``, ``train_env_steps_<st>`` and
    ``eval_env_steps_<st>`` (+ CI; per run: its training env steps, teacher included, and the env
    steps its selection evaluations spent), ``eval_env_steps_total`` (all runs together) and
    ``eval_env_steps_recorded`` (runs whose evaluation cost is known).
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
        threshold = g.task.threshold if g.task else math.nan
        n = len(g.metrics) + len(g.failed)
        row: dict[str, Any] = {"method": g.method, "variant": g.variant, "role": g.role,
                               "threshold": threshold, "seeds": n, "solved": int(solved.sum())}  # fmt: skip
        for key, x in (("steps", steps), ("wall_to_threshold", wall)):
            _est(row, f"{key}_{st}", stats.aggregate(x, st, seed=seed))
            row[f"{key}_max"] = _max(x) if solved.all() and not g.failed else math.inf
        _est(row, f"training_seconds_{st}", stats.aggregate(train, st, seed=seed))
        _est(row, f"stability_{st}", stats.aggregate(g.values("stability"), st, seed=seed))
        last = g.values("final_return")
        _est(row, f"final_last_{st}", stats.aggregate(last, st, seed=seed))
        row["seeds_at_threshold_last"] = int(np.sum(last >= threshold - SOLVE_TOLERANCE))
        row["stays_solved"] = stays_solved(row, st)
        _est(row, f"train_env_steps_{st}", stats.aggregate(g.values("train_env_steps"), st, seed=seed))
        spent = g.values("eval_env_steps")
        _est(row, f"eval_env_steps_{st}", stats.aggregate(spent, st, seed=seed))
        known = spent[np.isfinite(spent)]
        row["eval_env_steps_total"] = (
            float(known.sum()) if known.size == spent.size and spent.size else math.nan
        )
        row["eval_env_steps_recorded"] = int(known.size)
        rows.append(row)
    return rows


def _fmt(x: float, unit: str = "") -> str:
    if not math.isfinite(x):
        return "not reached" if x == math.inf else "n/a"
    return f"{x:,.0f}{unit}" if unit == "" else f"{x:,.1f}{unit}"


def _keeping(r: Mapping[str, Any], statistic: str) -> str:
    s = statistic.upper()
    stab, last = r.get(f"stability_{statistic}", math.nan), r.get(f"final_last_{statistic}", math.nan)
    at = r.get("seeds_at_threshold_last")
    seeds = f", {at}/{r['seeds']} seeds at the threshold" if isinstance(at, int) else ""
    return f"stability {s} {stab:.2f}, last checkpoint {s} {last:.1f}{seeds}"


def _reach(r: Mapping[str, Any], statistic: str) -> str:
    s = statistic.upper()
    return (
        f"{r['method']} ({s} {_fmt(r[f'steps_{statistic}'])} steps, the last seed by {_fmt(r['steps_max'])})"
    )


def what_to_use(rows: Sequence[Mapping[str, Any]], statistic: str = "iqm") -> str:
    """One sentence from :func:`cost_rows`' rows of one variant, weighing reaching and keeping.

    Among the methods that solved every seed: the fewest env steps to the threshold (teacher
    charged). When that method does not stay solved (:data:`STAYS_NOTE`) the same line says so, with
    its stability and last checkpoint, and names the fastest one that stays (or says none does);
    then the fewest wall seconds among those that stay (among all that solved every seed when none
    does, with that said). ``""`` without rows.
    """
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
    n = f"{by_steps['solved']}/{by_steps['seeds']}"
    keeps = [r for r in full if stays_solved(r, statistic)]
    kept = stays_solved(by_steps, statistic)
    if kept:
        text = (
            f"What to use: fewest env steps to solve {n} seeds (teacher charged) and stays solved: "
            f"{_reach(by_steps, statistic)}; {_keeping(by_steps, statistic)}"
        )
    elif kept is None:
        text = (
            f"What to use: fewest env steps to solve {n} seeds (teacher charged): "
            f"{_reach(by_steps, statistic)}; whether it stays solved is not measured"
        )
    else:
        text = (
            f"What to use: fastest to solve {n} seeds (teacher charged): {_reach(by_steps, statistic)}, "
            f"but it does not stay solved ({_keeping(by_steps, statistic)}); "
        )
        if keeps:
            stay = min(keeps, key=key("steps"))
            text += f"the fastest that stays: {_reach(stay, statistic)}; {_keeping(stay, statistic)}"
        else:
            text += "no method that solved every seed stays solved"
    pool = keeps or full
    by_wall = min(pool, key=key("wall_to_threshold"))
    wall = by_wall.get(f"wall_to_threshold_{statistic}", math.nan)
    if math.isfinite(wall):
        among = " among those that stay solved" if keeps else "" if kept is None else " (none stays solved)"
        text += (
            f"; fewest wall seconds{among}: {by_wall['method']} ({s} {_fmt(wall, ' s')}, the last seed by "
            f"{_fmt(by_wall['wall_to_threshold_max'], ' s')}; machine-dependent)"
        )
    return text + "."
